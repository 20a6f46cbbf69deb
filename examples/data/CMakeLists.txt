# geolam_data: dataset generator and inspector (episode files + manifest).
if(TARGET CLI11::CLI11)
  strata_add_example(geolam_data SOURCES main.cpp LIBRARIES geolam::common CLI11::CLI11)
  if(TARGET geolam::video)  # the from-videos subcommand
    target_link_libraries(geolam_data PRIVATE geolam::video)
  endif()
endif()
