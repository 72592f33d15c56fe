// A shared library that is not an omnid plugin: it exports no omnid_plugin_entry.
extern "C" __attribute__((visibility("default"))) int not_an_omnid_plugin(void) {
  return 42;
}
