# omnid-bench: R closed-loop robots against omnid (batching on and off) and a PyTorch-eager
# gRPC server; see bench/omnid_bench/README.md and docs/performance.md.
if(TARGET omnid_sim)
  add_executable(omnid-bench omnid_bench.cc)
  target_link_libraries(omnid-bench PRIVATE omnid_sim omnid_client nlohmann_json::nlohmann_json CLI11::CLI11)
  # The bench finds bench/torch_policy_server.py, plot_bench.py and training/ in the source tree.
  target_compile_definitions(omnid-bench PRIVATE OMNID_BENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  omnid_warnings(omnid-bench)
  add_dependencies(omnid-bench omnid-server)
  if(TARGET omnid_client_python)  # build/python: the stubs bench/torch_policy_server.py imports
    add_dependencies(omnid-bench omnid_client_python)
  endif()

  if(OMNID_BUILD_TESTS)
    set(_bench_python /usr/bin/python3)
    add_test(NAME omnid_bench_smoke
             COMMAND ${_bench_python} ${PROJECT_SOURCE_DIR}/tests/bench/bench_smoke_test.py
                     $<TARGET_FILE:omnid-bench> ${CMAKE_CURRENT_SOURCE_DIR}/configs/gauss/server.yaml)
    set_tests_properties(omnid_bench_smoke PROPERTIES TIMEOUT 60 LABELS bench)
  endif()
endif()
