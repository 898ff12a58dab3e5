# accelpos_server: gRPC service handlers and server assembly (thin: validate, convert, call
# core, map Status to grpc::Status). accelpos-server is its thin executable.
file(GLOB ACCELPOS_SERVER_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cc")
list(REMOVE_ITEM ACCELPOS_SERVER_SOURCES "${CMAKE_CURRENT_SOURCE_DIR}/main.cc")
add_library(accelpos_server STATIC ${ACCELPOS_SERVER_SOURCES})
target_link_libraries(accelpos_server
  PUBLIC accelpos_core accelpos_proto gRPC::grpc++ spdlog::spdlog
  PRIVATE gRPC::grpc++_reflection accelpos_warnings)
# PUBLIC: the tests scrape /metrics with httplib's client.
target_include_directories(accelpos_server SYSTEM PUBLIC "${HTTPLIB_INCLUDE_DIR}")
target_link_libraries(accelpos_server PUBLIC PkgConfig::CPP_HTTPLIB)
if(TARGET accelpos_storage)
  target_link_libraries(accelpos_server PUBLIC accelpos_storage)
endif()

add_executable(accelpos-server main.cc)
target_link_libraries(accelpos-server PRIVATE accelpos_server CLI11::CLI11 accelpos_warnings)
