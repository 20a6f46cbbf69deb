#[=======================================================================[.rst:
FindSuiteSparse
---------------

Finds SuiteSparse libraries and defines imported targets named the way
SuiteSparse 7's own CMake packages name them::

  SuiteSparse::SuiteSparseConfig  SuiteSparse::AMD      SuiteSparse::CAMD
  SuiteSparse::COLAMD             SuiteSparse::CCOLAMD  SuiteSparse::CHOLMOD
  SuiteSparse::SPQR               SuiteSparse::UMFPACK  SuiteSparse::KLU
  SuiteSparse::BTF                SuiteSparse::LDL      SuiteSparse::CXSparse
  SuiteSparse::RBio

If SuiteSparse's own per-library CMake configs exist (SuiteSparse >= 7) they are
used; otherwise headers and libraries are searched directly (e.g. Debian 12's
libsuitesparse-dev 5.x, headers in include/suitesparse).

Usage::

  find_package(SuiteSparse [version] [REQUIRED] [COMPONENTS CHOLMOD SPQR ...])

Without COMPONENTS every library that is found gets a target; only
SuiteSparseConfig is then required.  Requested components pull in the
components they depend on.

Result variables: ``SuiteSparse_FOUND``, ``SuiteSparse_VERSION``,
``SuiteSparse_INCLUDE_DIRS``, ``SuiteSparse_LIBRARIES``,
``SuiteSparse_<C>_FOUND`` and cache entries ``SuiteSparse_<C>_LIBRARY``,
``SuiteSparse_INCLUDE_DIR``.
#]=======================================================================]

include(FindPackageHandleStandardArgs)

# component -> library base name, header, in-package dependencies, config-package name
set(_ss_all SuiteSparseConfig AMD CAMD COLAMD CCOLAMD CHOLMOD SPQR UMFPACK KLU BTF LDL CXSparse RBio)
set(_ss_lib_SuiteSparseConfig suitesparseconfig)
set(_ss_lib_AMD      amd)
set(_ss_lib_CAMD     camd)
set(_ss_lib_COLAMD   colamd)
set(_ss_lib_CCOLAMD  ccolamd)
set(_ss_lib_CHOLMOD  cholmod)
set(_ss_lib_SPQR     spqr)
set(_ss_lib_UMFPACK  umfpack)
set(_ss_lib_KLU      klu)
set(_ss_lib_BTF      btf)
set(_ss_lib_LDL      ldl)
set(_ss_lib_CXSparse cxsparse)
set(_ss_lib_RBio     rbio)
set(_ss_hdr_SuiteSparseConfig SuiteSparse_config.h)
set(_ss_hdr_AMD      amd.h)
set(_ss_hdr_CAMD     camd.h)
set(_ss_hdr_COLAMD   colamd.h)
set(_ss_hdr_CCOLAMD  ccolamd.h)
set(_ss_hdr_CHOLMOD  cholmod.h)
set(_ss_hdr_SPQR     SuiteSparseQR.hpp)
set(_ss_hdr_UMFPACK  umfpack.h)
set(_ss_hdr_KLU      klu.h)
set(_ss_hdr_BTF      btf.h)
set(_ss_hdr_LDL      ldl.h)
set(_ss_hdr_CXSparse cs.h)
set(_ss_hdr_RBio     RBio.h)
set(_ss_dep_SuiteSparseConfig "")
set(_ss_dep_AMD      SuiteSparseConfig)
set(_ss_dep_CAMD     SuiteSparseConfig)
set(_ss_dep_COLAMD   SuiteSparseConfig)
set(_ss_dep_CCOLAMD  SuiteSparseConfig)
set(_ss_dep_CHOLMOD  SuiteSparseConfig AMD CAMD COLAMD CCOLAMD)
set(_ss_dep_SPQR     SuiteSparseConfig CHOLMOD)
set(_ss_dep_UMFPACK  SuiteSparseConfig AMD CHOLMOD)
set(_ss_dep_KLU      SuiteSparseConfig AMD COLAMD BTF)
set(_ss_dep_BTF      SuiteSparseConfig)
set(_ss_dep_LDL      SuiteSparseConfig)
set(_ss_dep_CXSparse "")
set(_ss_dep_RBio     SuiteSparseConfig)
set(_ss_cfg_SuiteSparseConfig SuiteSparse_config)

# Which components to look for: the requested ones plus their dependencies.
if(SuiteSparse_FIND_COMPONENTS)
  set(_ss_want "")
  set(_ss_queue ${SuiteSparse_FIND_COMPONENTS})
  while(_ss_queue)
    list(POP_FRONT _ss_queue _ss_c)
    if(NOT _ss_c IN_LIST _ss_all)
      set(SuiteSparse_${_ss_c}_FOUND FALSE)
      if(NOT SuiteSparse_FIND_QUIETLY)
        message(WARNING "FindSuiteSparse: unknown component '${_ss_c}' (known: ${_ss_all})")
      endif()
      continue()
    endif()
    if(NOT _ss_c IN_LIST _ss_want)
      list(APPEND _ss_want ${_ss_c})
      list(APPEND _ss_queue ${_ss_dep_${_ss_c}})
    endif()
  endwhile()
else()
  set(_ss_want ${_ss_all})
endif()

# 1. SuiteSparse >= 7 installs one CMake config per library; use them if present.
foreach(_ss_c IN LISTS _ss_want)
  if(NOT TARGET SuiteSparse::${_ss_c})
    if(DEFINED _ss_cfg_${_ss_c})
      set(_ss_pkg ${_ss_cfg_${_ss_c}})
    else()
      set(_ss_pkg ${_ss_c})
    endif()
    find_package(${_ss_pkg} CONFIG QUIET)
  endif()
endforeach()

# 2. Otherwise search headers and libraries directly.
find_path(SuiteSparse_INCLUDE_DIR NAMES SuiteSparse_config.h
  PATH_SUFFIXES suitesparse include/suitesparse
  DOC "Directory holding SuiteSparse_config.h")
mark_as_advanced(SuiteSparse_INCLUDE_DIR)

set(SuiteSparse_VERSION "")
if(SuiteSparse_INCLUDE_DIR AND EXISTS "${SuiteSparse_INCLUDE_DIR}/SuiteSparse_config.h")
  file(STRINGS "${SuiteSparse_INCLUDE_DIR}/SuiteSparse_config.h" _ss_ver_lines
       REGEX "#define[ \t]+SUITESPARSE_(MAIN|SUB|SUBSUB)_VERSION[ \t]+[0-9]+")
  foreach(_ss_part MAIN SUB SUBSUB)
    string(REGEX MATCH "SUITESPARSE_${_ss_part}_VERSION[ \t]+([0-9]+)" _ss_m "${_ss_ver_lines}")
    set(_ss_v_${_ss_part} "${CMAKE_MATCH_1}")
  endforeach()
  if(NOT _ss_v_MAIN STREQUAL "")
    set(SuiteSparse_VERSION "${_ss_v_MAIN}.${_ss_v_SUB}.${_ss_v_SUBSUB}")
  endif()
endif()

set(SuiteSparse_LIBRARIES "")
foreach(_ss_c IN LISTS _ss_want)
  if(TARGET SuiteSparse::${_ss_c})
    set(SuiteSparse_${_ss_c}_FOUND TRUE)
    list(APPEND SuiteSparse_LIBRARIES SuiteSparse::${_ss_c})
    continue()
  endif()
  find_library(SuiteSparse_${_ss_c}_LIBRARY NAMES ${_ss_lib_${_ss_c}}
    DOC "SuiteSparse ${_ss_c} library")
  mark_as_advanced(SuiteSparse_${_ss_c}_LIBRARY)
  set(_ss_hdr_ok FALSE)
  if(SuiteSparse_INCLUDE_DIR AND EXISTS "${SuiteSparse_INCLUDE_DIR}/${_ss_hdr_${_ss_c}}")
    set(_ss_hdr_ok TRUE)
  endif()
  if(SuiteSparse_${_ss_c}_LIBRARY AND _ss_hdr_ok)
    set(SuiteSparse_${_ss_c}_FOUND TRUE)
    list(APPEND SuiteSparse_LIBRARIES SuiteSparse::${_ss_c})
  else()
    set(SuiteSparse_${_ss_c}_FOUND FALSE)
  endif()
endforeach()

# A component is only usable if its dependencies are.
foreach(_ss_c IN LISTS _ss_want)
  foreach(_ss_d IN LISTS _ss_dep_${_ss_c})
    if(NOT SuiteSparse_${_ss_d}_FOUND)
      set(SuiteSparse_${_ss_c}_FOUND FALSE)
    endif()
  endforeach()
endforeach()

set(_ss_required_vars SuiteSparse_INCLUDE_DIR)
if(NOT TARGET SuiteSparse::SuiteSparseConfig)
  list(APPEND _ss_required_vars SuiteSparse_SuiteSparseConfig_LIBRARY)
endif()
find_package_handle_standard_args(SuiteSparse
  REQUIRED_VARS ${_ss_required_vars}
  VERSION_VAR SuiteSparse_VERSION
  HANDLE_COMPONENTS)

# Imported targets for what was found by search (config packages made their own).
if(SuiteSparse_FOUND)
  set(SuiteSparse_INCLUDE_DIRS "${SuiteSparse_INCLUDE_DIR}")
  set(_ss_created "")
  foreach(_ss_c IN LISTS _ss_want)
    if(SuiteSparse_${_ss_c}_FOUND AND NOT TARGET SuiteSparse::${_ss_c})
      add_library(SuiteSparse::${_ss_c} UNKNOWN IMPORTED)
      set_target_properties(SuiteSparse::${_ss_c} PROPERTIES
        IMPORTED_LOCATION "${SuiteSparse_${_ss_c}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${SuiteSparse_INCLUDE_DIR}")
      list(APPEND _ss_created ${_ss_c})
    endif()
  endforeach()
  foreach(_ss_c IN LISTS _ss_created)
    foreach(_ss_d IN LISTS _ss_dep_${_ss_c})
      set_property(TARGET SuiteSparse::${_ss_c} APPEND PROPERTY
        INTERFACE_LINK_LIBRARIES SuiteSparse::${_ss_d})
    endforeach()
  endforeach()
endif()

foreach(_ss_v IN ITEMS _ss_all _ss_want _ss_queue _ss_c _ss_d _ss_pkg _ss_hdr_ok
        _ss_ver_lines _ss_m _ss_part _ss_v_MAIN _ss_v_SUB _ss_v_SUBSUB _ss_required_vars
        _ss_created)
  unset(${_ss_v})
endforeach()
