# Strata: header-only C++20 tensor + reverse-mode autodiff library.
cmake_minimum_required(VERSION 3.21)  # PROJECT_IS_TOP_LEVEL

# ccache, unless the user already chose a launcher (cache, -D or environment).
option(STRATA_USE_CCACHE "Use ccache as the compiler launcher when found" ON)
if(STRATA_USE_CCACHE AND NOT DEFINED CMAKE_CXX_COMPILER_LAUNCHER
   AND NOT DEFINED ENV{CMAKE_CXX_COMPILER_LAUNCHER})
  find_program(STRATA_CCACHE_PROGRAM ccache)
  if(STRATA_CCACHE_PROGRAM)
    set(CMAKE_CXX_COMPILER_LAUNCHER "${STRATA_CCACHE_PROGRAM}")
  endif()
endif()

project(strata VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Header-only C++20 tensor and reverse-mode autodiff library")

if(PROJECT_IS_TOP_LEVEL AND NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  set_property(CACHE CMAKE_BUILD_TYPE PROPERTY STRINGS Debug Release RelWithDebInfo MinSizeRel)
endif()

if(PROJECT_IS_TOP_LEVEL)
  set(CMAKE_CXX_STANDARD 20)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
  set(CMAKE_CXX_EXTENSIONS OFF)
  set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
endif()

list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# ---------------------------------------------------------------- options
option(STRATA_BUILD_TESTS      "Build the strata tests"      ${PROJECT_IS_TOP_LEVEL})
option(STRATA_BUILD_EXAMPLES   "Build the strata examples"   ${PROJECT_IS_TOP_LEVEL})
option(STRATA_BUILD_BENCHMARKS "Build the strata benchmarks" ${PROJECT_IS_TOP_LEVEL})
option(STRATA_PORTABLE "No -march=native for strata's own targets; defines STRATA_PORTABLE=1" OFF)
option(STRATA_INSTALL  "Generate strata's install and package-config rules" ${PROJECT_IS_TOP_LEVEL})
set(STRATA_SANITIZE "" CACHE STRING
    "Sanitizers for strata's own targets, e.g. address,undefined (empty: none)")
set(STRATA_INSTALL_CMAKEDIR "${CMAKE_INSTALL_DATADIR}/cmake/strata" CACHE STRING
    "Install directory of strataConfig.cmake, relative to the prefix")

# ---------------------------------------------------------------- core target
find_package(Eigen3 3.4 CONFIG REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)

add_library(strata INTERFACE)
add_library(strata::strata ALIAS strata)
set_target_properties(strata PROPERTIES EXPORT_NAME strata)
target_compile_features(strata INTERFACE cxx_std_20)
target_include_directories(strata INTERFACE
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(strata INTERFACE Eigen3::Eigen OpenMP::OpenMP_CXX)
if(STRATA_PORTABLE)
  target_compile_definitions(strata INTERFACE STRATA_PORTABLE=1)
endif()

# ---------------------------------------------------------------- optional components
# Each is an INTERFACE target that only carries its dependency, created only if found.
set(STRATA_COMPONENTS "")

# strata::io: files (safetensors, .npy, checkpoints) and the training-run
# utilities on them (strata/io.hpp, strata/train.hpp), which read and write
# JSON with nlohmann_json. Strata's own tests and examples need it.
if(PROJECT_IS_TOP_LEVEL OR STRATA_BUILD_TESTS OR STRATA_BUILD_EXAMPLES OR STRATA_BUILD_BENCHMARKS)
  find_package(nlohmann_json 3 CONFIG REQUIRED)
else()
  find_package(nlohmann_json 3 CONFIG QUIET)
endif()
if(nlohmann_json_FOUND)
  add_library(strata_io INTERFACE)
  add_library(strata::io ALIAS strata_io)
  set_target_properties(strata_io PROPERTIES EXPORT_NAME io)
  target_link_libraries(strata_io INTERFACE strata nlohmann_json::nlohmann_json)
  list(APPEND STRATA_COMPONENTS io)
endif()

find_package(SuiteSparse QUIET COMPONENTS CHOLMOD SPQR UMFPACK)
if(SuiteSparse_FOUND)
  add_library(strata_sparse INTERFACE)
  add_library(strata::sparse ALIAS strata_sparse)
  set_target_properties(strata_sparse PROPERTIES EXPORT_NAME sparse)
  target_link_libraries(strata_sparse INTERFACE
    strata SuiteSparse::CHOLMOD SuiteSparse::SPQR SuiteSparse::UMFPACK)
  list(APPEND STRATA_COMPONENTS sparse)
endif()

include(StrataNLoptHint)
find_package(NLopt CONFIG QUIET)
strata_nlopt_target(_strata_nlopt_target)
if(_strata_nlopt_target)
  add_library(strata_nlopt INTERFACE)
  add_library(strata::nlopt ALIAS strata_nlopt)
  set_target_properties(strata_nlopt PROPERTIES EXPORT_NAME nlopt)
  target_link_libraries(strata_nlopt INTERFACE strata ${_strata_nlopt_target})
  list(APPEND STRATA_COMPONENTS nlopt)
endif()

find_package(MPI QUIET COMPONENTS CXX)
if(MPI_CXX_FOUND)
  add_library(strata_mpi INTERFACE)
  add_library(strata::mpi ALIAS strata_mpi)
  set_target_properties(strata_mpi PROPERTIES EXPORT_NAME mpi)
  target_link_libraries(strata_mpi INTERFACE strata MPI::MPI_CXX)
  list(APPEND STRATA_COMPONENTS mpi)
endif()

list(JOIN STRATA_COMPONENTS " " _strata_found_text)
message(STATUS "strata ${PROJECT_VERSION}: optional components found: "
               "[${_strata_found_text}] of [io sparse nlopt mpi]")

# ---------------------------------------------------------------- own-target settings
# strata_warnings / strata_dev are for strata's own tests, examples and benchmarks only;
# they are never installed or exported.
if(PROJECT_IS_TOP_LEVEL OR STRATA_BUILD_TESTS OR STRATA_BUILD_EXAMPLES OR STRATA_BUILD_BENCHMARKS)
  include(StrataTargetOptions)
endif()

# ---------------------------------------------------------------- subdirectories
# The GeoLAM example library (geolam::common, geolam::video) comes first: the
# example programs and their tests (in tests/) both link it.
# strata::precompiled: the float and double instantiations of the tensor core,
# autograd, ops and attention (include/strata/precompiled/instantiations.inc),
# compiled once. What links it compiles with STRATA_PRECOMPILED=1, which
# declares those instantiations extern (strata/precompiled/extern.hpp); the
# headers stay header-only for everyone else. It is compiled with the flags of
# strata's own targets (-march=native unless STRATA_PORTABLE), and passes its
# -march on to what links it, whose inlined kernels must be those of the same
# instruction set; a file compiled for another set anyway fails to link
# (precompiled/isa_tag.hpp).
option(STRATA_PRECOMPILED_LIBRARY
       "Build strata::precompiled and link strata's own tests, examples and benchmarks to it"
       ${PROJECT_IS_TOP_LEVEL})
if(STRATA_PRECOMPILED_LIBRARY)
  include(StrataTargetOptions)
  add_library(strata_precompiled STATIC src/precompiled/float.cpp src/precompiled/double.cpp)
  add_library(strata::precompiled ALIAS strata_precompiled)
  set_target_properties(strata_precompiled PROPERTIES EXPORT_NAME precompiled POSITION_INDEPENDENT_CODE ON)
  # strata_dev (warnings, -march, sanitizers) is strata's own build setting,
  # left out of the installed target.
  target_link_libraries(strata_precompiled PUBLIC strata PRIVATE $<BUILD_INTERFACE:strata_dev>)
  target_compile_definitions(strata_precompiled INTERFACE STRATA_PRECOMPILED=1)
  if(NOT STRATA_PORTABLE AND STRATA_HAVE_MARCH_NATIVE)
    target_compile_options(strata_precompiled INTERFACE -march=native)
  endif()
endif()

if((STRATA_BUILD_EXAMPLES OR STRATA_BUILD_TESTS) AND EXISTS "${PROJECT_SOURCE_DIR}/examples/geolam/geolam.cmake")
  include("${PROJECT_SOURCE_DIR}/examples/geolam/geolam.cmake")
endif()
if(STRATA_BUILD_TESTS)
  include(CTest)
  enable_testing()
  add_subdirectory(tests)
  if(EXISTS "${PROJECT_SOURCE_DIR}/docs/CMakeLists.txt")
    add_subdirectory(docs)
  endif()
endif()
if(STRATA_BUILD_EXAMPLES AND EXISTS "${PROJECT_SOURCE_DIR}/examples/CMakeLists.txt")
  add_subdirectory(examples)
endif()
if(STRATA_BUILD_BENCHMARKS AND EXISTS "${PROJECT_SOURCE_DIR}/benchmarks/CMakeLists.txt")
  add_subdirectory(benchmarks)
endif()

# ---------------------------------------------------------------- install + export
if(STRATA_INSTALL)
  install(TARGETS strata EXPORT strataTargets)
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  install(EXPORT strataTargets NAMESPACE strata::
          FILE strataTargets.cmake DESTINATION ${STRATA_INSTALL_CMAKEDIR})

  # One export set per component, so the core package never references a
  # dependency the consumer did not ask for.
  # strata::precompiled installs as a component too: a static library built for
  # this machine's instruction set (a consumer built for another one fails to
  # link, naming the set: precompiled/isa_tag.hpp).
  set(_strata_installed_components ${STRATA_COMPONENTS})
  if(TARGET strata_precompiled)
    list(APPEND _strata_installed_components precompiled)
  endif()
  foreach(_comp IN LISTS _strata_installed_components)
    install(TARGETS strata_${_comp} EXPORT strata_${_comp}Targets)
    install(EXPORT strata_${_comp}Targets NAMESPACE strata::
            FILE strata_${_comp}Targets.cmake DESTINATION ${STRATA_INSTALL_CMAKEDIR})
  endforeach()

  configure_package_config_file(
    cmake/strataConfig.cmake.in "${PROJECT_BINARY_DIR}/strataConfig.cmake"
    INSTALL_DESTINATION ${STRATA_INSTALL_CMAKEDIR})
  write_basic_package_version_file(
    "${PROJECT_BINARY_DIR}/strataConfigVersion.cmake"
    VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion ARCH_INDEPENDENT)
  install(FILES
    "${PROJECT_BINARY_DIR}/strataConfig.cmake"
    "${PROJECT_BINARY_DIR}/strataConfigVersion.cmake"
    cmake/FindSuiteSparse.cmake
    cmake/StrataNLoptHint.cmake
    DESTINATION ${STRATA_INSTALL_CMAKEDIR})
  install(FILES LICENSE DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/strata OPTIONAL)
endif()
