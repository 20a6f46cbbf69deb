# GeoLAM example code shared by the example programs and their tests:
#   geolam::common  headers under examples/ (namespace geolam), strata, and the
#                   sparse layer when SuiteSparse was found (GEOLAM_HAVE_SPARSE=1)
#   geolam::video   FFmpeg's libavformat/libavcodec/libswscale/libavutil, found
#                   through pkg-config (GEOLAM_HAVE_VIDEO=1); absent if FFmpeg is
#   geolam::mpi     strata::mpi, for the trainers under mpirun (GEOLAM_HAVE_MPI=1); absent without MPI
#   CLI11::CLI11    the command-line parser of the example programs
# Included by the top-level CMakeLists.txt before tests/ and examples/.
include_guard(GLOBAL)

add_library(geolam_common INTERFACE)
add_library(geolam::common ALIAS geolam_common)
target_include_directories(geolam_common INTERFACE "${CMAKE_CURRENT_LIST_DIR}/..")
target_link_libraries(geolam_common INTERFACE strata::strata strata::io)
if(TARGET strata::sparse)
  target_link_libraries(geolam_common INTERFACE strata::sparse)
  target_compile_definitions(geolam_common INTERFACE GEOLAM_HAVE_SPARSE=1)
else()
  message(STATUS "geolam: SuiteSparse not found; the tokenizer needs it (libsuitesparse-dev)")
endif()

# geolam::mpi: the trainers run as ranks of a data-parallel job under mpirun
# (strata::mpi, where MPI was found; GEOLAM_HAVE_MPI=1).
if(TARGET strata::mpi)
  add_library(geolam_mpi INTERFACE)
  add_library(geolam::mpi ALIAS geolam_mpi)
  target_link_libraries(geolam_mpi INTERFACE geolam_common strata::mpi)
  target_compile_definitions(geolam_mpi INTERFACE GEOLAM_HAVE_MPI=1)
endif()

find_package(PkgConfig QUIET)
if(PkgConfig_FOUND)
  pkg_check_modules(GEOLAM_FFMPEG QUIET IMPORTED_TARGET libavformat libavcodec libswscale libavutil)
endif()
if(GEOLAM_FFMPEG_FOUND)
  # Not named geolam_video: that is the executable of benchmarks/geolam_video.cpp.
  add_library(geolam_ffmpeg INTERFACE)
  add_library(geolam::video ALIAS geolam_ffmpeg)
  target_link_libraries(geolam_ffmpeg INTERFACE geolam_common PkgConfig::GEOLAM_FFMPEG)
  target_compile_definitions(geolam_ffmpeg INTERFACE GEOLAM_HAVE_VIDEO=1)
else()
  message(STATUS "geolam: FFmpeg (libavformat-dev libavcodec-dev libswscale-dev) not found; no video input")
endif()

find_package(CLI11 CONFIG QUIET)
if(NOT CLI11_FOUND)
  message(STATUS "geolam: CLI11 not found (libcli11-dev); the example programs are skipped")
endif()
