# dp_native tests. The parity tests compare the plugin, loaded through the server's loader, with
# the PyTorch reference on fixtures that make_parity_fixtures.py writes at test time; they skip
# when python3 with torch is missing.
set(DP_NATIVE_FIXTURE_DIR ${CMAKE_CURRENT_BINARY_DIR}/fixtures)
if(EXISTS /usr/bin/python3)
  set(DP_NATIVE_PYTHON /usr/bin/python3)  # Debian's, with python3-torch
else()
  find_program(DP_NATIVE_PYTHON python3)
endif()

add_executable(omnid_dp_native_parity_tests dp_native_parity_test.cc)
target_include_directories(omnid_dp_native_parity_tests PRIVATE ..)
target_link_libraries(omnid_dp_native_parity_tests PRIVATE omnid_server_core yaml-cpp nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(omnid_dp_native_parity_tests PRIVATE
  OMNID_PLUGIN_DIR="${OMNID_PLUGIN_OUTPUT_DIR}" DP_NATIVE_FIXTURE_DIR="${DP_NATIVE_FIXTURE_DIR}")
add_dependencies(omnid_dp_native_parity_tests omnid_plugin_dp_native)
omnid_warnings(omnid_dp_native_parity_tests)

if(DP_NATIVE_PYTHON)
  add_test(NAME dp_native_parity_fixtures
           COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_SOURCE_DIR}/training
                   ${DP_NATIVE_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/make_parity_fixtures.py
                   --out ${DP_NATIVE_FIXTURE_DIR})
  set_tests_properties(dp_native_parity_fixtures PROPERTIES FIXTURES_SETUP dp_native_parity)
endif()
# OMNID_DP_NATIVE_ISA=baseline keeps the served library on its own (baseline) code; the
# x86-64-v3 build is tested by path, and the dispatch itself once without the variable.
gtest_discover_tests(omnid_dp_native_parity_tests TEST_PREFIX "dp_native_parity."
                     PROPERTIES FIXTURES_REQUIRED dp_native_parity ENVIRONMENT OMNID_DP_NATIVE_ISA=baseline
                     DISCOVERY_TIMEOUT 60)
add_test(NAME dp_native_parity.IsaDispatch.WithoutOverride
         COMMAND omnid_dp_native_parity_tests --gtest_filter=IsaDispatch.*)
