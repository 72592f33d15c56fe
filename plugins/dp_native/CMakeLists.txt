# dp_native: Diffusion Policy experts exported by omnid_train, in C++ with Eigen.
include(CheckCXXCompilerFlag)
set(OMNID_DP_NATIVE_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/dp_native_expert.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/weight_loader.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/expert_config.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/layers.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/obs_encoder.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/bev_encoder.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/unet.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/dit.cc)
set(OMNID_DP_NATIVE_LIBRARIES Eigen3::Eigen yaml-cpp nlohmann_json::nlohmann_json Threads::Threads ${CMAKE_DL_LIBS})

# The network runs in tight loops: -O3 whatever the build type. The server loads the baseline
# build (the compiler's default ISA, so it runs wherever the build runs); on x86-64 a second build
# for x86-64-v3 (AVX2 + FMA) lands in build/plugins/dp_native/, and the baseline library hands out
# its table when the CPU has x86-64-v3 (isa_dispatch.h). A deployment that builds where it runs
# may instead set -DOMNID_DP_NATIVE_ARCH=native (one build, no dispatch).
set(OMNID_DP_NATIVE_ARCH "" CACHE STRING "-march for the dp_native plugin (empty: baseline + x86-64-v3)")
set(OMNID_DP_NATIVE_V3 OFF)
if(NOT OMNID_DP_NATIVE_ARCH AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  check_cxx_compiler_flag(-march=x86-64-v3 OMNID_HAVE_MARCH_X86_64_V3)
  set(OMNID_DP_NATIVE_V3 ${OMNID_HAVE_MARCH_X86_64_V3})
endif()


omnid_add_plugin(dp_native SOURCES ${OMNID_DP_NATIVE_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/isa_dispatch.cc
                 LIBRARIES ${OMNID_DP_NATIVE_LIBRARIES})
target_compile_options(omnid_plugin_dp_native PRIVATE -O3)
if(OMNID_DP_NATIVE_ARCH)
  target_compile_options(omnid_plugin_dp_native PRIVATE -march=${OMNID_DP_NATIVE_ARCH})
endif()
if(OMNID_DP_NATIVE_V3)
  omnid_add_plugin(dp_native_x86_64_v3 SOURCES ${OMNID_DP_NATIVE_SOURCES}
                   LIBRARIES ${OMNID_DP_NATIVE_LIBRARIES} OUTPUT_DIR ${OMNID_PLUGIN_OUTPUT_DIR}/dp_native)
  target_compile_options(omnid_plugin_dp_native_x86_64_v3 PRIVATE -O3 -march=x86-64-v3)
  target_compile_definitions(omnid_plugin_dp_native_x86_64_v3 PRIVATE OMNID_DP_NATIVE_ISA_NAME="x86-64-v3")
  target_compile_definitions(omnid_plugin_dp_native PRIVATE OMNID_DP_NATIVE_DISPATCH)
  add_dependencies(omnid_plugin_dp_native omnid_plugin_dp_native_x86_64_v3)
endif()

if(OMNID_BUILD_TESTS)
  add_subdirectory(tests)
endif()
