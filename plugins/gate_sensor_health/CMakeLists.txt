omnid_add_plugin(gate_sensor_health SOURCES gate_sensor_health.cc
                 LIBRARIES yaml-cpp opencv_core opencv_imgproc)
