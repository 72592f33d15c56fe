# omnid-bench-expert: the dp_native expert's encode / denoising-step latency and FLOP rate.
add_executable(omnid-bench-expert ${CMAKE_CURRENT_SOURCE_DIR}/dp_native_bench.cc
                                  ${CMAKE_SOURCE_DIR}/plugins/dp_native/expert_config.cc)
target_include_directories(omnid-bench-expert PRIVATE ${CMAKE_SOURCE_DIR}/plugins/dp_native)
target_link_libraries(omnid-bench-expert PRIVATE omnid_server_core Eigen3::Eigen yaml-cpp Threads::Threads)
target_compile_options(omnid-bench-expert PRIVATE -O3)  # the plugin's flags, for a fair GEMM peak
add_dependencies(omnid-bench-expert omnid_plugin_dp_native)
omnid_warnings(omnid-bench-expert)
if(OMNID_DP_NATIVE_ARCH)
  target_compile_options(omnid-bench-expert PRIVATE -march=${OMNID_DP_NATIVE_ARCH})
endif()
