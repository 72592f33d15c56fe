# The Python client in build/python: the package (copied) beside the stubs generated from the
# proto, so `PYTHONPATH=build/python /usr/bin/python3 -c "import omnid_client"` works.
file(GLOB OMNID_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/omnid_client/*.py)
set(_out)
foreach(src ${OMNID_PY_SOURCES})
  get_filename_component(name ${src} NAME)
  set(dst ${OMNID_PYTHON_OUTPUT_DIR}/omnid_client/${name})
  add_custom_command(OUTPUT ${dst} COMMAND ${CMAKE_COMMAND} -E copy ${src} ${dst} DEPENDS ${src})
  list(APPEND _out ${dst})
endforeach()
add_custom_target(omnid_client_python ALL DEPENDS ${_out} omnid_proto_python)
