# The user guide's example programs (docs/examples/<topic>.cpp): each is
# built and run by ctest (label `docs`), so the guide cannot drift from the code.
file(GLOB _strata_guide_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/examples/*.cpp")
foreach(_src IN LISTS _strata_guide_sources)
  get_filename_component(_topic "${_src}" NAME_WE)
  set(_target guide_${_topic})
  add_executable(${_target} "${_src}")
  strata_target_options(${_target})
  add_test(NAME guide.${_topic} COMMAND ${_target})
  set_tests_properties(guide.${_topic} PROPERTIES LABELS docs ENVIRONMENT OMP_WAIT_POLICY=PASSIVE)
endforeach()
