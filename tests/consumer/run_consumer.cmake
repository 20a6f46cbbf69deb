# cmake -P script: configure, build and run tests/consumer against strata.
#   -DMODE=subdir|package  -DSTRATA_SOURCE_DIR -DSTRATA_BUILD_DIR -DCONSUMER_SOURCE_DIR
#   -DCONSUMER_BINARY_DIR  -DINSTALL_PREFIX (package) -DBUILD_TYPE -DGENERATOR
#   -DMAKE_PROGRAM -DCXX_COMPILER -DCXX_LAUNCHER -DPREFIX_PATH
cmake_minimum_required(VERSION 3.21)

foreach(_v MODE STRATA_SOURCE_DIR CONSUMER_SOURCE_DIR CONSUMER_BINARY_DIR)
  if(NOT DEFINED ${_v} OR "${${_v}}" STREQUAL "")
    message(FATAL_ERROR "run_consumer.cmake: -D${_v}=... is required")
  endif()
endforeach()
if(NOT BUILD_TYPE)
  set(BUILD_TYPE Release)
endif()

function(run)
  string(REPLACE ";" " " _shown "${ARGN}")
  message(STATUS "consumer(${MODE}): ${_shown}")
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE _rc)
  if(NOT _rc EQUAL 0)
    message(FATAL_ERROR "consumer(${MODE}): command failed (${_rc}): ${_shown}")
  endif()
endfunction()

set(_prefix_path "${PREFIX_PATH}")
if(MODE STREQUAL "package")
  if(NOT INSTALL_PREFIX OR NOT STRATA_BUILD_DIR)
    message(FATAL_ERROR "run_consumer.cmake: package mode needs -DINSTALL_PREFIX and -DSTRATA_BUILD_DIR")
  endif()
  file(REMOVE_RECURSE "${INSTALL_PREFIX}")
  run(${CMAKE_COMMAND} --install "${STRATA_BUILD_DIR}" --prefix "${INSTALL_PREFIX}"
      --config "${BUILD_TYPE}")
  set(_prefix_path "${INSTALL_PREFIX};${PREFIX_PATH}")
elseif(NOT MODE STREQUAL "subdir")
  message(FATAL_ERROR "run_consumer.cmake: MODE must be subdir or package, not '${MODE}'")
endif()

file(REMOVE_RECURSE "${CONSUMER_BINARY_DIR}")
set(_configure ${CMAKE_COMMAND} -S "${CONSUMER_SOURCE_DIR}" -B "${CONSUMER_BINARY_DIR}"
    -DCONSUMER_MODE=${MODE} "-DSTRATA_SOURCE_DIR=${STRATA_SOURCE_DIR}"
    "-DCMAKE_BUILD_TYPE=${BUILD_TYPE}" "-DCMAKE_PREFIX_PATH=${_prefix_path}")
if(GENERATOR)
  list(APPEND _configure -G "${GENERATOR}")
endif()
if(MAKE_PROGRAM)
  list(APPEND _configure "-DCMAKE_MAKE_PROGRAM=${MAKE_PROGRAM}")
endif()
if(CXX_COMPILER)
  list(APPEND _configure "-DCMAKE_CXX_COMPILER=${CXX_COMPILER}")
endif()
if(CXX_LAUNCHER)
  list(APPEND _configure "-DCMAKE_CXX_COMPILER_LAUNCHER=${CXX_LAUNCHER}")
endif()
run(${_configure})
run(${CMAKE_COMMAND} --build "${CONSUMER_BINARY_DIR}" --config "${BUILD_TYPE}")

# Single- and multi-config generators put the executable in different places.
foreach(_exe "${CONSUMER_BINARY_DIR}/consumer" "${CONSUMER_BINARY_DIR}/${BUILD_TYPE}/consumer"
        "${CONSUMER_BINARY_DIR}/consumer.exe" "${CONSUMER_BINARY_DIR}/${BUILD_TYPE}/consumer.exe")
  if(EXISTS "${_exe}")
    run("${_exe}")
    return()
  endif()
endforeach()
message(FATAL_ERROR "consumer(${MODE}): built executable not found under ${CONSUMER_BINARY_DIR}")
