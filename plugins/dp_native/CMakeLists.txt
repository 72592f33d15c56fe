# dp_native: Diffusion Policy experts exported by omnid_train, in C++ with Eigen.
set(OMNID_DP_NATIVE_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/safetensors_reader.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/weight_loader.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/expert_config.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/layers.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/obs_encoder.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/unet.cc)
omnid_add_plugin(dp_native
  SOURCES dp_native_expert.cc ${OMNID_DP_NATIVE_SOURCES}
  LIBRARIES Eigen3::Eigen yaml-cpp Threads::Threads)
# The network runs in tight loops; -O3 whatever the build type. No -march by default (the machine
# that runs the plugin may differ from the one that builds it); a deployment that builds where it
# runs may set e.g. -DOMNID_DP_NATIVE_ARCH=native for AVX2/AVX-512 GEMMs.
set(OMNID_DP_NATIVE_ARCH "" CACHE STRING "-march value for the dp_native plugin (empty: compiler default)")
target_compile_options(omnid_plugin_dp_native PRIVATE -O3)
if(OMNID_DP_NATIVE_ARCH)
  target_compile_options(omnid_plugin_dp_native PRIVATE -march=${OMNID_DP_NATIVE_ARCH})
endif()

if(OMNID_BUILD_TESTS)
  add_subdirectory(tests)
endif()
