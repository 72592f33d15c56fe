name: future_plugin
experts: [future]
