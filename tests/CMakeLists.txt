# One test executable per component sub-folder (tests/core/io -> accelpos_test_core_io), so a
# new *_test.cc needs no CMake edit. Tests are discovered by gtest_discover_tests.
function(accelpos_add_test_dir dir)
  file(GLOB _tests CONFIGURE_DEPENDS "${dir}/*_test.cc")
  if(NOT _tests)
    return()
  endif()
  file(RELATIVE_PATH _rel "${CMAKE_CURRENT_SOURCE_DIR}" "${dir}")
  string(REPLACE "/" "_" _name "${_rel}")
  set(_target "accelpos_test_${_name}")
  file(GLOB _support CONFIGURE_DEPENDS "${dir}/*_testing.cc")
  add_executable(${_target} ${_tests} ${_support})
  target_link_libraries(${_target} PRIVATE ${ARGN} accelpos_test_support GTest::gmock GTest::gtest_main accelpos_warnings)
  gtest_discover_tests(${_target}
    WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}"
    PROPERTIES ENVIRONMENT "ACCELPOS_SOURCE_DIR=${PROJECT_SOURCE_DIR};ACCELPOS_BINARY_DIR=${PROJECT_BINARY_DIR}"
    DISCOVERY_TIMEOUT 60)
endfunction()

add_library(accelpos_test_support INTERFACE)
target_include_directories(accelpos_test_support INTERFACE "${PROJECT_SOURCE_DIR}")
target_compile_definitions(accelpos_test_support INTERFACE
  ACCELPOS_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  ACCELPOS_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")

file(GLOB _core_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/core/*")
foreach(_d ${_core_dirs})
  if(IS_DIRECTORY "${_d}")
    accelpos_add_test_dir("${_d}" accelpos_core)
  endif()
endforeach()

if(ACCELPOS_BUILD_SERVICE)
  foreach(_comp storage server)
    if(IS_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/${_comp}")
      accelpos_add_test_dir("${CMAKE_CURRENT_SOURCE_DIR}/${_comp}" accelpos_${_comp})
    endif()
  endforeach()
endif()
if(IS_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/client")
  accelpos_add_test_dir("${CMAKE_CURRENT_SOURCE_DIR}/client" accelpos_core)
endif()

# The CLI against scripted gRPC servers in the test process (client/scripted: the retry rules of
# the networked commands, deterministically); they need the generated stubs.
if(ACCELPOS_BUILD_SERVICE AND IS_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/client/scripted")
  accelpos_add_test_dir("${CMAKE_CURRENT_SOURCE_DIR}/client/scripted" accelpos_core accelpos_proto)
  target_sources(accelpos_test_client_scripted PRIVATE
    "${CMAKE_CURRENT_SOURCE_DIR}/client/cli_testing.cc")
endif()

# Integration tests run the real binaries as subprocesses: build them first.
foreach(_t accelpos_test_server accelpos_test_client accelpos_test_client_scripted)
  if(TARGET ${_t})
    add_dependencies(${_t} accelpos)
    if(TARGET accelpos-server)
      add_dependencies(${_t} accelpos-server)
    endif()
  endif()
endforeach()

# The Python gateway example (scripts/gateway.py) against the real server: the proto is usable
# outside C++. The script exits 77 (SKIPPED) without Debian's python3-grpcio/python3-protobuf
# or /usr/bin/grpc_python_plugin (scripts/setup --profile test installs them).
if(ACCELPOS_BUILD_SERVICE AND TARGET accelpos-server)
  add_test(NAME python_gateway
    COMMAND bash "${CMAKE_CURRENT_SOURCE_DIR}/server/python_gateway_test.sh"
            $<TARGET_FILE:accelpos> $<TARGET_FILE:accelpos-server> "${PROJECT_SOURCE_DIR}")
  set_tests_properties(python_gateway PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
endif()
