# libFuzzer targets (OMNID_FUZZ=ON with clang; scripts/fuzz.sh builds them with ASan + UBSan).
# Each links -fsanitize=fuzzer (libFuzzer's main) and is seeded from the test data by
# fuzz/make_seeds.py.
function(omnid_fuzzer name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE omnid_server_core ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/plugins/sdk)
  target_compile_definitions(${name} PRIVATE
    OMNID_PLUGIN_DIR="${OMNID_PLUGIN_OUTPUT_DIR}"
    OMNID_TEST_PLUGIN_DIR="${CMAKE_BINARY_DIR}/tests/plugins"
    OMNID_TEST_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data"
    OMNID_CONFIG_DIR="${CMAKE_SOURCE_DIR}/config")
  omnid_warnings(${name})
endfunction()

omnid_fuzzer(fuzz_request)
add_dependencies(fuzz_request omnid_plugin_gaussian omnid_plugin_gate_sensor_health omnid_plugin_dp_native
                 omnid_plugin_gate_learned)
omnid_fuzzer(fuzz_config)
omnid_fuzzer(fuzz_safetensors nlohmann_json::nlohmann_json)
omnid_fuzzer(fuzz_http)
