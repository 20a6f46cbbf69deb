# Strata examples.

# strata_add_example(<name> [UNITY] SOURCES <file>...): an executable in this
# build directory (build/<preset>/examples/<name>) linked to strata::strata.
# UNITY compiles all its sources as one translation unit: the subcommand
# files of one program instantiate mostly the same templates, and compiling
# them once instead of per file is most of their build time.
function(strata_add_example name)
  cmake_parse_arguments(PARSE_ARGV 1 arg "UNITY" "" "SOURCES;LIBRARIES")
  add_executable(${name} ${arg_SOURCES})
  strata_target_options(${name})
  if(arg_UNITY)
    set_target_properties(${name} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
  endif()
  if(arg_LIBRARIES)
    target_link_libraries(${name} PRIVATE ${arg_LIBRARIES})
  endif()
  set_target_properties(${name} PROPERTIES
    RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/examples")
endfunction()

strata_add_example(quickstart SOURCES quickstart/main.cpp)

# Every other example folder with its own CMakeLists.txt (the GeoLAM programs).
file(GLOB _strata_example_dirs LIST_DIRECTORIES true RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}"
     CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*")
foreach(_dir IN LISTS _strata_example_dirs)
  if(NOT _dir STREQUAL "quickstart" AND EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/${_dir}/CMakeLists.txt")
    add_subdirectory(${_dir})
  endif()
endforeach()

# The data tools killed (SIGKILL) at random points and run again: their outputs
# end byte-identical to an uninterrupted run's, with nothing left over.
if(STRATA_BUILD_TESTS AND TARGET geolam_data AND TARGET geolam_teacher AND TARGET geolam_tokenizer
   AND TARGET geolam_wam)
  add_test(NAME data_tools_survive_kill
           COMMAND bash "${PROJECT_SOURCE_DIR}/tests/integrity/kill_data_tools.sh" $<TARGET_FILE:geolam_data>
                   $<TARGET_FILE:geolam_teacher> $<TARGET_FILE:geolam_tokenizer> $<TARGET_FILE:geolam_wam>
                   "${CMAKE_CURRENT_BINARY_DIR}/kill_data_tools" 12)
  set_tests_properties(data_tools_survive_kill PROPERTIES LABELS integration)
endif()

# geolam_lam train under mpirun, 2 ranks: a killed job resumes to the bytes of
# an uninterrupted one (where MPI is found; it takes both cores).
if(STRATA_BUILD_TESTS AND TARGET geolam::mpi AND TARGET geolam_data AND TARGET geolam_pretrain_gfm
   AND TARGET geolam_lam)
  add_test(NAME lam_two_ranks_resume_bitwise
           COMMAND bash "${PROJECT_SOURCE_DIR}/tests/distributed/lam_two_ranks.sh" $<TARGET_FILE:geolam_data>
                   $<TARGET_FILE:geolam_pretrain_gfm> $<TARGET_FILE:geolam_lam> ${MPIEXEC_EXECUTABLE}
                   "${CMAKE_CURRENT_BINARY_DIR}/lam_two_ranks")
  set_tests_properties(lam_two_ranks_resume_bitwise PROPERTIES LABELS "integration;distributed" PROCESSORS 2
    TIMEOUT 300
    ENVIRONMENT "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMP_NUM_THREADS=1;OMP_WAIT_POLICY=PASSIVE")
endif()
