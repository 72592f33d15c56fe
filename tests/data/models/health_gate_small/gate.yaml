plugin: gate_sensor_health
cameras: [front]
image_size: [84, 84]
base_weights: {ga: 0.2, gcam: 0.4, gdep: 0.4}
frozen_after: 2
max_streams: 2   # robot x camera streams remembered (tests/python/test_gates.py: the bound)
