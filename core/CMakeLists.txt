# accelpos_core: pure numerics and file formats. Eigen, nlohmann-json, fmt and zstd (the
# checkpoint format) only: never gRPC or SQLite (the server and the CLI share this code, so
# offline == online).
accelpos_glob_sources(ACCELPOS_CORE_SOURCES "${CMAKE_CURRENT_SOURCE_DIR}")
add_library(accelpos_core STATIC ${ACCELPOS_CORE_SOURCES})
target_include_directories(accelpos_core PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(accelpos_core
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json fmt::fmt
  PRIVATE accelpos_warnings zstd::libzstd_shared)
target_compile_features(accelpos_core PUBLIC cxx_std_20)
