// geolam_teacher: runs the synthetic 4D teacher over a dataset folder and
// writes one teacher file per episode (examples/geolam/teacher/teacher_file.hpp).
//
//   geolam_teacher --data data/train                       # -> data/train/teacher/teacher_00000.safetensors, ...
//   geolam_teacher --data data/train --exact --grid 16 --clips-per-episode 64
//   geolam_teacher --data data/train --config noisy.json --out data/train/teacher_noisy
//   geolam_teacher --print-config > teacher.json           # the default error model, to edit
//
// The scenes are regenerated from the (config, seed) in each episode's
// metadata, never estimated from pixels; frames 0 and T-1 are re-rendered
// and compared with the file first, so that a changed world generator cannot
// silently pair pixels with another scene's geometry. Episodes of kind
// "video" have no geometry and are skipped. The output depends only on the
// dataset and the flags, not on --threads. The folder is built beside --out
// and renamed into place with its index, teacher.json, written last
// (strata/io/staged_folder.hpp): a failed run leaves no teacher folder.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include <strata/core/parallel.hpp>
#include <strata/train/progress.hpp>

#include "geolam/world/config_json.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/teacher/clips.hpp"
#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/robot.hpp"

namespace fs = std::filesystem;

namespace {

struct Args {
  std::string data, out, config;
  std::vector<int64_t> strides{5, 10, 15, 20};
  int64_t clips_per_episode = 32;
  int64_t grid = 0;  // 0: the config's
  bool exact = false;
  uint64_t seed = 0;
  int threads = 0;
  bool verify = true;
  bool print_config = false;
  bool force = false;
};

std::string teacher_file_name(int64_t episode) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "teacher_%05lld.safetensors", static_cast<long long>(episode));
  return buf;
}

// The scene states an episode was rendered from, rebuilt from its metadata.
std::vector<geolam::SceneState> regenerate(const geolam::Episode& e, const std::string& where) {
  if (!e.seed || e.config.is_null())
    throw std::runtime_error(where + ": the file has no seed or config metadata, so its scenes cannot be regenerated");
  std::vector<geolam::SceneState> states;
  try {
    if (e.kind == geolam::EpisodeKind::Human)
      states = geolam::make_human_clip(e.config.get<geolam::HumanClipConfig>(), *e.seed).states;
    else
      states = geolam::run_expert_episode(e.config.get<geolam::RobotEpisodeConfig>(), *e.seed).states;
  } catch (const nlohmann::json::exception& x) {
    throw std::runtime_error(where + ": its config metadata is not a " + geolam::to_string(e.kind) +
                             " config: " + x.what());
  }
  if (static_cast<int64_t>(states.size()) != e.num_frames())
    throw std::runtime_error(where + ": regenerating from its config and seed gives " + std::to_string(states.size()) +
                             " frames, the file has " + std::to_string(e.num_frames()) +
                             "; was it written by another version of the world generator?");
  return states;
}

// Re-renders frame f and compares it with the file: pixels may differ by
// rounding (another compiler, FMA), not by content.
void verify_frame(const std::vector<geolam::SceneState>& states, const geolam::Episode& e, int64_t f,
                  const std::string& where) {
  const auto W = static_cast<int>(e.width()), H = static_cast<int>(e.height());
  const geolam::Frame fr = geolam::render(states[static_cast<std::size_t>(f)], W, H);
  const uint8_t* a = fr.rgb.contiguous().data();
  const strata::Tensor<uint8_t> file = e.frames.select(0, f).contiguous();
  const uint8_t* b = file.data();
  int64_t off = 0;
  for (int64_t p = 0; p < int64_t{W} * H; ++p) {
    int d = 0;
    for (int c = 0; c < 3; ++c) d = std::max(d, std::abs(int(a[3 * p + c]) - int(b[3 * p + c])));
    off += d > 8;
  }
  if (off * 100 > int64_t{W} * H)
    throw std::runtime_error(where + ": frame " + std::to_string(f) +
                             " re-rendered from the config and seed differs from the file in " + std::to_string(off) +
                             " of " + std::to_string(int64_t{W} * H) +
                             " pixels; the world generator changed since the dataset was written"
                             " (--no-verify skips this check)");
}

struct Totals {
  int64_t clips = 0, episodes = 0, skipped_video = 0;
  double visibility = 0, confidence = 0, sky = 0;  // sums over queries·endpoints (sky: over queries)
  int64_t values = 0, queries = 0;
};

void accumulate(const geolam::TeacherOutputs& o, Totals& tot) {
  const float* v = o.visibility.data();
  const float* c = o.confidence.data();
  const int64_t n = o.clips() * o.queries();
  for (int64_t i = 0; i < n; ++i) {
    tot.visibility += double(v[2 * i]) + v[2 * i + 1];
    tot.confidence += double(c[2 * i]) + c[2 * i + 1];
    tot.sky += v[2 * i] == 0 && c[2 * i] == 0;  // a miss is the only way to get both zero at t
  }
  tot.values += 2 * n;
  tot.queries += n;
  tot.clips += o.clips();
}

int run(const Args& a) {
  geolam::TeacherConfig cfg;
  if (!a.config.empty()) cfg = geolam::config_json::read_file(a.config, "--config").get<geolam::TeacherConfig>();
  if (a.exact) {
    geolam::TeacherConfig e = geolam::TeacherConfig::exact();
    e.grid_h = cfg.grid_h;
    e.grid_w = cfg.grid_w;
    e.visibility_tolerance = cfg.visibility_tolerance;
    cfg = e;
  }
  if (a.grid > 0) cfg.grid_h = cfg.grid_w = a.grid;
  cfg.seed = a.seed;
  geolam::validate(cfg);
  if (a.print_config) {
    std::cout << nlohmann::json(cfg).dump(2) << "\n";
    return 0;
  }
  if (a.data.empty()) throw std::runtime_error("--data is required (a dataset folder with manifest.json)");
  geolam::count_endpoint_pairs(0, a.strides);  // checks --strides before any work
  if (a.threads > 0) strata::set_num_threads(a.threads);

  geolam::Dataset data(a.data);
  const std::string out = a.out.empty() ? (fs::path(a.data) / "teacher").string() : a.out;
  // Built beside `out` and renamed into place with its index, so a failed run
  // leaves no teacher folder (or the previous one) for the tokenizer to take.
  strata::io::StagedFolder folder = geolam::stage_output_folder(out, a.force, "--out", geolam::kTeacherIndexFile);
  const std::string config_json = nlohmann::json(cfg).dump();

  Totals tot;
  nlohmann::json files = nlohmann::json::array(), skipped = nlohmann::json::array();
  strata::train::Progress bar(data.size(), {.desc = "teacher", .every = 10});
  double teacher_seconds = 0;
  for (int64_t i = 0; i < data.size(); ++i) {
    const auto& entry = data.manifest().episodes[static_cast<std::size_t>(i)];
    const std::string where = "episode " + std::to_string(i) + " ('" + entry.file + "')";
    if (entry.kind == geolam::EpisodeKind::Video) {
      ++tot.skipped_video;
      skipped.push_back({{"episode", i}, {"file", entry.file}, {"reason", "video: no geometry to regenerate"}});
      bar.update(1);
      continue;
    }
    const geolam::Episode e = data.load(i);
    const std::vector<geolam::SceneState> states = regenerate(e, where);
    if (a.verify && e.num_frames() > 0) {
      verify_frame(states, e, 0, where);
      verify_frame(states, e, e.num_frames() - 1, where);
    }
    const std::vector<geolam::Clip> clips =
        geolam::sample_clips(e.num_frames(), a.strides, a.clips_per_episode, a.seed, i);
    if (clips.empty()) {
      skipped.push_back({{"episode", i}, {"file", entry.file}, {"reason", "too short for every stride"}});
      bar.update(1);
      continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const geolam::TeacherOutputs o = geolam::synthetic_teacher(states, clips, cfg, *e.seed);
    teacher_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string name = teacher_file_name(i);
    geolam::save_teacher((folder.path() / name).string(), o, {"synthetic", a.data, config_json});
    files.push_back({{"file", name}, {"episode", i}, {"episode_file", entry.file}, {"clips", o.clips()}});
    accumulate(o, tot);
    ++tot.episodes;
    bar.update(1, {{"clips", static_cast<double>(tot.clips)}});
  }
  bar.finish();

  geolam::write_folder_index(folder.path().string(), geolam::kTeacherIndexFile, geolam::kTeacherIndexFormat, files,
                             {{"dataset", a.data},
                              {"teacher", "synthetic"},
                              {"config", cfg},
                              {"strides", a.strides},
                              {"clips_per_episode", a.clips_per_episode},
                              {"skipped", skipped}});
  folder.commit();

  if (tot.skipped_video > 0)
    std::cerr << "geolam_teacher: skipped " << tot.skipped_video
              << " video episode(s): a video has no scene geometry, so the synthetic teacher cannot describe it"
                 " (a real teacher such as D4RT can; see teacher_file.hpp for the file format)\n";
  const double nv = std::max<int64_t>(tot.values, 1), nq = std::max<int64_t>(tot.queries, 1);
  std::printf("geolam_teacher: %lld clips from %lld episodes (%lldx%lld queries, %s) -> %s\n",
              static_cast<long long>(tot.clips), static_cast<long long>(tot.episodes),
              static_cast<long long>(cfg.grid_h), static_cast<long long>(cfg.grid_w),
              cfg.is_exact() ? "exact" : "degraded", out.c_str());
  std::printf("  mean visibility %.3f, mean confidence %.3f, queries on nothing %.1f%%, teacher %.0f clips/s\n",
              tot.visibility / nv, tot.confidence / nv, 100.0 * tot.sky / nq,
              teacher_seconds > 0 ? static_cast<double>(tot.clips) / teacher_seconds : 0.0);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  CLI::App app{"geolam_teacher: the synthetic 4D teacher (a stand-in for D4RT) over a GeoLAM dataset; "
               "writes one teacher file per episode plus teacher.json (an index)"};
  app.add_option("--data", a.data, "Dataset folder (manifest.json and episode files, from geolam_data)");
  app.add_option("--out", a.out,
                 "Output folder, new or empty (default: <data>/teacher); built beside it and renamed into place "
                 "with teacher.json when complete");
  app.add_flag("--force", a.force, "Replace an existing output folder (all of it) once the new one is complete");
  app.add_option("--strides", a.strides, "Clip strides k to sample from, comma separated")
      ->delimiter(',')
      ->capture_default_str();
  app.add_option("--clips-per-episode", a.clips_per_episode,
                 "Distinct clips (t, t+k) per episode (all of them if the episode has fewer)")
      ->check(CLI::Range(int64_t{1}, int64_t{100000}))
      ->capture_default_str();
  app.add_option("--grid", a.grid, "Query grid side (grid x grid queries; default: the config's, 32)")
      ->check(CLI::Range(int64_t{1}, int64_t{4096}));
  app.add_option("--config", a.config, "TeacherConfig JSON (error model; see --print-config)")
      ->check(CLI::ExistingFile);
  app.add_flag("--exact", a.exact, "Report the geometry exactly (no noise, edges, flips or outliers)");
  app.add_option("--seed", a.seed, "Seed of the clip sampling and the teacher's noise")->capture_default_str();
  app.add_option("--threads", a.threads, "Worker threads (default: physical cores); the output does not depend on it")
      ->check(CLI::Range(1, 256));
  app.add_flag("!--no-verify", a.verify, "Skip re-rendering frames 0 and T-1 to check the regenerated scenes");
  app.add_flag("--print-config", a.print_config, "Print the teacher config these flags give, as JSON, and exit");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(a);
  } catch (const std::exception& e) {
    std::cerr << "geolam_teacher: error: " << e.what() << "\n";
    return 1;
  }
}
