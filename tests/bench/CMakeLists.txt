# One benchmark program per *_bench.cc. Built in the default portable configuration unless a
# preset says otherwise; each program prints the build type in its context (see bench_main).
file(GLOB _benches CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc")
foreach(_b ${_benches})
  get_filename_component(_name "${_b}" NAME_WE)
  # storage_bench.cc / storage_*_bench.cc need accelpos_storage (only with the service part).
  set(_is_storage_bench FALSE)
  if(_name MATCHES "^storage(_.+)?_bench$")
    set(_is_storage_bench TRUE)
    if(NOT TARGET accelpos_storage)
      continue()
    endif()
  endif()
  add_executable(accelpos_${_name} "${_b}")
  target_link_libraries(accelpos_${_name} PRIVATE accelpos_core benchmark::benchmark_main accelpos_warnings)
  target_compile_definitions(accelpos_${_name} PRIVATE ACCELPOS_BUILD_TYPE="${CMAKE_BUILD_TYPE}")
  if(_is_storage_bench)
    target_link_libraries(accelpos_${_name} PRIVATE accelpos_storage)
    target_compile_definitions(accelpos_${_name} PRIVATE
      ACCELPOS_BENCH_DEFAULT_DIR="${PROJECT_BINARY_DIR}")
  endif()
endforeach()
