# gate_learned tests: parity with the PyTorch gate (omnid_train.gate) on fixtures that
# make_gate_fixtures.py writes at test time; they skip when python3 with torch is missing.
set(GATE_LEARNED_FIXTURE_DIR ${CMAKE_CURRENT_BINARY_DIR}/fixtures)
if(EXISTS /usr/bin/python3)
  set(GATE_LEARNED_PYTHON /usr/bin/python3)  # Debian's, with python3-torch
else()
  find_program(GATE_LEARNED_PYTHON python3)
endif()

add_executable(omnid_gate_learned_parity_tests gate_learned_parity_test.cc)
target_include_directories(omnid_gate_learned_parity_tests PRIVATE ..)
target_link_libraries(omnid_gate_learned_parity_tests PRIVATE omnid_server_core yaml-cpp nlohmann_json::nlohmann_json Threads::Threads GTest::gtest_main)
target_compile_definitions(omnid_gate_learned_parity_tests PRIVATE
  OMNID_PLUGIN_DIR="${OMNID_PLUGIN_OUTPUT_DIR}" GATE_LEARNED_FIXTURE_DIR="${GATE_LEARNED_FIXTURE_DIR}")
add_dependencies(omnid_gate_learned_parity_tests omnid_plugin_gate_learned)
omnid_warnings(omnid_gate_learned_parity_tests)

if(GATE_LEARNED_PYTHON)
  add_test(NAME gate_learned_parity_fixtures
           COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_SOURCE_DIR}/training
                   ${GATE_LEARNED_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/make_gate_fixtures.py
                   --out ${GATE_LEARNED_FIXTURE_DIR})
  set_tests_properties(gate_learned_parity_fixtures PROPERTIES FIXTURES_SETUP gate_learned_parity)
endif()
gtest_discover_tests(omnid_gate_learned_parity_tests TEST_PREFIX "gate_learned_parity."
                     PROPERTIES FIXTURES_REQUIRED gate_learned_parity DISCOVERY_TIMEOUT 60)
