#pragma once
// geolam_data from-videos: the user's videos -> a dataset folder of "video"
// episodes (geolam/data/video_import.hpp), beside generate and info.
//
//   geolam_data from-videos my_videos/ --out data/videos --size 64 --fps 10
//
// Built only where FFmpeg was found (geolam::video, GEOLAM_HAVE_VIDEO).
#include <CLI/CLI.hpp>

extern "C" {
#include <libavutil/log.h>
}

#include <cstdio>
#include <string>

#include "geolam/data/video_import.hpp"

namespace geolam_data {

struct FromVideosArgs {
  std::string input, out;
  int size = geolam::kFrameSize;
  geolam::VideoImportOptions import{};
  bool no_crop = false;
  bool verbose = false;
  std::string resize = "area";
};

inline CLI::App* add_from_videos(CLI::App& app, FromVideosArgs& a) {
  CLI::App* cmd = app.add_subcommand(
      "from-videos", "Turn video files (mp4, avi, mov, mkv, webm) into episodes of kind video (RGB frames only)");
  cmd->footer("Containers accepted: MP4/MOV (and 3GP/M4A), Matroska/WebM, AVI; anything else FFmpeg can open (text, "
              "images, raw streams) is refused. A video whose decoded frames differ from its container's frame count, "
              "duration or rate by more than 5 % (and 2 frames) is imported with a warning, with the rate its "
              "timestamps give; --strict refuses it.");
  cmd->add_option("input", a.input, "A folder of videos (sorted by name) or one video file")->required();
  cmd->add_option("--out", a.out,
                  "Dataset folder to write: new or empty (built beside it and renamed into place when complete)")
      ->required();
  cmd->add_option("--size", a.size, "Frame width and height in pixels (the model resolution)")
      ->check(CLI::Range(8, 1024));
  cmd->add_option("--fps", a.import.target_fps,
                  "Keep every round(source fps / this)-th frame; 0 keeps every frame (default: the synthetic world's 10)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--episode-frames", a.import.episode_frames,
                  "Cut videos into episodes of at most this many frames; 0 = one episode per video")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--min-frames", a.import.min_frames,
                  "Shortest episode; shorter videos are reported and skipped (default 21: every stride in {5,10,15,20} fits)")
      ->check(CLI::Range(2, 1000000));
  cmd->add_option("--max-frames", a.import.max_frames, "Frames kept per video at most; 0 = all")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--resize", a.resize, "Resampling: area (averages, for downscaling) or bilinear")
      ->check(CLI::IsMember({"area", "bilinear"}));
  cmd->add_flag("--no-crop", a.no_crop, "Stretch to the square instead of centre-cropping to it first");
  cmd->add_option("--threads", a.import.threads, "Decoder threads per video (0 = FFmpeg's choice)")
      ->check(CLI::Range(0, 64));
  cmd->add_flag("--recursive", a.import.recursive, "Also take the videos in subfolders");
  cmd->add_flag("--strict", a.import.strict,
                "Fail on the first video that cannot be decoded, or whose frames disagree with its container's frame "
                "count, duration or rate, instead of skipping or warning");
  cmd->add_flag("--force", a.import.force, "Replace an existing dataset folder (all of it) once the new one is complete");
  cmd->add_flag("--verbose", a.verbose, "Show FFmpeg's own log lines (quiet by default: the errors say what failed)");
  return cmd;
}

// 0 when at least one episode was written.
inline int run_from_videos(FromVideosArgs a) {
  a.import.width = a.import.height = a.size;
  a.import.center_crop = !a.no_crop;
  a.import.resize = a.resize == "bilinear" ? geolam::Resize::bilinear : geolam::Resize::area;
  char fps[32];
  std::snprintf(fps, sizeof fps, "%g", a.import.target_fps);
  a.import.generator = "geolam_data from-videos --size " + std::to_string(a.size) + " --fps " + fps +
                       (a.no_crop ? " --no-crop" : "") + " --resize " + a.resize;
  // FFmpeg's own lines (format guesses, decoder complaints) would drown the
  // progress and repeat what our errors say in FFmpeg's words.
  av_log_set_level(a.verbose ? AV_LOG_INFO : AV_LOG_QUIET);
  if (a.import.episode_frames != 0 && a.import.episode_frames < a.import.min_frames) {
    std::fprintf(stderr, "geolam_data: --episode-frames (%lld) must be 0 or >= --min-frames (%lld)\n",
                 static_cast<long long>(a.import.episode_frames), static_cast<long long>(a.import.min_frames));
    return 1;
  }
  const geolam::VideoImportReport r = geolam::import_videos(a.input, a.out, a.import);
  if (r.manifest.episodes.empty()) {
    std::fprintf(stderr, "geolam_data: no episode was written (see above)\n");
    return 1;
  }
  return 0;
}

}  // namespace geolam_data
