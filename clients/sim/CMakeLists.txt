# omnid-sim: the MuJoCo tabletop client (tasks, offscreen RGB-D cameras, variants, scripted
# demonstrations to robomimic HDF5, closed-loop rollouts).
find_package(mujoco REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(nlohmann_json REQUIRED)
find_package(Threads REQUIRED)
# GL backends are loaded at run time (dlopen): only their headers are needed to build.
find_path(OSMESA_INCLUDE_DIR GL/osmesa.h REQUIRED)
find_path(EGL_INCLUDE_DIR EGL/egl.h)
if(EGL_INCLUDE_DIR)
  set(_sim_egl_default ON)
else()
  set(_sim_egl_default OFF)
endif()
option(OMNID_SIM_EGL "omnid-sim: EGL rendering backend (GPU) beside OSMesa" ${_sim_egl_default})

add_library(omnid_sim STATIC
  src/task.cc
  src/renderer.cc
  src/gl_context.cc
  src/env.cc
  src/env_variants.cc
  src/arm.cc
  src/scripted_expert.cc
  src/rollout.cc
  src/async.cc
  src/async_rollout.cc
  src/stats.cc
  src/progress.cc
  src/robomimic_writer.cc
  src/pictures.cc
  src/server_source.cc
  src/sweep.cc
  src/ab.cc
)
target_include_directories(omnid_sim PUBLIC include)
target_include_directories(omnid_sim SYSTEM PRIVATE ${OSMESA_INCLUDE_DIR} ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
if(OMNID_SIM_EGL)
  target_include_directories(omnid_sim SYSTEM PRIVATE ${EGL_INCLUDE_DIR})
  target_compile_definitions(omnid_sim PRIVATE OMNID_SIM_WITH_EGL=1)
else()
  target_compile_definitions(omnid_sim PRIVATE OMNID_SIM_WITH_EGL=0)
endif()
target_link_libraries(omnid_sim
  PUBLIC mujoco::mujoco Threads::Threads ${OpenCV_LIBS} nlohmann_json::nlohmann_json omnid_client
  PRIVATE ${CMAKE_DL_LIBS} ${HDF5_C_LIBRARIES} Eigen3::Eigen)
target_compile_definitions(omnid_sim PRIVATE ${HDF5_C_DEFINITIONS})
omnid_warnings(omnid_sim)

add_executable(omnid-sim
  cli/main.cc
  cli/options.cc
  cli/demos_command.cc
  cli/rollout_command.cc
  cli/render_command.cc
  cli/sweep_command.cc
  cli/ab_command.cc
)
target_link_libraries(omnid-sim PRIVATE omnid_sim CLI11::CLI11)
omnid_warnings(omnid-sim)
install(TARGETS omnid-sim RUNTIME DESTINATION bin)

if(OMNID_BUILD_TESTS)
  set(_sim_tests ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/sim)
  add_executable(omnid_sim_tests
    ${_sim_tests}/renderer_test.cc
    ${_sim_tests}/env_test.cc
    ${_sim_tests}/arm_test.cc
    ${_sim_tests}/rollout_test.cc
    ${_sim_tests}/stats_test.cc
    ${_sim_tests}/pictures_test.cc
    ${_sim_tests}/server_source_test.cc
    ${_sim_tests}/sweep_test.cc
  )
  target_link_libraries(omnid_sim_tests PRIVATE omnid_sim GTest::gtest_main)
  omnid_warnings(omnid_sim_tests)
  gtest_discover_tests(omnid_sim_tests DISCOVERY_TIMEOUT 60 PROPERTIES LABELS sim)
  if(OMNID_SIM_EGL)
    add_executable(omnid_sim_egl_tests ${_sim_tests}/renderer_test.cc ${_sim_tests}/egl_main.cc)
    target_compile_definitions(omnid_sim_egl_tests PRIVATE OMNID_SIM_TEST_EGL=1)
    target_link_libraries(omnid_sim_egl_tests PRIVATE omnid_sim GTest::gtest)
    omnid_warnings(omnid_sim_egl_tests)
    gtest_discover_tests(omnid_sim_egl_tests TEST_PREFIX egl. DISCOVERY_TIMEOUT 60 PROPERTIES LABELS sim)
  endif()
endif()

# The HDF5 layout check (tests/python/test_sim_hdf5.py) and the command-line tests need a Python with pytest and h5py;
# Debian's /usr/bin/python3 has them when python3-pytest and python3-h5py are installed.
if(OMNID_BUILD_TESTS)
  set(_sim_python_candidates ${OMNID_SIM_PYTHON} ${Python3_EXECUTABLE} /usr/bin/python3 python3)
  set(_sim_python "")
  foreach(_py IN LISTS _sim_python_candidates)
    if(_py AND NOT _sim_python)
      execute_process(COMMAND ${_py} -c "import pytest, h5py, numpy" RESULT_VARIABLE _rc OUTPUT_QUIET ERROR_QUIET)
      if(_rc EQUAL 0)
        set(_sim_python ${_py})
      endif()
    endif()
  endforeach()
  if(_sim_python)
    add_test(NAME sim_hdf5_layout
      COMMAND ${_sim_python} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/../../tests/python/test_sim_hdf5.py
      WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
    set_tests_properties(sim_hdf5_layout PROPERTIES LABELS sim
      ENVIRONMENT "OMNID_BIN_DIR=${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
    add_test(NAME sim_cli
      COMMAND ${_sim_python} -m pytest -q -p no:cacheprovider ${_sim_tests}/test_sim_cli.py
      WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
    set_tests_properties(sim_cli PROPERTIES LABELS sim
      ENVIRONMENT "OMNID_BIN_DIR=${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  else()
    message(STATUS "omnid-sim: no Python with pytest, h5py and numpy; sim_hdf5_layout test not registered")
  endif()
endif()
