// geolam_data: writes and inspects GeoLAM datasets (episode files and a
// manifest; see examples/geolam/data/episode.hpp and manifest.hpp).
//
//   geolam_data generate --out data/train --human 200 --robot 100 --size 96
//   geolam_data generate --out data/ood --robot 20 --domain ood
//   geolam_data info data/train --verify
//   geolam_data calibrate --trials 100
//
// Every episode is a function of (--seed, its index, the flags): the same
// command writes the same bytes, whatever --threads says.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include <strata/core/parallel.hpp>
#include <strata/train/progress.hpp>

#include "geolam/data/dataset.hpp"
#include "geolam/data/episode.hpp"
#include "geolam/data/manifest.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/frame_size.hpp"
#include "geolam/world/robot.hpp"
#include "geolam/world/rollout.hpp"
#include "calibrate.hpp"
#if defined(GEOLAM_HAVE_VIDEO)
#include "from_videos.hpp"
#endif

namespace fs = std::filesystem;

namespace {

constexpr const char* kGenerator = "geolam_data";

struct GenerateArgs {
  std::string out;
  int human = 0, robot = 0;
  int size = geolam::kFrameSize;
  int frames = 32;
  uint64_t seed = 0;
  std::string domain = "id";
  std::string task = "both";
  std::string task_variant = "calibrated";
  int robot_max_steps = 300;
  int threads = 0;
  bool force = false;
};

// One planned episode: which generator, its index among its kind, its seed.
struct Job {
  geolam::EpisodeKind kind;
  int64_t index;
  uint64_t seed;
};

// Seeds of the two kinds come from separate streams of --seed.
uint64_t episode_seed(uint64_t seed, geolam::EpisodeKind kind, int64_t index) {
  const uint64_t stream = kind == geolam::EpisodeKind::Human ? 0x48554D414Eull : 0x524F424F54ull;
  return geolam::mix_seed(geolam::mix_seed(seed, stream), static_cast<uint64_t>(index));
}

geolam::Episode make_episode(const GenerateArgs& a, const Job& job) {
  if (job.kind == geolam::EpisodeKind::Human) {
    geolam::HumanClipConfig c;
    c.frames = a.frames;
    return geolam::to_episode(geolam::make_human_clip(c, job.seed), a.size, a.size, {}, kGenerator);
  }
  geolam::RobotEpisodeConfig c;
  c.scene.domain = geolam::domain_from_string(a.domain);
  c.scene.task = a.task == "both" ? static_cast<int>(job.index % geolam::kRobotTasks) : std::stoi(a.task);
  c.scene.physics.variant = geolam::task_variant_from_string(a.task_variant);
  c.max_steps = a.robot_max_steps;
  const geolam::RobotEpisode ep = geolam::run_expert_episode(c, job.seed);
  if (!ep.success)
    throw std::runtime_error("robot episode " + std::to_string(job.index) + " (seed " + std::to_string(job.seed) +
                             "): the expert did not finish within " + std::to_string(a.robot_max_steps) +
                             " steps; raise --robot-max-steps");
  return geolam::to_episode(ep, a.size, a.size, {}, kGenerator);
}

std::string human_bytes(uintmax_t b) {
  char buf[32];
  if (b >= (1u << 30)) std::snprintf(buf, sizeof buf, "%.2f GiB", static_cast<double>(b) / (1u << 30));
  else if (b >= (1u << 20)) std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(b) / (1u << 20));
  else std::snprintf(buf, sizeof buf, "%.1f KiB", static_cast<double>(b) / 1024.0);
  return buf;
}

int run_generate(const GenerateArgs& a) {
  if (a.human + a.robot == 0) throw std::runtime_error("nothing to generate: pass --human N and/or --robot M");
  if (a.threads > 0) strata::set_num_threads(a.threads);
  strata::io::StagedFolder folder = geolam::stage_dataset_folder(a.out, a.force, "--out");
  const std::string staged = folder.path().string();

  std::vector<Job> jobs;
  for (int64_t i = 0; i < a.human; ++i)
    jobs.push_back({geolam::EpisodeKind::Human, i, episode_seed(a.seed, geolam::EpisodeKind::Human, i)});
  for (int64_t i = 0; i < a.robot; ++i) {
    jobs.push_back({geolam::EpisodeKind::Robot, i, episode_seed(a.seed, geolam::EpisodeKind::Robot, i)});
    geolam::check_not_evaluation_scene(jobs.back().seed, "robot demonstration " + std::to_string(i));
  }

  const auto n = static_cast<int64_t>(jobs.size());
  std::vector<geolam::ManifestEntry> entries(static_cast<std::size_t>(n));
  std::vector<std::string> errors(static_cast<std::size_t>(n));
  std::atomic<bool> failed{false};
  std::mutex progress_mutex;
  const auto start = std::chrono::steady_clock::now();
  {
    strata::train::Progress bar(n, {.desc = "generate", .every = std::max<int64_t>(1, n / 20)});
    // One episode per chunk: episodes differ in cost, and each is independent
    // of the others (its own seed), so the output does not depend on the split.
    strata::parallel_for(n, 1, [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) {
        if (failed.load()) return;
        const auto s = static_cast<std::size_t>(i);
        try {
          const geolam::Episode e = make_episode(a, jobs[s]);
          const std::string file = geolam::episode_file_name(i);
          geolam::save_episode((fs::path(staged) / file).string(), e);
          entries[s] = geolam::manifest_entry(e, file);
        } catch (const std::exception& ex) {  // parallel_for's body must not throw
          errors[s] = ex.what();
          failed.store(true);
        }
        std::lock_guard<std::mutex> lock(progress_mutex);
        bar.update(1);
      }
    });
  }
  for (const std::string& e : errors)
    if (!e.empty()) throw std::runtime_error(e);

  geolam::Manifest m;
  m.width = m.height = a.size;
  m.generator = std::string(kGenerator) + " generate --seed " + std::to_string(a.seed) + " --domain " + a.domain +
                " --frames " + std::to_string(a.frames) + " --size " + std::to_string(a.size);
  m.episodes = std::move(entries);
  geolam::write_manifest(staged, m);
  const auto publish = std::chrono::steady_clock::now();
  folder.commit();  // the dataset appears whole, manifest and all
  const auto now = std::chrono::steady_clock::now();
  const double seconds = std::chrono::duration<double>(now - start).count();
  const double publish_seconds = std::chrono::duration<double>(now - publish).count();
  int64_t frames = 0;
  uintmax_t bytes = 0;
  for (const auto& e : m.episodes) {
    frames += e.frames;
    bytes += fs::file_size(fs::path(a.out) / e.file);
  }
  std::printf("wrote %lld episodes (%d human, %d robot in domain %s), %lld frames of %dx%d, %s, to %s in %.1f s "
              "(of which %.1f s syncing and publishing the folder)\n",
              static_cast<long long>(n), a.human, a.robot, a.domain.c_str(), static_cast<long long>(frames), a.size,
              a.size, human_bytes(bytes).c_str(), a.out.c_str(), seconds, publish_seconds);
  return 0;
}

int run_info(const std::string& dir, bool verify) {
  const geolam::Dataset data(dir);
  const geolam::Manifest& m = data.manifest();
  std::map<std::string, int64_t> count, frames, min_frames, max_frames;
  std::map<std::string, int64_t> by_task_domain;
  for (const auto& e : m.episodes) {
    const std::string k = to_string(e.kind);
    ++count[k];
    frames[k] += e.frames;
    min_frames[k] = count[k] == 1 ? e.frames : std::min(min_frames[k], e.frames);
    max_frames[k] = std::max(max_frames[k], e.frames);
    if (e.kind == geolam::EpisodeKind::Robot)
      ++by_task_domain["task " + std::to_string(e.task) + (e.domain.empty() ? "" : ", " + e.domain)];
  }
  std::printf("%s: %s v%d, %lld episodes of %lldx%lld frames\n", dir.c_str(), geolam::kManifestFormat,
              geolam::kManifestVersion, static_cast<long long>(data.size()), static_cast<long long>(m.width),
              static_cast<long long>(m.height));
  if (!m.generator.empty()) std::printf("  generator: %s\n", m.generator.c_str());
  for (const auto& [k, c] : count)
    std::printf("  %-6s %6lld episodes, %8lld frames (%lld..%lld per episode, mean %.1f)\n", k.c_str(),
                static_cast<long long>(c), static_cast<long long>(frames[k]), static_cast<long long>(min_frames[k]),
                static_cast<long long>(max_frames[k]), static_cast<double>(frames[k]) / static_cast<double>(c));
  for (const auto& [k, c] : by_task_domain) std::printf("    robot %s: %lld\n", k.c_str(), static_cast<long long>(c));
  if (!verify) return 0;

  int64_t bad = 0;
  {
    strata::train::Progress bar(data.size(), {.desc = "verify", .every = std::max<int64_t>(1, data.size() / 20)});
    for (int64_t i = 0; i < data.size(); ++i) {
      try {
        data.load(i);
      } catch (const std::exception& ex) {
        ++bad;
        std::fprintf(stderr, "\n%s\n", ex.what());
      }
      bar.update(1);
    }
  }
  std::printf("verified %lld episodes: %lld bad\n", static_cast<long long>(data.size()), static_cast<long long>(bad));
  return bad == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Writes and inspects GeoLAM datasets: episode files (safetensors) and manifest.json."};
  app.require_subcommand(1);

  GenerateArgs g;
  CLI::App* gen = app.add_subcommand("generate", "Generate human clips and robot demonstrations from the synthetic world");
  gen->add_option("--out", g.out,
                  "Dataset folder to write: new or empty (built beside it and renamed into place when complete)")
      ->required();
  gen->add_option("--human", g.human, "Number of human clips (hand manipulating objects, action-free)")
      ->check(CLI::NonNegativeNumber);
  gen->add_option("--robot", g.robot, "Number of robot demonstrations (scripted expert, bowl-to-plate task)")
      ->check(CLI::NonNegativeNumber);
  gen->add_option("--size", g.size, "Frame width and height in pixels")->check(CLI::Range(8, 1024));
  gen->add_option("--frames", g.frames,
                  "Frames per human clip; a robot episode runs until the expert is done (plus 5 idle steps)")
      ->check(CLI::Range(2, 100000));
  gen->add_option("--seed", g.seed, "Dataset seed; episode i's seed is derived from it and i");
  gen->add_option("--domain", g.domain,
                  "Robot scenes: id (the training setup) or ood (novel bowl and/or table covering with distractors)")
      ->check(CLI::IsMember({"id", "ood"}));
  gen->add_option("--task", g.task, "Robot task: 0 (bowl onto plate), 1 (bowl beside plate) or both (alternating)")
      ->check(CLI::IsMember({"0", "1", "both"}));
  gen->add_option("--task-variant", g.task_variant,
                  "Robot grasp rule the expert demonstrates: calibrated (the capture funnel) or strict (1.2 cm)")
      ->check(CLI::IsMember({"calibrated", "strict"}));
  gen->add_option("--robot-max-steps", g.robot_max_steps, "Longest robot episode, in control steps (0.1 s each)")
      ->check(CLI::Range(10, 100000));
  gen->add_option("--threads", g.threads, "Worker threads (default: physical cores); the output does not depend on it")
      ->check(CLI::Range(1, 1024));
  gen->add_flag("--force", g.force,
                "Replace an existing dataset folder (all of it) once the new one is complete");

  std::string info_dir;
  bool verify = false;
  CLI::App* info = app.add_subcommand("info", "Print a dataset's manifest summary");
  info->add_option("dir", info_dir, "Dataset folder")->required();
  info->add_flag("--verify", verify, "Also load and validate every episode file against the manifest");

  geolam_data::CalibrateArgs calibrate;
  CLI::App* calibrate_cmd = geolam_data::add_calibrate(app, calibrate);

#if defined(GEOLAM_HAVE_VIDEO)  // from-videos: episodes of kind "video" made from video files
  geolam_data::FromVideosArgs videos;
  CLI::App* from_videos = geolam_data::add_from_videos(app, videos);
#endif

  CLI11_PARSE(app, argc, argv);
  try {
    if (gen->parsed()) return run_generate(g);
    if (info->parsed()) return run_info(info_dir, verify);
    if (calibrate_cmd->parsed()) return geolam_data::run_calibrate(calibrate);
#if defined(GEOLAM_HAVE_VIDEO)
    if (from_videos->parsed()) return geolam_data::run_from_videos(videos);
#endif
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "geolam_data: %s\n", ex.what());
    return 1;
  }
  return 0;
}
