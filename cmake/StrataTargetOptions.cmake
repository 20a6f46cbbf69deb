# Settings for strata's OWN targets (tests, examples, benchmarks).  Nothing here
# is installed or exported: consumers of strata::strata choose their own flags.
include_guard(GLOBAL)
include(CheckCXXCompilerFlag)

# Warnings.
if(NOT TARGET strata_warnings)
  add_library(strata_warnings INTERFACE)
  if(MSVC)
    target_compile_options(strata_warnings INTERFACE /W4)
  else()
    target_compile_options(strata_warnings INTERFACE -Wall -Wextra -Wpedantic)
    # GCC 12 flags its own AVX-512 intrinsics (`__Y = __Y` in _mm512_undefined_*, both
    # as "is used" and as "may be used" uninitialized;
    # GCC bug 105593, fixed in 13) wherever Eigen or our kernels inline them under
    # -march=native; the reports point into GCC's headers, never at our code.
    # clang's -Wuninitialized and the sanitizer CI pass still check ours.
    if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
      target_compile_options(strata_warnings INTERFACE -Wno-maybe-uninitialized -Wno-uninitialized)
    endif()
  endif()
endif()

# Everything else a project target gets: warnings, -march=native unless
# STRATA_PORTABLE, sanitizers from STRATA_SANITIZE.
if(NOT TARGET strata_dev)
  add_library(strata_dev INTERFACE)
  target_link_libraries(strata_dev INTERFACE strata_warnings)

  if(NOT STRATA_PORTABLE)
    check_cxx_compiler_flag(-march=native STRATA_HAVE_MARCH_NATIVE)
    if(STRATA_HAVE_MARCH_NATIVE)
      target_compile_options(strata_dev INTERFACE -march=native)
    endif()
  endif()

  if(STRATA_SANITIZE)
    set(_strata_san_flags -fsanitize=${STRATA_SANITIZE} -fno-omit-frame-pointer)
    if(STRATA_SANITIZE MATCHES "undefined")
      list(APPEND _strata_san_flags -fno-sanitize-recover=undefined)
    endif()
    target_compile_options(strata_dev INTERFACE ${_strata_san_flags})
    target_link_options(strata_dev INTERFACE ${_strata_san_flags})
    message(STATUS "strata: sanitizers for own targets: ${_strata_san_flags}")
    unset(_strata_san_flags)
  endif()
endif()

# strata_target_options(<target>): link strata::strata and the project settings.
function(strata_target_options target)
  target_link_libraries(${target} PRIVATE strata::strata strata_dev)
  if(TARGET strata_io)
    target_link_libraries(${target} PRIVATE strata::io)
  endif()
  # The compiled float/double instantiations, when built (STRATA_PRECOMPILED_LIBRARY).
  if(TARGET strata_precompiled)
    target_link_libraries(${target} PRIVATE strata::precompiled)
  endif()
endfunction()
