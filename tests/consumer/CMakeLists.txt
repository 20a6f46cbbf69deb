# A project outside strata that uses it, either as an installed package or
# through add_subdirectory:
#   cmake -S tests/consumer -B build-consumer -DCONSUMER_MODE=package -DCMAKE_PREFIX_PATH=<prefix>
#   cmake -S tests/consumer -B build-consumer -DCONSUMER_MODE=subdir  -DSTRATA_SOURCE_DIR=<strata>
cmake_minimum_required(VERSION 3.21)
project(consumer LANGUAGES CXX)

set(CONSUMER_MODE "package" CACHE STRING "How to get strata: package or subdir")
set_property(CACHE CONSUMER_MODE PROPERTY STRINGS package subdir)
get_filename_component(_default_strata_dir "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
set(STRATA_SOURCE_DIR "${_default_strata_dir}" CACHE PATH "strata source tree (subdir mode)")

if(CONSUMER_MODE STREQUAL "subdir")
  add_subdirectory("${STRATA_SOURCE_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/strata")
elseif(CONSUMER_MODE STREQUAL "package")
  find_package(strata 0.1 CONFIG REQUIRED)
  message(STATUS "consumer: strata ${strata_VERSION} from ${strata_DIR}")
else()
  message(FATAL_ERROR "CONSUMER_MODE must be package or subdir, not '${CONSUMER_MODE}'")
endif()

add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE strata::strata)
