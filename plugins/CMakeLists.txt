# omnid_add_plugin(NAME SOURCES...): a plugin shared library libomnid_<NAME>.so in build/plugins
# that exports only omnid_plugin_entry (version script) and resolves all its symbols at link time.
function(omnid_add_plugin name)
  cmake_parse_arguments(P "NO_WARNINGS" "OUTPUT_DIR" "SOURCES;LIBRARIES" ${ARGN})
  add_library(omnid_plugin_${name} MODULE ${P_SOURCES})
  if(NOT P_OUTPUT_DIR)
    set(P_OUTPUT_DIR ${OMNID_PLUGIN_OUTPUT_DIR})
  endif()
  set_target_properties(omnid_plugin_${name} PROPERTIES
    OUTPUT_NAME omnid_${name} PREFIX "lib"
    LIBRARY_OUTPUT_DIRECTORY ${P_OUTPUT_DIR}
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  target_include_directories(omnid_plugin_${name} PRIVATE ${CMAKE_SOURCE_DIR}/plugins/sdk)
  target_link_options(omnid_plugin_${name} PRIVATE
    -Wl,--version-script=${CMAKE_SOURCE_DIR}/plugins/sdk/omnid_plugin.map -Wl,--no-undefined)
  set_property(TARGET omnid_plugin_${name} APPEND PROPERTY
    LINK_DEPENDS ${CMAKE_SOURCE_DIR}/plugins/sdk/omnid_plugin.map)
  target_link_libraries(omnid_plugin_${name} PRIVATE ${P_LIBRARIES})
  omnid_warnings(omnid_plugin_${name})
endfunction()

add_subdirectory(gaussian)
add_subdirectory(hold)
foreach(dir dp_native gate_sensor_health gate_learned)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
