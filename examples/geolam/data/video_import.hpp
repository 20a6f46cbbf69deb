#pragma once
// A folder of the user's videos -> a GeoLAM dataset folder: episode files of
// kind "video" (frames only: RGB, no actions, no teacher) and manifest.json,
// the same format the synthetic world writes (episode.hpp, manifest.hpp).
//
//   geolam::VideoImportOptions opt;          // 64x64, ~10 fps, episodes of <= 256 frames
//   geolam::VideoImportReport r = geolam::import_videos("my_videos/", "data/videos", opt);
//
// Each video (*.mp4 *.avi *.mov *.mkv *.webm, sorted by path, non-recursive
// unless asked) is decoded once, in order, keeping every n-th frame to come
// near target_fps (n from the rate of its first 16 frames' timestamps, not
// the container's claim), and cut into episodes of at most episode_frames frames; a
// last piece shorter than min_frames joins the episode before it. A video
// with fewer than min_frames frames in all is reported as too short; a file
// that cannot be decoded is reported and skipped (or, with strict, fails the
// import). A video whose decoded frames disagree with its container's frame
// count, duration or rate (VideoReader::container_mismatch) is imported with
// a warning, or under strict refused. Episode metadata: kind "video", fps (the kept frames' rate),
// source (the video's absolute path), generator, and config, a JSON record
// of how the frames came from the file:
//   {"source_fps" (the container's claim), "measured_fps" (the decoded frames'
//    timestamps'; the episode's fps is this / frame_step when known),
//    "frame_step", "first_frame" (index among decoded frames),
//    "width", "height", "center_crop", "resize", "rotation"}.
#include <algorithm>
#include <cctype>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <strata/train/progress.hpp>

#include "endpoints.hpp"
#include "episode.hpp"
#include "manifest.hpp"
#include "video.hpp"
#include "../world/frame_size.hpp"

namespace geolam {

struct VideoImportOptions {
  int width = kFrameSize, height = kFrameSize;  // the model resolution
  bool center_crop = true;      // crop to the output aspect ratio first (video.hpp)
  Resize resize = Resize::area;
  double target_fps = 10.0;     // the synthetic world's rate; <= 0 keeps every frame
  int64_t episode_frames = 256; // longest episode; 0 = one episode per video
  // Shortest episode: the longest paper stride + 1, so every episode offers all
  // four strides (sample_endpoint_pairs would manage with 6, but only stride 5).
  int64_t min_frames = 21;
  int64_t max_frames = 0;       // frames kept per video at most; 0 = all
  bool recursive = false;       // also look in subfolders
  bool strict = false;          // a file that fails to decode fails the import
  bool force = false;           // write into a non-empty folder, replacing a previous dataset's files
  int threads = 1;              // decoder threads per video (VideoReaderOptions::threads)
  std::string generator = "geolam video import";
  std::ostream* log = nullptr;  // progress and summary; default std::cerr
};

struct VideoImportReport {
  struct Problem {
    std::string path, reason;
  };
  int64_t videos = 0;            // video files found
  int64_t imported = 0;          // videos that gave at least one episode
  int64_t frames = 0;            // frames written, all episodes
  std::vector<Problem> unreadable;  // skipped: could not be decoded
  std::vector<Problem> too_short;   // skipped: fewer than min_frames frames
  std::vector<Problem> mismatched;  // imported, but the container's claims differ from the decoded frames
  Manifest manifest;             // as written to out_dir/manifest.json
};

inline bool has_video_extension(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext == ".mp4" || ext == ".avi" || ext == ".mov" || ext == ".mkv" || ext == ".webm";
}

// The video files of a folder, sorted by path; a file given by name is taken whatever its extension.
inline std::vector<std::string> find_videos(const std::string& folder_or_file, bool recursive = false) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const auto status = fs::status(folder_or_file, ec);
  if (!fs::exists(status)) throw VideoError("import_videos: '" + folder_or_file + "': no such file or folder");
  if (fs::is_regular_file(status)) return {folder_or_file};
  if (!fs::is_directory(status))
    throw VideoError("import_videos: '" + folder_or_file + "' is neither a file nor a folder");
  std::vector<std::string> found;
  auto consider = [&](const fs::directory_entry& e) {
    if (e.is_regular_file() && has_video_extension(e.path())) found.push_back(e.path().string());
  };
  if (recursive)
    for (const auto& e : fs::recursive_directory_iterator(folder_or_file, fs::directory_options::skip_permission_denied))
      consider(e);
  else
    for (const auto& e : fs::directory_iterator(folder_or_file)) consider(e);
  std::sort(found.begin(), found.end());
  return found;
}

namespace video_import_detail {

inline void check_options(const VideoImportOptions& o) {
  auto need = [](bool ok, const std::string& msg) {
    if (!ok) throw strata::ValueError("import_videos: " + msg);
  };
  need(o.width > 0 && o.height > 0,
       "width and height must be positive, got " + std::to_string(o.width) + "x" + std::to_string(o.height));
  need(o.min_frames >= 2, "min_frames must be >= 2 (an endpoint pair), got " + std::to_string(o.min_frames));
  need(o.episode_frames == 0 || o.episode_frames >= o.min_frames,
       "episode_frames must be 0 (whole videos) or >= min_frames (" + std::to_string(o.min_frames) + "), got " +
           std::to_string(o.episode_frames));
  need(o.max_frames >= 0, "max_frames must be >= 0, got " + std::to_string(o.max_frames));
  need(o.threads >= 0, "threads must be >= 0, got " + std::to_string(o.threads));
}

// clips [Ta, H, W, 3], [Tb, H, W, 3] -> [Ta + Tb, H, W, 3]
inline strata::Tensor<uint8_t> join_frames(const strata::Tensor<uint8_t>& a, const strata::Tensor<uint8_t>& b) {
  const auto& s = a.shape();
  strata::Tensor<uint8_t> out(strata::Shape{s[0] + b.shape()[0], s[1], s[2], s[3]});
  std::copy(a.data(), a.data() + a.numel(), out.data());
  std::copy(b.data(), b.data() + b.numel(), out.data() + a.numel());
  return out;
}

}  // namespace video_import_detail

// Imports every video of `folder_or_file` into the dataset folder `out_dir`.
// The folder appears whole when the import is done (stage_dataset_folder).
// Throws VideoError when there is no video at all, when out_dir is unusable,
// and (strict) for the first unreadable video; EpisodeError when a file cannot
// be written.
inline VideoImportReport import_videos(const std::string& folder_or_file, const std::string& out_dir,
                                       const VideoImportOptions& options = {}) {
  namespace fs = std::filesystem;
  video_import_detail::check_options(options);
  std::ostream& log = options.log != nullptr ? *options.log : std::cerr;
  const std::vector<std::string> videos = find_videos(folder_or_file, options.recursive);
  if (videos.empty())
    throw VideoError("import_videos: no video files (*.mp4 *.avi *.mov *.mkv *.webm) in '" + folder_or_file + "'" +
                     (options.recursive ? "" : " (its subfolders were not searched)"));
  strata::io::StagedFolder folder = stage_dataset_folder(out_dir, options.force, "import_videos: output folder");
  const std::string staged = folder.path().string();

  VideoImportReport report;
  report.videos = static_cast<int64_t>(videos.size());
  report.manifest.width = options.width;
  report.manifest.height = options.height;
  report.manifest.generator = options.generator;

  VideoReaderOptions ropt;
  ropt.width = options.width;
  ropt.height = options.height;
  ropt.center_crop = options.center_crop;
  ropt.resize = options.resize;
  ropt.threads = options.threads;
  ropt.strict = options.strict;

  strata::train::Progress bar(report.videos, {.desc = "import", .every = 1, .out = &log});
  for (const std::string& path : videos) {
    const std::size_t episodes_before = report.manifest.episodes.size();
    try {
      VideoReader video(path, ropt);
      // The rate of the first frames' timestamps, else the container's claim, else the commonest rate.
      const double probed = video.probe_fps();
      const double source_fps = probed > 0 ? probed : video.fps() > 0 ? video.fps() : 30.0;
      const int64_t step = frame_step_for_fps(source_fps, options.target_fps);
      const std::string source = fs::absolute(path).lexically_normal().string();
      const int64_t chunk = options.episode_frames > 0 ? options.episode_frames : 0;

      // Decodes in pieces of `chunk` frames (memory stays bounded on long
      // videos), holding one piece back: a short last piece joins it.
      int64_t kept = 0, decoded_before_pending = 0;
      strata::Tensor<uint8_t> pending;
      auto write = [&](const strata::Tensor<uint8_t>& frames, int64_t first_decoded) {
        Episode e;
        e.kind = EpisodeKind::Video;
        e.frames = frames;
        // The rate the timestamps give so far (containers' claimed rates can be wrong).
        const double rate = video.measured_fps() > 0 ? video.measured_fps() : source_fps;
        e.fps = rate / static_cast<double>(step);
        e.generator = options.generator;
        e.source = source;
        e.config = {{"source_fps", video.fps()},
                    {"measured_fps", video.measured_fps()},
                    {"frame_step", step},
                    {"first_frame", first_decoded},
                    {"width", options.width},
                    {"height", options.height},
                    {"center_crop", options.center_crop},
                    {"resize", options.resize == Resize::area ? "area" : "bilinear"},
                    {"rotation", video.rotation()}};
        const std::string file = episode_file_name(static_cast<int64_t>(report.manifest.episodes.size()));
        save_episode((fs::path(staged) / file).string(), e);
        report.manifest.episodes.push_back(manifest_entry(e, file));
        report.frames += e.num_frames();
      };
      while (options.max_frames == 0 || kept < options.max_frames) {
        int64_t want = chunk;
        if (options.max_frames > 0)
          want = want > 0 ? std::min(want, options.max_frames - kept) : options.max_frames - kept;
        const int64_t decoded_before = video.frames_decoded();
        const strata::Tensor<uint8_t> piece = video.read_all(want, step);
        const int64_t n = piece.shape()[0];
        if (n == 0) break;
        kept += n;
        if (!pending.defined()) {
          pending = piece;
          decoded_before_pending = decoded_before;
        } else if (n < options.min_frames) {
          pending = video_import_detail::join_frames(pending, piece);
        } else {
          write(pending, decoded_before_pending);
          pending = piece;
          decoded_before_pending = decoded_before;
        }
      }
      if (const std::string mismatch = video.container_mismatch(); !mismatch.empty()) {
        if (options.strict) throw VideoError("video: '" + path + "': " + mismatch);
        report.mismatched.push_back({path, mismatch});
      }
      if (!pending.defined() || pending.shape()[0] < options.min_frames) {
        report.too_short.push_back({path, std::to_string(pending.defined() ? pending.shape()[0] : 0) +
                                              " frames at frame step " + std::to_string(step) + ", need at least " +
                                              std::to_string(options.min_frames)});
      } else {
        write(pending, decoded_before_pending);
      }
    } catch (const VideoError& err) {
      // Episodes already written for this file stay valid; the rest of it is lost.
      if (options.strict) throw;
      report.unreadable.push_back({path, err.what()});
    }
    if (report.manifest.episodes.size() > episodes_before) ++report.imported;
    bar.update(1, {{"episodes", static_cast<double>(report.manifest.episodes.size())},
                   {"frames", static_cast<double>(report.frames)}});
  }
  bar.finish();
  write_manifest(staged, report.manifest);
  folder.commit();

  log << "import: " << report.videos << " videos, " << report.imported << " imported into "
      << report.manifest.episodes.size() << " episodes (" << report.frames << " frames of " << options.width << "x"
      << options.height << ") in " << out_dir << "; " << report.unreadable.size() << " unreadable, "
      << report.too_short.size() << " too short\n";
  for (const auto& p : report.unreadable) log << "  unreadable, skipped: " << p.reason << "\n";
  for (const auto& p : report.too_short) log << "  too short, skipped: " << p.path << ": " << p.reason << "\n";
  for (const auto& p : report.mismatched)
    log << "  warning: " << p.path << ": " << p.reason << " (imported with the decoded frames and their timestamps' "
        << "rate; --strict refuses such a file)\n";
  return report;
}

}  // namespace geolam
