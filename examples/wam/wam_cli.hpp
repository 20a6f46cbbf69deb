#pragma once
// What several geolam_wam subcommands share: the flags every long command has
// (--threads, --no-progress, --log-every), the model configuration of a
// preset with a JSON overlay, and the check that an output file's folder
// exists (nothing is created silently but run folders).
#include <CLI/CLI.hpp>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "geolam/cli/cli_checks.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/world/config_json.hpp"

namespace geolam::cli {

inline constexpr const char* kWamProgram = "geolam_wam";

// --threads, --no-progress and --log-every, the same on every long subcommand.
struct RunFlags {
  int threads = 0;
  bool no_progress = false;
  int64_t log_every = 25;

  void add_to(CLI::App* sub) {
    sub->add_option("--threads", threads, "Worker threads (0: physical cores)")->check(at_least(0))->capture_default_str();
    sub->add_flag("--no-progress", no_progress, "No progress bar (the summary lines are still printed)");
    sub->add_option("--log-every", log_every, "Progress line every N steps when stderr is not a terminal")
        ->check(at_least(1))
        ->capture_default_str();
  }
  void apply() const {
    if (threads > 0) strata::set_num_threads(threads);
  }
  // The training loop's options these flags set (name: how its messages begin; label: the bar's).
  strata::train::LoopOptions loop(const std::string& name, const std::string& label) const {
    return {.name = name, .label = label, .progress = !no_progress, .log_every = log_every};
  }
  // A progress bar over `total` units, or none with --no-progress.
  std::unique_ptr<strata::train::Progress> bar(int64_t total, const std::string& desc, int64_t every = -1) const {
    if (no_progress) return nullptr;
    return std::make_unique<strata::train::Progress>(
        total, strata::train::ProgressOptions{.desc = desc, .every = every > 0 ? every : log_every});
  }
};


// The preset's WamConfig (wam_config.hpp) with the keys of a JSON file laid over it.
inline WamConfig wam_config_from(const std::string& preset, const std::string& config_path) {
  WamConfig c = wam_preset(preset);
  if (!config_path.empty()) {
    try {
      from_json(config_json::read_file(config_path, "--config"), c);
    } catch (const std::exception& e) {
      throw std::runtime_error("--config '" + config_path + "': " + e.what());
    }
  }
  c.validate();
  return c;
}

inline void add_preset_flags(CLI::App* sub, std::string& preset, std::string& config, const std::string& what) {
  sub->add_option("--preset", preset, "World-action model preset: tiny (CI and the demo) or small (the experiments)" + what)
      ->check(CLI::IsMember({"tiny", "small"}))
      ->capture_default_str();
  sub->add_option("--config", config,
                  "JSON file of WamConfig keys laid over the preset's architecture (e.g. {\"video_width\": 64})")
      ->check(CLI::ExistingFile);
}

// The clip geometry (wam_clips.hpp): --future, and unless future_only --k, --horizon, --execute.
inline void add_clip_flags(CLI::App* sub, WamClipSpec& spec, bool future_only = false) {
  sub->add_option("--future", spec.future_offsets,
                  "Offsets of the future frames V_+ from the anchor (one per future frame of the model)")
      ->check(at_least(1))
      ->capture_default_str();
  if (future_only) return;
  sub->add_option("--k", spec.k, "Stride of the latent target Z*^t = E_la(I^t, I^t+k); must be the cache's k")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--horizon", spec.horizon, "H: action steps per chunk (must be the model's horizon)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--execute", spec.execute, "Steps of a chunk executed before replanning (inference), in [1, H]")
      ->check(at_least(1))
      ->capture_default_str();
}

}  // namespace geolam::cli
