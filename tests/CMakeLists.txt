# Strata tests: GoogleTest executables, each test case its own ctest test.
find_package(GTest REQUIRED)
include(GoogleTest)

set(STRATA_TEST_OPT_FLAGS "$<$<CONFIG:Release>:-O1>" CACHE STRING
    "Extra compile options of the test executables (default: -O1 in Release builds)")

# The executables of the `unit` label: the sanitizer and portable CI passes
# build only these.
add_custom_target(strata_unit_tests)
# The executables of the `simd` label (code with ISA-specific paths: GEMM,
# attention tiles, the ops built on them): the portable CI pass builds only these.
add_custom_target(strata_simd_tests)

# strata_add_test(<name> [LABELS <label>...] SOURCES <file>... [LIBRARIES <target>...])
#
# Sources are relative to this directory. A source written as a+b+c is a unity
# group: the files compile as one translation unit (with STRATA_TEST_UNITY), so
# the inline code they share (the GeoLAM models, the nn modules) is compiled
# once for the group rather than once per file.  Missing sources are left out with a
# message; if none remain the target is skipped, so configure never fails on a
# test file that has not been written yet.
function(strata_add_test name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "" "LABELS;SOURCES;LIBRARIES")
  set(_groups "")
  set(_flat "")
  foreach(_entry IN LISTS arg_SOURCES)
    string(REPLACE "+" ";" _members "${_entry}")
    list(APPEND _flat ${_members})
    list(LENGTH _members _n)
    if(_n GREATER 1)
      list(APPEND _groups "${_entry}")
    endif()
  endforeach()
  set(arg_SOURCES ${_flat})
  # Listed even when skipped below, so the check for orphaned test files
  # does not flag a test whose optional dependency is absent.
  set_property(GLOBAL APPEND PROPERTY STRATA_TEST_SOURCES ${_flat})
  # An optional dependency that is absent skips the test target (the tests
  # that need a peer skip cleanly where it is missing).
  foreach(_lib IN LISTS arg_LIBRARIES)
    if(_lib STREQUAL "torch")
      if(NOT STRATA_TESTS_HAVE_TORCH)
        message(STATUS "strata: ${name}: skipped, LibTorch not found")
        return()
      endif()
    elseif(NOT TARGET ${_lib})
      message(STATUS "strata: ${name}: skipped, ${_lib} not found")
      return()
    endif()
  endforeach()
  if(NOT arg_SOURCES)
    message(FATAL_ERROR "strata_add_test(${name}): no SOURCES given")
  endif()
  if(NOT arg_LABELS)
    set(arg_LABELS unit)
  endif()
  set(_present "")
  set(_missing "")
  foreach(_src IN LISTS arg_SOURCES)
    if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${_src}")
      list(APPEND _present "${_src}")
    else()
      list(APPEND _missing "${_src}")
    endif()
  endforeach()
  if(_missing)
    list(JOIN _missing ", " _missing_text)
    if(_present)
      message(STATUS "strata: ${name}: building without missing ${_missing_text}")
    else()
      message(STATUS "strata: ${name}: skipped, sources missing: ${_missing_text}")
      return()
    endif()
  endif()

  add_executable(${name} ${_present})
  if(STRATA_TEST_UNITY AND _groups)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
    set(_g 0)
    foreach(_group IN LISTS _groups)
      string(REPLACE "+" ";" _members "${_group}")
      list(FILTER _members INCLUDE REGEX ".+")
      foreach(_src IN LISTS _members)
        if(_src IN_LIST _present)
          set_source_files_properties(${_src} PROPERTIES UNITY_GROUP "${name}_${_g}")
        endif()
      endforeach()
      math(EXPR _g "${_g} + 1")
    endforeach()
  endif()
  # Test code is compiled at -O1 (the library's templates are instantiated in
  # every test file, and CI builds them three times on two cores); it still
  # exercises optimized code paths, and -O1 keeps the run times small.
  if(STRATA_TEST_OPT_FLAGS)
    target_compile_options(${name} PRIVATE ${STRATA_TEST_OPT_FLAGS})
  endif()
  if("unit" IN_LIST arg_LABELS)
    add_dependencies(strata_unit_tests ${name})
  endif()
  if("simd" IN_LIST arg_LABELS)
    add_dependencies(strata_simd_tests ${name})
  endif()
  strata_target_options(${name})
  target_link_libraries(${name} PRIVATE GTest::gtest_main)
  foreach(_lib IN LISTS arg_LIBRARIES)
    if(_lib STREQUAL "torch")
      target_link_libraries(${name} PRIVATE ${TORCH_LIBRARIES})
      target_compile_definitions(${name} PRIVATE STRATA_HAVE_TORCH=1)
    else()
      target_link_libraries(${name} PRIVATE ${_lib})
    endif()
  endforeach()
  gtest_discover_tests(${name}
    TEST_LIST ${name}_TESTS
    DISCOVERY_TIMEOUT 60)
  # ctest -j runs several test processes on few cores: OpenMP threads that
  # spin while waiting would steal the cores their peers need, so they sleep.
  # Labels: gtest_discover_tests(PROPERTIES LABELS "a;b") loses every label but
  # the first (CMake 3.25 re-splits the list), so set them from a file that
  # ctest reads after the discovered tests are defined.
  set(_labels_file "${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake")
  file(WRITE "${_labels_file}"
    "if(${name}_TESTS)\n"
    "  set_tests_properties(\${${name}_TESTS} PROPERTIES LABELS \"${arg_LABELS}\"\n"
    "    ENVIRONMENT OMP_WAIT_POLICY=PASSIVE)\n"
    "endif()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${_labels_file}")
endfunction()

# Unity groups cut a cold build's compile time (each GeoLAM test file compiles
# the models it uses, about 20 s of the same inline code); turn them off to
# rebuild one edited test file alone.
option(STRATA_TEST_UNITY "Compile each a+b+c group of test sources as one translation unit" ON)

# LibTorch is a numerical oracle for a few tests, used where it is installed
# (scripts/test does not install it; scripts/bench does).
option(STRATA_TESTS_USE_TORCH "Build the tests that compare against LibTorch when it is found" ON)
set(STRATA_TESTS_HAVE_TORCH OFF)
# clang 14 cannot compile LibTorch 1.13's headers as C++20 (incomplete
# c10::IValue in std::vector), so the comparisons are built with g++ only.
if(STRATA_TESTS_USE_TORCH AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  find_package(Torch QUIET)
  set(STRATA_TESTS_HAVE_TORCH ${Torch_FOUND})
endif()

# libpng independently decodes the PNGs strata writes (the writer itself needs no library).
find_package(PNG QUIET)

# The GeoLAM tests that need an optional component join the unity groups
# where it was found (and are left out, with a message, where not).
set(_geolam_extra_0 "")
set(_geolam_extra_1 "")
set(_geolam_libs "geolam::common")
if(TARGET strata::sparse)
  set(_geolam_extra_0 "+geolam/test_tokenizer.cpp")
  string(APPEND _geolam_libs ",strata::sparse")
else()
  message(STATUS "strata: geolam/test_tokenizer.cpp skipped, strata::sparse not found")
  set_property(GLOBAL APPEND PROPERTY STRATA_TEST_SOURCES geolam/test_tokenizer.cpp)
endif()
if(TARGET strata::nlopt)
  set(_geolam_extra_1 "+geolam/test_probe.cpp")
  string(APPEND _geolam_libs ",strata::nlopt")
else()
  message(STATUS "strata: geolam/test_probe.cpp skipped, strata::nlopt not found")
  set_property(GLOBAL APPEND PROPERTY STRATA_TEST_SOURCES geolam/test_probe.cpp)
endif()

# name | labels (comma separated) | sources (comma separated) [| libraries (comma separated; "torch" = LibTorch)]
set(STRATA_TESTS
  "test_core|unit|unit/test_tensor.cpp+unit/test_allocator.cpp+unit/test_factories.cpp+unit/test_profiler.cpp"
  "test_autograd|unit|unit/test_autograd.cpp+unit/test_double_backward.cpp"
  "test_ops|unit,simd|unit/test_ops.cpp+unit/test_vec_math.cpp+unit/test_nn_ops.cpp+unit/test_linear.cpp+unit/test_autocast.cpp"
  "test_gradcheck|gradcheck|unit/test_gradcheck_ops.cpp+unit/test_gradcheck_nn.cpp+unit/test_gradcheck_self.cpp"
  "test_nn|unit|unit/test_nn_module.cpp"
  "test_nn_layers|gradcheck|unit/test_nn_layers.cpp+unit/test_nn_blocks.cpp"
  "test_threads|unit,simd|unit/test_threads.cpp"
  "test_optim|unit|unit/test_optim.cpp+unit/test_schedule.cpp+unit/test_clip.cpp+unit/test_ema.cpp"
  "test_optim_torch|unit|unit/test_adamw_torch.cpp|torch"
  "test_nlopt|unit|unit/test_nlopt.cpp|strata::nlopt"
  "test_io|unit|unit/test_safetensors.cpp,unit/test_npy.cpp,unit/test_checksums.cpp+unit/test_json_file.cpp+unit/test_staged_folder.cpp"
  "test_checkpoint|integration|unit/test_checkpoint.cpp"
  "test_train|unit|unit/test_train_utils.cpp+unit/test_train_loop.cpp"
  "test_png|unit|unit/test_png_libpng.cpp|PNG::PNG"
  "test_attention|unit,simd|unit/test_attention.cpp+unit/test_attention_bf16.cpp"
  "test_attention_gradcheck|gradcheck,simd|unit/test_attention_gradcheck.cpp"
  "test_attention_packed|unit,simd|unit/test_attention_packed.cpp"
  "test_gemm|unit,simd|unit/test_gemm.cpp,unit/test_gemm_bf16.cpp"
  "test_sparse|unit|unit/test_sparse.cpp|strata::sparse"
  # GeoLAM example code (examples/geolam/, linked as geolam::common), in two unity groups
  "test_geolam|unit|geolam/test_world.cpp+geolam/test_render.cpp+geolam/test_robot.cpp+geolam/test_dataset.cpp+geolam/test_calibration.cpp+geolam/test_teacher.cpp+geolam/test_gfm.cpp+geolam/test_lam.cpp${_geolam_extra_0},geolam/test_wam_data.cpp+geolam/test_frame_autoencoder.cpp+geolam/test_wam_model.cpp+geolam/test_wam_policy.cpp+geolam/test_wam_train_data.cpp+geolam/test_wam_cache.cpp+geolam/test_paired_difference.cpp+geolam/test_state_model.cpp+geolam/test_confounder_pairs.cpp${_geolam_extra_1}|${_geolam_libs}"
  "test_geolam_video|unit|geolam/test_video.cpp|geolam::video"
  # End-to-end LAM and WAM training runs (seconds of training each): release build only
  "test_geolam_train|integration|geolam/test_lam_train.cpp+geolam/test_wam_train.cpp+geolam/test_state_train.cpp|geolam::common"
)

# Re-run configure when test files appear or vanish, so a source written after
# the first configure is picked up by the next build.
file(GLOB _strata_unit_sources CONFIGURE_DEPENDS
     RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp"
     "${CMAKE_CURRENT_SOURCE_DIR}/geolam/*.cpp")

foreach(_entry IN LISTS STRATA_TESTS)
  string(REPLACE "|" ";" _fields "${_entry}")
  list(GET _fields 0 _name)
  list(GET _fields 1 _labels)
  list(GET _fields 2 _sources)
  set(_libs "")
  list(LENGTH _fields _nfields)
  if(_nfields GREATER 3)
    list(GET _fields 3 _libs)
    string(REPLACE "," ";" _libs "${_libs}")
  endif()
  string(REPLACE "," ";" _labels "${_labels}")
  string(REPLACE "," ";" _sources "${_sources}")
  strata_add_test(${_name} LABELS ${_labels} SOURCES ${_sources} LIBRARIES ${_libs})
endforeach()

# ---------------------------------------------------------------- data parallel (MPI)
# strata::distributed under mpirun with 2 ranks, where MPI is found. Its own
# main (each rank runs every test; one rank's failure fails all), so one ctest
# test; it takes both cores, so ctest runs nothing beside it. Label
# `distributed`, not `unit`: the sanitizer pass would report Open MPI's own
# allocations as leaks.
if(TARGET strata::mpi)
  add_executable(test_data_parallel distributed/test_data_parallel.cpp)
  if(STRATA_TEST_OPT_FLAGS)
    target_compile_options(test_data_parallel PRIVATE ${STRATA_TEST_OPT_FLAGS})
  endif()
  strata_target_options(test_data_parallel)
  target_link_libraries(test_data_parallel PRIVATE strata::mpi strata::io GTest::gtest)
  add_test(NAME data_parallel_2_ranks
           COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${MPIEXEC_PREFLAGS}
                   $<TARGET_FILE:test_data_parallel> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(data_parallel_2_ranks PROPERTIES
    LABELS distributed PROCESSORS 2 TIMEOUT 300
    ENVIRONMENT "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMP_NUM_THREADS=1;OMP_WAIT_POLICY=PASSIVE")
  # A rank that throws ends the whole job within seconds, naming itself.
  add_executable(test_rank_failure distributed/rank_failure.cpp)
  strata_target_options(test_rank_failure)
  target_link_libraries(test_rank_failure PRIVATE strata::mpi)
  add_test(NAME data_parallel_rank_failure_ends_every_rank
           COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} 2 ${MPIEXEC_PREFLAGS}
                   $<TARGET_FILE:test_rank_failure> ${MPIEXEC_POSTFLAGS})
  set_tests_properties(data_parallel_rank_failure_ends_every_rank PROPERTIES
    LABELS distributed PROCESSORS 2 TIMEOUT 20 PASS_REGULAR_EXPRESSION "rank 1 of 2: boom at step 3"
    ENVIRONMENT "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMP_NUM_THREADS=1")
else()
  message(STATUS "strata: data_parallel_2_ranks: skipped, MPI not found (libopenmpi-dev)")
endif()

get_property(_strata_used GLOBAL PROPERTY STRATA_TEST_SOURCES)
foreach(_src IN LISTS _strata_unit_sources)
  if(NOT _src IN_LIST _strata_used)
    message(WARNING "strata: ${_src} is not part of any test executable; "
                    "add it to STRATA_TESTS in tests/CMakeLists.txt")
  endif()
endforeach()

# ---------------------------------------------------------------- integration
# An outside project uses strata (tests/consumer/) the ways a user can: through
# add_subdirectory, through FetchContent, and through an installed package
# found with find_package, there linking the installed strata::precompiled.
# Each builds and runs the consumer, which is compiled with -Werror and strict
# warnings. The subdir and FetchContent builds need nothing of this build tree
# but its configure step; the package test installs it, so it runs after the
# build (ctest does), which has compiled strata::precompiled.
set(_strata_consumer_args
  -DSTRATA_SOURCE_DIR=${PROJECT_SOURCE_DIR}
  -DSTRATA_BUILD_DIR=${PROJECT_BINARY_DIR}
  -DCONSUMER_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
  "-DGENERATOR=${CMAKE_GENERATOR}"
  "-DMAKE_PROGRAM=${CMAKE_MAKE_PROGRAM}"
  "-DCXX_COMPILER=${CMAKE_CXX_COMPILER}"
  "-DCXX_LAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER}"
  "-DPREFIX_PATH=${CMAKE_PREFIX_PATH}")
set(_strata_consumer_script ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)

# No build type: neither optimized nor with debug information, the cheapest
# compile of every public header.
add_test(NAME consumer_subdir
  COMMAND ${CMAKE_COMMAND} ${_strata_consumer_args}
          -DMODE=subdir -DBUILD_TYPE=None
          -DCONSUMER_BINARY_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-subdir
          -P ${_strata_consumer_script})

# Release: the optimizer's warnings (g++'s -Wmaybe-uninitialized and kin) only
# show in an optimized build. Header-only, its output is what the precompiled
# package build must print too.
add_test(NAME consumer_fetchcontent
  COMMAND ${CMAKE_COMMAND} ${_strata_consumer_args}
          -DMODE=fetchcontent -DBUILD_TYPE=Release
          -DCONSUMER_BINARY_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-fetchcontent
          -P ${_strata_consumer_script})
set_tests_properties(consumer_fetchcontent PROPERTIES FIXTURES_SETUP strata_consumer_header_only)
set(_strata_integration_tests consumer_subdir consumer_fetchcontent)

# Header-only and precompiled give the same program: the same checks pass and
# the same lines are printed, bit for bit, as by consumer_fetchcontent. The
# two builds run side by side; consumer_outputs_agree compares what they printed.
if(STRATA_INSTALL)
  set(_strata_package_args -DMODE=package -DBUILD_TYPE=Release)
  if(TARGET strata_precompiled)
    list(APPEND _strata_package_args -DPRECOMPILED=ON)
  endif()
  add_test(NAME consumer_package
    COMMAND ${CMAKE_COMMAND} ${_strata_consumer_args} ${_strata_package_args}
            -DINSTALL_PREFIX=${PROJECT_BINARY_DIR}/consumer-install
            -DCONSUMER_BINARY_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer-package
            -P ${_strata_consumer_script})
  set_tests_properties(consumer_package PROPERTIES FIXTURES_SETUP strata_consumer_precompiled)
  list(APPEND _strata_integration_tests consumer_package)
  if(TARGET strata_precompiled)
    add_test(NAME consumer_outputs_agree
      COMMAND ${CMAKE_COMMAND}
              -DHEADER_ONLY=${CMAKE_CURRENT_BINARY_DIR}/consumer-fetchcontent/output.txt
              -DPRECOMPILED=${CMAKE_CURRENT_BINARY_DIR}/consumer-package/output.txt
              -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/compare_outputs.cmake)
    set_tests_properties(consumer_outputs_agree PROPERTIES
      FIXTURES_REQUIRED "strata_consumer_header_only;strata_consumer_precompiled")
    list(APPEND _strata_integration_tests consumer_outputs_agree)
  endif()
endif()
set_tests_properties(${_strata_integration_tests} PROPERTIES
  LABELS integration TIMEOUT 900)

# ---------------------------------------------------------------- compile-time errors
# Autograd on a non-floating tensor must be rejected by the compiler, with our
# message (not some unrelated error).
get_target_property(_strata_eigen_inc Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
add_test(NAME compile_fail_int_requires_grad
  COMMAND ${CMAKE_CXX_COMPILER} -std=c++20 -fsyntax-only -fopenmp
          -I${PROJECT_SOURCE_DIR}/include -I${_strata_eigen_inc}
          ${CMAKE_CURRENT_SOURCE_DIR}/compile_fail/int_requires_grad.cpp)
set_tests_properties(compile_fail_int_requires_grad PROPERTIES
  LABELS unit PASS_REGULAR_EXPRESSION "autograd needs a float or double tensor")
add_subdirectory(fuzz)

# ---------------------------------------------------------------- self-contained headers
# Every public header compiles on its own: one generated translation unit per
# header, `#include <strata/...>` and nothing else, built with everything
# else (so a header that leans on what another happened to include first
# fails the build). Headers of an optional component are checked where the
# component was found.
file(GLOB_RECURSE _strata_public_headers CONFIGURE_DEPENDS RELATIVE "${PROJECT_SOURCE_DIR}/include"
     "${PROJECT_SOURCE_DIR}/include/strata/*.hpp")
set(_strata_header_tus "")
set(_strata_header_tus_sparse "")
set(_strata_header_tus_nlopt "")
set(_strata_header_tus_mpi "")
foreach(_h IN LISTS _strata_public_headers)
  string(MAKE_C_IDENTIFIER "${_h}" _id)
  set(_tu "${CMAKE_CURRENT_BINARY_DIR}/headers/${_id}.cpp")
  set(_text "// Generated by tests/CMakeLists.txt: ${_h} compiles on its own.\n#include <${_h}>\n")
  if(EXISTS "${_tu}")
    file(READ "${_tu}" _old)
  else()
    set(_old "")
  endif()
  if(NOT _old STREQUAL _text)
    file(WRITE "${_tu}" "${_text}")
  endif()
  if(_h MATCHES "^strata/sparse")
    list(APPEND _strata_header_tus_sparse "${_tu}")
  elseif(_h STREQUAL "strata/optim/nlopt.hpp")
    list(APPEND _strata_header_tus_nlopt "${_tu}")
  elseif(_h MATCHES "^strata/distributed")
    list(APPEND _strata_header_tus_mpi "${_tu}")
  else()
    list(APPEND _strata_header_tus "${_tu}")
  endif()
endforeach()
add_library(strata_header_check OBJECT ${_strata_header_tus})
strata_target_options(strata_header_check)
if(TARGET strata::sparse AND _strata_header_tus_sparse)
  add_library(strata_header_check_sparse OBJECT ${_strata_header_tus_sparse})
  strata_target_options(strata_header_check_sparse)
  target_link_libraries(strata_header_check_sparse PRIVATE strata::sparse)
endif()
if(TARGET strata::nlopt AND _strata_header_tus_nlopt)
  add_library(strata_header_check_nlopt OBJECT ${_strata_header_tus_nlopt})
  strata_target_options(strata_header_check_nlopt)
  target_link_libraries(strata_header_check_nlopt PRIVATE strata::nlopt)
endif()
if(TARGET strata::mpi AND _strata_header_tus_mpi)
  add_library(strata_header_check_mpi OBJECT ${_strata_header_tus_mpi})
  strata_target_options(strata_header_check_mpi)
  target_link_libraries(strata_header_check_mpi PRIVATE strata::mpi)
endif()

# ---------------------------------------------------------------- the layer order
# DESIGN.md's layer table, checked (scripts/check_layers.py): no header includes
# one of a layer above it, and no include cycle.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME layers COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/check_layers.py ${PROJECT_SOURCE_DIR})
  add_test(NAME precompiled_list_is_current
           COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/scripts/precompiled_list.py --check)
  set_tests_properties(layers precompiled_list_is_current PROPERTIES LABELS unit)
endif()
