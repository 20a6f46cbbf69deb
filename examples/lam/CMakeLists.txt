# GeoLAM latent-action model programs.
#   geolam_pretrain_gfm  pretrains the geometric foundation model stand-in (examples/geolam/gfm/)
#   geolam_lam           the latent-action model: train | probe | ablate (one cmd_*.cpp per subcommand)
if(TARGET CLI11::CLI11)
  set(_geolam_lam_mpi "")
  if(TARGET geolam::mpi)
    set(_geolam_lam_mpi geolam::mpi)
  endif()
  strata_add_example(geolam_pretrain_gfm SOURCES pretrain_gfm.cpp LIBRARIES geolam::common CLI11::CLI11
                     ${_geolam_lam_mpi})
  file(GLOB _geolam_lam_commands CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp")
  if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/main.cpp" AND TARGET strata::nlopt)
    strata_add_example(geolam_lam UNITY SOURCES main.cpp ${_geolam_lam_commands}
                       LIBRARIES geolam::common strata::nlopt CLI11::CLI11 ${_geolam_lam_mpi})
  endif()
endif()
