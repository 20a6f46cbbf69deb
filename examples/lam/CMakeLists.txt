# GeoLAM latent-action model programs.
#   geolam_pretrain_gfm  pretrains the geometric foundation model stand-in (examples/geolam/gfm/)
if(TARGET CLI11::CLI11)
  strata_add_example(geolam_pretrain_gfm SOURCES pretrain_gfm.cpp LIBRARIES geolam::common CLI11::CLI11)
endif()
