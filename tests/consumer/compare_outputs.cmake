# cmake -P script: two consumer builds printed the same, bit for bit.
#   -DHEADER_ONLY=<output.txt> -DPRECOMPILED=<output.txt>
cmake_minimum_required(VERSION 3.21)
foreach(_v HEADER_ONLY PRECOMPILED)
  if(NOT EXISTS "${${_v}}")
    message(FATAL_ERROR "compare_outputs.cmake: ${_v}='${${_v}}' does not exist (did that consumer build run?)")
  endif()
endforeach()
file(READ "${HEADER_ONLY}" _a)
file(READ "${PRECOMPILED}" _b)
if(NOT _a STREQUAL _b)
  message(FATAL_ERROR "consumer: the precompiled build printed\n${_b}\nthe header-only build printed\n${_a}")
endif()
message(STATUS "consumer: the precompiled and the header-only builds printed the same")
