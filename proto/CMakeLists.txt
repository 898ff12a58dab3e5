# accelpos_proto: C++ code generated once from proto/accelpos/v1/*.proto, plus the standard
# grpc.health.v1 stubs generated from Debian's own copy (package grpc-proto; service.md: no
# copy in the repo). Generated code is compiled without -Werror (accelpos_warnings not linked).
find_program(ACCELPOS_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
set(_gen_dir "${CMAKE_CURRENT_BINARY_DIR}/gen")
file(MAKE_DIRECTORY "${_gen_dir}")

set(ACCELPOS_HEALTH_PROTO_ROOT "/usr/share/grpc-proto" CACHE PATH "Root of Debian's grpc-proto files")
file(GLOB ACCELPOS_PROTOS CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/accelpos/v1/*.proto")

set(_generated)
function(accelpos_generate proto root)
  file(RELATIVE_PATH _rel "${root}" "${proto}")
  string(REGEX REPLACE "\\.proto$" "" _stem "${_rel}")
  set(_outs "${_gen_dir}/${_stem}.pb.cc" "${_gen_dir}/${_stem}.pb.h"
            "${_gen_dir}/${_stem}.grpc.pb.cc" "${_gen_dir}/${_stem}.grpc.pb.h")
  add_custom_command(
    OUTPUT ${_outs}
    COMMAND protobuf::protoc
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --proto_path=${ACCELPOS_HEALTH_PROTO_ROOT}
      --cpp_out=${_gen_dir} --grpc_out=${_gen_dir}
      --plugin=protoc-gen-grpc=${ACCELPOS_GRPC_CPP_PLUGIN}
      "${proto}"
    DEPENDS "${proto}" protobuf::protoc
    COMMENT "protoc ${_rel}")
  set(_generated ${_generated} ${_outs} PARENT_SCOPE)
endfunction()

foreach(_p ${ACCELPOS_PROTOS})
  accelpos_generate("${_p}" "${CMAKE_CURRENT_SOURCE_DIR}")
endforeach()
accelpos_generate("${ACCELPOS_HEALTH_PROTO_ROOT}/grpc/health/v1/health.proto" "${ACCELPOS_HEALTH_PROTO_ROOT}")

add_library(accelpos_proto STATIC ${_generated})
target_include_directories(accelpos_proto SYSTEM PUBLIC "${_gen_dir}")
target_link_libraries(accelpos_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
