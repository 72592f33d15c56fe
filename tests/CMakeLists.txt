# Test-only plugins go to build/tests/plugins so they never ship beside the real ones.
set(OMNID_TEST_PLUGIN_DIR ${CMAKE_BINARY_DIR}/tests/plugins)
omnid_add_plugin(abi_major_mismatch SOURCES plugins/abi_major_mismatch.cc OUTPUT_DIR ${OMNID_TEST_PLUGIN_DIR})
omnid_add_plugin(abi_minor_newer SOURCES plugins/abi_minor_newer.cc OUTPUT_DIR ${OMNID_TEST_PLUGIN_DIR})
omnid_add_plugin(faulty SOURCES plugins/faulty_expert.cc LIBRARIES yaml-cpp OUTPUT_DIR ${OMNID_TEST_PLUGIN_DIR})
# no_entry is deliberately built without the version script's entry symbol.
add_library(omnid_plugin_no_entry MODULE plugins/no_entry.cc)
set_target_properties(omnid_plugin_no_entry PROPERTIES OUTPUT_NAME omnid_no_entry PREFIX "lib"
                      LIBRARY_OUTPUT_DIRECTORY ${OMNID_TEST_PLUGIN_DIR})

add_executable(omnid_unit_tests
  unit/plugin_loader_test.cc
  unit/scheduler_test.cc
  unit/composer_test.cc
  unit/weights_test.cc
  unit/observation_test.cc
  unit/config_test.cc
  unit/engine_test.cc
  unit/families_test.cc
  unit/experiment_test.cc
  unit/sdk_safetensors_test.cc
  unit/http_request_test.cc
  unit/session_frames_test.cc)
target_link_libraries(omnid_unit_tests PRIVATE omnid_server_core nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(omnid_unit_tests PRIVATE
  OMNID_PLUGIN_DIR="${OMNID_PLUGIN_OUTPUT_DIR}"
  OMNID_TEST_PLUGIN_DIR="${OMNID_TEST_PLUGIN_DIR}"
  OMNID_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
add_dependencies(omnid_unit_tests omnid_plugin_gaussian omnid_plugin_faulty omnid_plugin_abi_major_mismatch
                 omnid_plugin_abi_minor_newer omnid_plugin_no_entry)
omnid_warnings(omnid_unit_tests)
gtest_discover_tests(omnid_unit_tests DISCOVERY_TIMEOUT 60)
