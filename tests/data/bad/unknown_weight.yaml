name: unknown_weight
experts: [ga, gb]
weights: {ga: 0.5, gz: 0.5}
