# The server: omnid_server_core (everything but main) so tests link the real engine.
add_library(omnid_server_core STATIC
  common/listen_socket.cc
  config/server_config.cc
  http/http_request.cc
  http/http_server.cc
  plugin/plugin_library.cc
  plugin/plugin_object.cc
  plugin/expert.cc
  plugin/gate.cc
  engine/composer.cc
  engine/scheduler.cc
  engine/sampler.cc
  engine/observation.cc
  engine/image_decode.cc
  engine/policy.cc
  engine/weights.cc
  engine/planner.cc
  engine/input_batch.cc
  engine/batcher.cc
  engine/encode_stage.cc
  engine/tick.cc
  engine/real_time.cc
  engine/result.cc
  metrics/metrics.cc
  experiment/experiment.cc
  experiment/experiment_config.cc
  experiment/outcome_store.cc
  service/mapping.cc
  service/policy_service.cc
  service/server_state.cc
  service/auth.cc
  service/session_registry.cc
  service/health_agent.cc
  service/operator_routes.cc
  service/status_pages.cc
  service/warmup.cc)
target_include_directories(omnid_server_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                                                    ${CMAKE_SOURCE_DIR}/plugins/sdk)
target_link_libraries(omnid_server_core PUBLIC
  omnid_proto gRPC::grpc++ yaml-cpp Eigen3::Eigen
  opencv_core opencv_imgproc opencv_imgcodecs
  prometheus-cpp::core
  SQLite::SQLite3 OpenSSL::Crypto Threads::Threads ${CMAKE_DL_LIBS})
omnid_warnings(omnid_server_core)

add_executable(omnid-server main.cc)
target_link_libraries(omnid-server PRIVATE omnid_server_core gRPC::grpc++_reflection CLI11::CLI11)
omnid_warnings(omnid-server)

# The PostgreSQL outcome store as a module the server opens only when configured (see the top of
# postgres_store.cc), beside the plugins.
add_library(omnid_outcomes_postgres MODULE experiment/postgres_store.cc)
target_include_directories(omnid_outcomes_postgres PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(omnid_outcomes_postgres PRIVATE ${OMNID_PQXX_LIBRARIES})
set_target_properties(omnid_outcomes_postgres PROPERTIES PREFIX "lib" OUTPUT_NAME omnid_outcomes_postgres
                      LIBRARY_OUTPUT_DIRECTORY ${OMNID_PLUGIN_OUTPUT_DIR} CXX_VISIBILITY_PRESET hidden)
omnid_warnings(omnid_outcomes_postgres)
add_dependencies(omnid-server omnid_outcomes_postgres)
