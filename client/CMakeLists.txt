# The `accelpos` CLI: a thin executable; every subcommand is one cmd_*.cc that calls core
# (offline) or the generated gRPC client (networked commands, ACCELPOS_BUILD_SERVICE).
file(GLOB ACCELPOS_CLI_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cc")
if(NOT ACCELPOS_BUILD_SERVICE)
  list(FILTER ACCELPOS_CLI_SOURCES EXCLUDE REGEX "/net_[^/]*\\.cc$")
endif()
add_executable(accelpos ${ACCELPOS_CLI_SOURCES})
target_link_libraries(accelpos PRIVATE accelpos_core CLI11::CLI11 accelpos_warnings)
if(ACCELPOS_BUILD_SERVICE AND TARGET accelpos_server)
  target_link_libraries(accelpos PRIVATE accelpos_server)
endif()
