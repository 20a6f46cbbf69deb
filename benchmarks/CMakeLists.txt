# Strata benchmarks (Google Benchmark).  Every benchmarks/*.cpp is its own
# executable named after the file.  Files ending in _torch.cpp are LibTorch peer
# comparisons, built only where LibTorch (Debian: libtorch-dev) is found; they
# get STRATA_HAVE_TORCH=1.
find_package(benchmark REQUIRED)
# clang 14 cannot compile LibTorch 1.13's headers as C++20: the peers build with g++.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  find_package(Torch QUIET)
endif()

# Custom target building every benchmark; scripts/bench builds this.
add_custom_target(strata_benchmarks)

# strata_add_benchmark(<name> SOURCES <file>... [TORCH])
function(strata_add_benchmark name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "TORCH" "" "SOURCES")
  add_executable(${name} ${arg_SOURCES})
  strata_target_options(${name})
  target_link_libraries(${name} PRIVATE benchmark::benchmark)
  if(arg_TORCH)
    target_link_libraries(${name} PRIVATE ${TORCH_LIBRARIES})
    target_compile_definitions(${name} PRIVATE STRATA_HAVE_TORCH=1)
  endif()
  set_target_properties(${name} PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/benchmarks")
  add_dependencies(strata_benchmarks ${name})
  set_property(GLOBAL APPEND PROPERTY STRATA_BENCHMARK_TARGETS ${name})
endfunction()

file(GLOB _strata_bench_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.cpp")
foreach(_src IN LISTS _strata_bench_sources)
  get_filename_component(_name "${_src}" NAME_WE)
  if(_name MATCHES "_torch$")
    if(TORCH_FOUND)
      strata_add_benchmark(${_name} SOURCES "${_src}" TORCH)
    else()
      message(STATUS "strata: ${_name}: skipped, LibTorch not found (install libtorch-dev)")
    endif()
  elseif(_name MATCHES "^mpi_")
    # Run under mpirun (the file says how), so not in the manifest scripts/bench runs.
    if(TARGET strata::mpi)
      add_executable(${_name} "${_src}")
      strata_target_options(${_name})
      target_link_libraries(${_name} PRIVATE strata::mpi)
      set_target_properties(${_name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/benchmarks")
    endif()
  elseif(_name MATCHES "^geolam_")
    # The GeoLAM data-side benchmarks (world, teacher, tokenizer, video).
    # One named like an example program (geolam_tokenizer) gets a _bench suffix.
    if(TARGET geolam::common)
      if(TARGET ${_name})
        set(_name ${_name}_bench)
      endif()
      strata_add_benchmark(${_name} SOURCES "${_src}")
      target_link_libraries(${_name} PRIVATE geolam::common)
      if(TARGET geolam::video)
        target_link_libraries(${_name} PRIVATE geolam::video)
      endif()
    endif()
  else()
    strata_add_benchmark(${_name} SOURCES "${_src}")
  endif()
endforeach()

# Manifest for scripts/bench: one executable path per line.
get_property(_strata_bench_targets GLOBAL PROPERTY STRATA_BENCHMARK_TARGETS)
set(_strata_bench_files "")
foreach(_t IN LISTS _strata_bench_targets)
  list(APPEND _strata_bench_files "$<TARGET_FILE:${_t}>")
endforeach()
file(GENERATE OUTPUT "${PROJECT_BINARY_DIR}/benchmarks/benchmarks.txt"
     CONTENT "$<JOIN:${_strata_bench_files},\n>\n")
