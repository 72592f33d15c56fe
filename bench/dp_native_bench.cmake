# omnid-bench-expert: the dp_native expert's encode / denoising-step latency and FLOP rate.
add_executable(omnid-bench-expert ${CMAKE_CURRENT_SOURCE_DIR}/dp_native_bench.cc
                                  ${CMAKE_SOURCE_DIR}/plugins/dp_native/expert_config.cc)
target_include_directories(omnid-bench-expert PRIVATE ${CMAKE_SOURCE_DIR}/plugins/dp_native)
target_link_libraries(omnid-bench-expert PRIVATE omnid_server_core yaml-cpp Threads::Threads ${CMAKE_DL_LIBS})
target_compile_definitions(omnid-bench-expert PRIVATE OMNID_BENCH_GEMM_DIR="${CMAKE_CURRENT_BINARY_DIR}")
add_dependencies(omnid-bench-expert omnid_plugin_dp_native)
omnid_warnings(omnid-bench-expert)

# The GEMM peak, one module per ISA the plugin is built for, with the plugin's flags.
function(omnid_bench_gemm isa)
  add_library(omnid_bench_gemm_${isa} MODULE ${CMAKE_CURRENT_SOURCE_DIR}/gemm_peak.cc)
  set_target_properties(omnid_bench_gemm_${isa} PROPERTIES PREFIX "lib"
    LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  target_link_libraries(omnid_bench_gemm_${isa} PRIVATE Eigen3::Eigen Threads::Threads)
  target_compile_options(omnid_bench_gemm_${isa} PRIVATE -O3 ${ARGN})
  omnid_warnings(omnid_bench_gemm_${isa})
  add_dependencies(omnid-bench-expert omnid_bench_gemm_${isa})
endfunction()
if(OMNID_DP_NATIVE_ARCH)
  omnid_bench_gemm(baseline -march=${OMNID_DP_NATIVE_ARCH})
else()
  omnid_bench_gemm(baseline)
endif()
if(TARGET omnid_plugin_dp_native_x86_64_v3)
  omnid_bench_gemm(x86-64-v3 -march=x86-64-v3)
endif()
if(TARGET omnid_plugin_dp_native_x86_64_v4)
  # GCC 12's maybe-uninitialized false positive in its AVX-512 intrinsics, as for the plugin.
  omnid_bench_gemm(x86-64-v4 -march=x86-64-v4 $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
endif()
