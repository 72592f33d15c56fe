# C++ stubs for omnid.v1 (library omnid_proto) and Python stubs in build/python.
find_program(OMNID_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
find_program(OMNID_GRPC_PY_PLUGIN grpc_python_plugin REQUIRED)

set(_proto_dir ${CMAKE_CURRENT_SOURCE_DIR})
set(_gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(_proto ${_proto_dir}/omnid/v1/policy.proto)
set(_cc ${_gen}/omnid/v1/policy.pb.cc ${_gen}/omnid/v1/policy.grpc.pb.cc)
set(_h ${_gen}/omnid/v1/policy.pb.h ${_gen}/omnid/v1/policy.grpc.pb.h)
file(MAKE_DIRECTORY ${_gen})
add_custom_command(
  OUTPUT ${_cc} ${_h}
  COMMAND protobuf::protoc -I ${_proto_dir} --cpp_out=${_gen} --grpc_out=${_gen}
          --plugin=protoc-gen-grpc=${OMNID_GRPC_CPP_PLUGIN} ${_proto}
  DEPENDS ${_proto}
  COMMENT "protoc omnid/v1/policy.proto (C++)")

add_library(omnid_proto STATIC ${_cc})
target_include_directories(omnid_proto PUBLIC ${_gen})
target_link_libraries(omnid_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

set(_py ${OMNID_PYTHON_OUTPUT_DIR})
set(_py_out ${_py}/omnid/v1/policy_pb2.py ${_py}/omnid/v1/policy_pb2_grpc.py
            ${_py}/grpc_health/v1/health_pb2.py ${_py}/grpc_health/v1/health_pb2_grpc.py)
file(MAKE_DIRECTORY ${_py})
# The health proto is generated under the module path grpc_health/ so it cannot shadow the grpc
# package of grpcio; its proto package (and so the RPC path) stays grpc.health.v1.
add_custom_command(
  OUTPUT ${_py_out}
  COMMAND protobuf::protoc -I ${_proto_dir} --python_out=${_py} --grpc_out=${_py}
          --plugin=protoc-gen-grpc=${OMNID_GRPC_PY_PLUGIN} ${_proto}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_py}/hproto/grpc_health/v1
  COMMAND ${CMAKE_COMMAND} -E copy ${_proto_dir}/grpc/health/v1/health.proto
          ${_py}/hproto/grpc_health/v1/health.proto
  COMMAND protobuf::protoc -I ${_py}/hproto --python_out=${_py} --grpc_out=${_py}
          --plugin=protoc-gen-grpc=${OMNID_GRPC_PY_PLUGIN}
          ${_py}/hproto/grpc_health/v1/health.proto
  DEPENDS ${_proto} ${_proto_dir}/grpc/health/v1/health.proto
  COMMENT "protoc omnid/v1/policy.proto and grpc health (Python)")
add_custom_target(omnid_proto_python ALL DEPENDS ${_py_out})

# C++ stubs of grpc.health.v1 for clients only (the server uses gRPC's built-in service).
set(_hcc ${_gen}/grpc/health/v1/health.pb.cc ${_gen}/grpc/health/v1/health.grpc.pb.cc)
add_custom_command(
  OUTPUT ${_hcc}
  COMMAND protobuf::protoc -I ${_proto_dir} --cpp_out=${_gen} --grpc_out=${_gen}
          --plugin=protoc-gen-grpc=${OMNID_GRPC_CPP_PLUGIN} ${_proto_dir}/grpc/health/v1/health.proto
  DEPENDS ${_proto_dir}/grpc/health/v1/health.proto
  COMMENT "protoc grpc/health/v1/health.proto (C++)")
add_library(omnid_health_proto STATIC ${_hcc})
target_include_directories(omnid_health_proto PUBLIC ${_gen})
target_link_libraries(omnid_health_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
