# geolam_tokenizer: teacher files -> geometry-motion token files (needs the sparse layer).
if(TARGET CLI11::CLI11 AND TARGET strata::sparse)
  strata_add_example(geolam_tokenizer SOURCES main.cpp LIBRARIES geolam::common strata::sparse CLI11::CLI11)
elseif(NOT TARGET strata::sparse)
  message(STATUS "geolam: geolam_tokenizer skipped, SuiteSparse not found (libsuitesparse-dev)")
endif()
