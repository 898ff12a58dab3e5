# Warnings as errors on our own code only. Third-party headers come in as SYSTEM includes
# (imported targets do that by default); generated proto code uses accelpos_no_werror.
add_library(accelpos_warnings INTERFACE)
target_compile_options(accelpos_warnings INTERFACE -Wall -Wextra -Wpedantic -Werror)

# Adds one library per component from the .cc files below DIR (recursive). New files are
# picked up on the next build (CONFIGURE_DEPENDS), so sub-folders need no CMake edits.
function(accelpos_glob_sources out_var dir)
  file(GLOB_RECURSE _srcs CONFIGURE_DEPENDS "${dir}/*.cc")
  set(${out_var} ${_srcs} PARENT_SCOPE)
endfunction()
