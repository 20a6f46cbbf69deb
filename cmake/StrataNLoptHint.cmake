# Helpers for finding NLopt's C++ library (used by strata's build and by the
# installed strataConfig.cmake).
#
# Debian installs two NLoptConfig.cmake files: cmake/nlopt (C library,
# NLopt::nlopt) and cmake/nlopt_cxx (C++ library, NLopt::nlopt_cxx).  Prefer the
# C++ one: hint NLopt_DIR at it if the user did not choose.
if(NOT NLopt_DIR AND NOT DEFINED ENV{NLopt_DIR})
  foreach(_strata_nlopt_dir
      "/usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/cmake/nlopt_cxx"
      "/usr/lib/cmake/nlopt_cxx"
      "/usr/lib64/cmake/nlopt_cxx")
    if(EXISTS "${_strata_nlopt_dir}/NLoptConfig.cmake")
      set(NLopt_DIR "${_strata_nlopt_dir}" CACHE PATH "Directory of NLoptConfig.cmake")
      break()
    endif()
  endforeach()
  unset(_strata_nlopt_dir)
endif()

# strata_nlopt_target(<out-var>): the imported NLopt target to link, or "" if none.
function(strata_nlopt_target out)
  if(TARGET NLopt::nlopt_cxx)
    set(${out} NLopt::nlopt_cxx PARENT_SCOPE)
  elseif(TARGET NLopt::nlopt)
    set(${out} NLopt::nlopt PARENT_SCOPE)
  else()
    set(${out} "" PARENT_SCOPE)
  endif()
endfunction()
