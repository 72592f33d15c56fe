# dp_native: Diffusion Policy experts exported by omnid_train, in C++ with Eigen.
include(CheckCXXCompilerFlag)
set(OMNID_DP_NATIVE_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/dp_native_expert.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/weight_loader.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/expert_config.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/layers.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/bf16_gemm.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/obs_encoder.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/bev_encoder.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/unet.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/dit.cc)
set(OMNID_DP_NATIVE_LIBRARIES Eigen3::Eigen yaml-cpp nlohmann_json::nlohmann_json Threads::Threads ${CMAKE_DL_LIBS})

# The network runs in tight loops: -O3 whatever the build type. The server loads the baseline
# build (the compiler's default ISA, so it runs wherever the build runs); on x86-64 builds for
# x86-64-v3 (AVX2 + FMA) and x86-64-v4 (AVX-512) land in build/plugins/dp_native/, and the baseline
# library hands out the table of the highest level the CPU runs (isa_dispatch.h). A deployment
# that builds where it runs may instead set -DOMNID_DP_NATIVE_ARCH=native (one build, no dispatch).
set(OMNID_DP_NATIVE_ARCH "" CACHE STRING "-march for the dp_native plugin (empty: baseline + x86-64-v3/v4)")
set(OMNID_DP_NATIVE_LEVELS "")
if(NOT OMNID_DP_NATIVE_ARCH AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  foreach(level 3 4)
    check_cxx_compiler_flag(-march=x86-64-v${level} OMNID_HAVE_MARCH_X86_64_V${level})
    if(OMNID_HAVE_MARCH_X86_64_V${level})
      list(APPEND OMNID_DP_NATIVE_LEVELS ${level})
    endif()
  endforeach()
endif()

omnid_add_plugin(dp_native SOURCES ${OMNID_DP_NATIVE_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/isa_dispatch.cc
                 LIBRARIES ${OMNID_DP_NATIVE_LIBRARIES})
target_compile_options(omnid_plugin_dp_native PRIVATE -O3)
if(OMNID_DP_NATIVE_ARCH)
  target_compile_options(omnid_plugin_dp_native PRIVATE -march=${OMNID_DP_NATIVE_ARCH})
endif()
foreach(level ${OMNID_DP_NATIVE_LEVELS})
  set(variant dp_native_x86_64_v${level})
  omnid_add_plugin(${variant} SOURCES ${OMNID_DP_NATIVE_SOURCES}
                   LIBRARIES ${OMNID_DP_NATIVE_LIBRARIES} OUTPUT_DIR ${OMNID_PLUGIN_OUTPUT_DIR}/dp_native)
  target_compile_options(omnid_plugin_${variant} PRIVATE -O3 -march=x86-64-v${level})
  if(level EQUAL 4)
    # GCC 12 flags its own AVX-512 intrinsics (the _mm512_undefined_* sources in avx512fintrin.h,
    # reached through Eigen's packet code) as maybe-uninitialized: a false positive.
    target_compile_options(omnid_plugin_${variant} PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
  endif()
  target_compile_definitions(omnid_plugin_${variant} PRIVATE OMNID_DP_NATIVE_ISA_NAME="x86-64-v${level}")
  target_compile_definitions(omnid_plugin_dp_native PRIVATE OMNID_DP_NATIVE_DISPATCH)
  add_dependencies(omnid_plugin_dp_native omnid_plugin_${variant})
endforeach()

if(OMNID_BUILD_TESTS)
  add_subdirectory(tests)
endif()
