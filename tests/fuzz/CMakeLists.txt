# Fuzzing the file parsers (safetensors, .npy).
#
# Every build: fuzz_replay_<parser> runs the committed corpus (corpus/<parser>/:
# seeds from strata's writers, the malformed cases of the unit tests, and any
# input a fuzzer once found) through the same LLVMFuzzerTestOneInput, as ctest
# tests labelled unit.
#
# -DSTRATA_BUILD_FUZZERS=ON (clang only) also builds the libFuzzer targets
# fuzz_<parser> with -fsanitize=fuzzer,address,undefined; .ci/run runs them
# for a bounded time on a copy of the corpus.
option(STRATA_BUILD_FUZZERS "Build libFuzzer targets for the file parsers (clang only)" OFF)
if(STRATA_BUILD_FUZZERS AND NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "STRATA_BUILD_FUZZERS needs clang (libFuzzer); "
                      "the compiler is ${CMAKE_CXX_COMPILER_ID}")
endif()

set(_strata_fuzz_flags -fsanitize=fuzzer,address,undefined
                       -fno-sanitize-recover=undefined -fno-omit-frame-pointer)

foreach(_parser IN ITEMS safetensors npy)
  add_executable(fuzz_replay_${_parser} fuzz_${_parser}.cpp replay_main.cpp)
  strata_target_options(fuzz_replay_${_parser})
  add_dependencies(strata_unit_tests fuzz_replay_${_parser})
  target_compile_options(fuzz_replay_${_parser} PRIVATE ${STRATA_TEST_OPT_FLAGS})
  add_test(NAME fuzz_replay_${_parser}
           COMMAND fuzz_replay_${_parser} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${_parser})
  set_tests_properties(fuzz_replay_${_parser} PROPERTIES
    LABELS unit ENVIRONMENT OMP_WAIT_POLICY=PASSIVE TIMEOUT 300)

  if(STRATA_BUILD_FUZZERS)
    add_executable(fuzz_${_parser} fuzz_${_parser}.cpp)
    strata_target_options(fuzz_${_parser})
    target_compile_options(fuzz_${_parser} PRIVATE ${_strata_fuzz_flags})
    target_link_options(fuzz_${_parser} PRIVATE ${_strata_fuzz_flags})
  endif()
endforeach()

# Regenerates corpus/ from the case lists (see make_corpus.cpp); not built by default.
add_executable(fuzz_make_corpus EXCLUDE_FROM_ALL make_corpus.cpp)
strata_target_options(fuzz_make_corpus)
