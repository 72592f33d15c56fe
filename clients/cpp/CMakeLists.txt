add_library(omnid_client policy_client.cc observation_json.cc)
target_include_directories(omnid_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/plugins/sdk)
target_link_libraries(omnid_client PUBLIC omnid_proto omnid_health_proto gRPC::grpc++
                                   PRIVATE nlohmann_json::nlohmann_json)
omnid_warnings(omnid_client)

add_executable(omnid-cli omnid_cli.cc)
target_link_libraries(omnid-cli PRIVATE omnid_client nlohmann_json::nlohmann_json CLI11::CLI11)
omnid_warnings(omnid-cli)
