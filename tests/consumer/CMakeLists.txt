# A project outside strata that uses it in each of the ways a user can:
#   cmake -S tests/consumer -B build-consumer -DCONSUMER_MODE=package      -DCMAKE_PREFIX_PATH=<prefix>
#   cmake -S tests/consumer -B build-consumer -DCONSUMER_MODE=subdir       -DSTRATA_SOURCE_DIR=<strata>
#   cmake -S tests/consumer -B build-consumer -DCONSUMER_MODE=fetchcontent -DSTRATA_SOURCE_DIR=<strata>
# add -DSTRATA_PRECOMPILED_LIBRARY=ON to link the consumer to strata::precompiled
# (subdir, fetchcontent: built from source; package: the installed component).
cmake_minimum_required(VERSION 3.21)
project(consumer LANGUAGES CXX)

set(CONSUMER_MODE "package" CACHE STRING "How to get strata: package, subdir or fetchcontent")
set_property(CACHE CONSUMER_MODE PROPERTY STRINGS package subdir fetchcontent)
get_filename_component(_default_strata_dir "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
set(STRATA_SOURCE_DIR "${_default_strata_dir}" CACHE PATH "strata source tree (subdir and fetchcontent modes)")

if(CONSUMER_MODE STREQUAL "subdir")
  add_subdirectory("${STRATA_SOURCE_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/strata")
elseif(CONSUMER_MODE STREQUAL "fetchcontent")
  # A local source tree, as CI has no network; a user would give GIT_REPOSITORY
  # and GIT_TAG instead, and nothing else changes.
  include(FetchContent)
  FetchContent_Declare(strata SOURCE_DIR "${STRATA_SOURCE_DIR}")
  FetchContent_MakeAvailable(strata)
elseif(CONSUMER_MODE STREQUAL "package")
  set(_components io)
  if(STRATA_PRECOMPILED_LIBRARY)
    list(APPEND _components precompiled)
  endif()
  find_package(strata 0.1 CONFIG REQUIRED COMPONENTS ${_components} OPTIONAL_COMPONENTS sparse nlopt mpi)
  message(STATUS "consumer: strata ${strata_VERSION} from ${strata_DIR}")
else()
  message(FATAL_ERROR "CONSUMER_MODE must be package, subdir or fetchcontent, not '${CONSUMER_MODE}'")
endif()

add_executable(consumer main.cpp)
# ISO C++20, as -Wpedantic means it (not g++'s GNU dialect).
set_target_properties(consumer PROPERTIES CXX_EXTENSIONS OFF)
# strata::io: main.cpp includes strata/io.hpp and strata/train.hpp (nlohmann_json).
target_link_libraries(consumer PRIVATE strata::strata strata::io)
# The optional components, where strata found their dependencies: each has
# its source file <component>.cpp and defines CONSUMER_HAVE_<COMPONENT>.
set(_used "")
foreach(_comp sparse nlopt mpi)
  if(TARGET strata::${_comp})
    string(TOUPPER "${_comp}" _COMP)
    target_sources(consumer PRIVATE ${_comp}.cpp)
    target_link_libraries(consumer PRIVATE strata::${_comp})
    target_compile_definitions(consumer PRIVATE CONSUMER_HAVE_${_COMP}=1)
    list(APPEND _used ${_comp})
  endif()
endforeach()
if(STRATA_PRECOMPILED_LIBRARY)
  target_link_libraries(consumer PRIVATE strata::precompiled)
  list(APPEND _used precompiled)
endif()
list(JOIN _used " " _used)
message(STATUS "consumer (${CONSUMER_MODE}): strata::strata and [${_used}]")

# A user's strict warnings, on the consumer alone: any warning from a strata
# header fails the build. An installed package's include directory would be a
# system one (-isystem, no warnings), so it is made an ordinary one here
# (CMake 3.25 and later; its dependencies' stay system ones).
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(consumer PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Werror)
endif()
# strata::precompiled compiles what links it with -march=native. On AVX-512,
# g++ 12 then reports "'__Y' may be used uninitialized" inside its own
# intrinsic headers (GCC bug 105593, fixed in 13), wherever an optimized build
# inlines them; the report is about GCC's headers, not about strata's code or
# the consumer's.
if(STRATA_PRECOMPILED_LIBRARY AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU"
   AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  target_compile_options(consumer PRIVATE -Wno-maybe-uninitialized)
endif()
if(CONSUMER_MODE STREQUAL "package" AND CMAKE_VERSION VERSION_GREATER_EQUAL 3.25)
  set_property(TARGET strata::strata PROPERTY SYSTEM OFF)
endif()

# main.cpp, sparse.cpp, nlopt.cpp and mpi.cpp include every public header of the tree
# they are built against; a header added without them fails here.
if(CONSUMER_MODE STREQUAL "package")
  get_target_property(_strata_include strata::strata INTERFACE_INCLUDE_DIRECTORIES)
  list(GET _strata_include 0 _strata_include)
else()
  set(_strata_include "${STRATA_SOURCE_DIR}/include")
endif()
file(GLOB_RECURSE _strata_headers RELATIVE "${_strata_include}" "${_strata_include}/strata/*.hpp")
set(_consumer_text "")
foreach(_src main.cpp sparse.cpp nlopt.cpp mpi.cpp)
  file(READ "${CMAKE_CURRENT_SOURCE_DIR}/${_src}" _text)
  string(APPEND _consumer_text "${_text}")
endforeach()
set(_missing "")
foreach(_h IN LISTS _strata_headers)
  string(FIND "${_consumer_text}" "#include <${_h}>" _at)
  if(_at EQUAL -1)
    list(APPEND _missing "${_h}")
  endif()
endforeach()
if(_missing)
  list(JOIN _missing ", " _missing)
  message(FATAL_ERROR "consumer: public headers no consumer source includes: ${_missing}")
endif()
