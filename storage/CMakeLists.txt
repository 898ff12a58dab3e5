#accelpos_storage : versioned calibrations, sensor sets, sessions, checkpoints and results in
#SQLite.Depends on core types and SQLite only(never gRPC) : the server, the CLI
#(calib compute -- store) and the tests use it.store.h is the seam for other back ends.
accelpos_glob_sources(ACCELPOS_STORAGE_SOURCES "${CMAKE_CURRENT_SOURCE_DIR}")
    add_library(accelpos_storage STATIC ${ACCELPOS_STORAGE_SOURCES})
        target_link_libraries(accelpos_storage PUBLIC accelpos_core Threads::Threads PRIVATE
                                  SQLite::SQLite3 accelpos_warnings)
