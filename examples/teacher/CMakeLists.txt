# geolam_teacher: the synthetic 4D teacher over a dataset folder (teacher files).
if(TARGET CLI11::CLI11)
  strata_add_example(geolam_teacher SOURCES main.cpp LIBRARIES geolam::common CLI11::CLI11)
endif()
