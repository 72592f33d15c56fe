# gate_learned: a small MLP over the experts' conditions, softmax over the experts; trained by
# training/omnid_train/gate.py (docs/gates.md).
omnid_add_plugin(gate_learned SOURCES gate_learned.cc LIBRARIES yaml-cpp nlohmann_json::nlohmann_json Eigen3::Eigen)
target_compile_options(omnid_plugin_gate_learned PRIVATE -O2)

if(OMNID_BUILD_TESTS)
  add_subdirectory(tests)
endif()
