# GeoLAM world-action model program.
#   geolam_wam  encoder | cache | prior | train | eval | ceiling | latency | visualize | compare |
#               plot-layouts | plot-curves
#               (one cmd_*.cpp per subcommand, registered through geolam/cli/commands.hpp)
if(TARGET CLI11::CLI11)
  file(GLOB _geolam_wam_commands CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp")
  set(_geolam_wam_mpi "")
  if(TARGET geolam::mpi)
    set(_geolam_wam_mpi geolam::mpi)
  endif()
  strata_add_example(geolam_wam UNITY SOURCES main.cpp ${_geolam_wam_commands}
                     LIBRARIES geolam::common CLI11::CLI11 ${_geolam_wam_mpi})
endif()
