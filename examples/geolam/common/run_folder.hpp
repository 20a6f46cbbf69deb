#pragma once
// The resume rules every GeoLAM training run folder follows (the LAM trainer,
// lam/lam_trainer.hpp, and the world-action trainer, wam/wam_trainer.hpp):
//   --resume none (or empty)  a fresh run; refuses a folder that already holds
//                             checkpoints, so a good one is never overwritten
//   --resume auto             the newest checkpoint, and an error rather than a
//                             silent fall-back to an older one when it does not
//                             open (CheckpointManager::latest would fall back)
//   --resume <path>           that file
// and a restored run must have been written by a run of the same identity
// (everything that changes its numbers), with the data loader's position.
#include <cstdint>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/io.hpp>
#include <strata/train.hpp>

namespace geolam::run_folder {

// The checkpoint to resume from, or none; `out` names the run folder in messages.
inline std::optional<std::string> resume_path(const std::string& resume, const std::string& out,
                                              const strata::io::CheckpointManager& m) {
  const std::vector<int64_t> steps = m.steps();
  if (resume.empty() || resume == "none") {
    if (!steps.empty())
      throw std::runtime_error("run folder '" + out + "' already holds checkpoints (newest: '" +
                               m.path_for(steps.back()) +
                               "'); pass --resume auto to continue that run, or choose another --out");
    return std::nullopt;
  }
  std::string path;
  if (resume == "auto") {
    if (steps.empty()) return std::nullopt;
    path = m.path_for(steps.back());
  } else {
    path = resume;
    if (!std::filesystem::is_regular_file(path)) throw std::runtime_error("resume: no checkpoint file at '" + path + "'");
  }
  try {
    strata::io::CheckpointFile f(path);
  } catch (const std::exception& e) {
    throw std::runtime_error("resume: checkpoint '" + path + "' cannot be read (" + e.what() +
                             "); move it away to resume from an older one (--resume <path>)");
  }
  return path;
}

// Restores `state` from the checkpoint at `path` and puts `sampler` where the
// run left off; returns the step to continue from.
inline int64_t restore(const std::string& path, strata::train::Resumable<float>& state, const nlohmann::json& identity,
                       strata::train::Sampler& sampler) {
  try {
    strata::train::restore(strata::io::CheckpointFile(path), state);
  } catch (const std::exception& e) {
    throw std::runtime_error("resume: '" + path + "': " + e.what());
  }
  if (state.config != identity)
    throw std::runtime_error("resume: '" + path + "' was written by a run with other settings " + state.config.dump() +
                             "; this run is " + identity.dump());
  if (!state.loader) throw std::runtime_error("resume: '" + path + "' has no data-loader state");
  sampler.set_state(*state.loader);
  return state.step;
}

// The mean of the first (head) or last n values of a loss curve; NaN when empty.
inline double curve_mean(const std::vector<double>& v, bool head, std::size_t n) {
  n = std::min(n, v.size());
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) s += v[head ? i : v.size() - n + i];
  return s / static_cast<double>(n);
}

}  // namespace geolam::run_folder
