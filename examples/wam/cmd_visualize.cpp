// geolam_wam visualize: the two pictures of wam/wam_visualize.hpp:
//   rollout.png    one closed-loop trial, a frame per replan with the chunk
//                  drawn (yellow: the executed prefix, cyan: planned, not
//                  executed; red: where the replan starts), then the final state
//   one_step.png   held-out clips: anchor, and per future frame the truth and
//                  the one-step estimate x̂ = V_{+,s} − s·û_vid, decoded by E_v
//
//   geolam_wam visualize --wam runs/wam_tiny/wam.safetensors --ev runs/ev.safetensors
//     --cache runs/cache.safetensors --out runs/wam_tiny/figures
#include <CLI/CLI.hpp>

#include <algorithm>
#include <filesystem>
#include <iostream>
#include <memory>
#include <numeric>
#include <string>
#include <vector>

#include "geolam/cli/commands.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_policy.hpp"
#include "geolam/wam/wam_visualize.hpp"
#include "wam_cli.hpp"

namespace {

struct VisualizeArgs {
  std::string wam, ev, cache, out;
  std::string domain = "id";
  int scene = 0;
  int frame_size = 128;
  int64_t frames = 8, clips = 4, max_steps = 200, euler_steps = 10;
  double s = 0.5;
  double holdout_fraction = 0.1;
  uint64_t split_seed = 0, seed = 0;
  int threads = 0;
};

void run_visualize(const VisualizeArgs& a) {
  namespace fs = std::filesystem;
  using geolam::cli::kWamProgram;
  if (a.threads > 0) strata::set_num_threads(a.threads);
  std::unique_ptr<geolam::WamPolicy> policy =
      geolam::load_wam_policy(a.wam, a.ev, {.euler_steps = a.euler_steps, .seed = a.seed});
  const geolam::WamArtifact& art = policy->artifact();
  // Read the cache before writing anything: a wrong --cache fails first.
  const geolam::FeatureCache cache = geolam::FeatureCache::load(a.cache);
  if (cache.hash() != art.cache_hash)
    std::cerr << kWamProgram << " visualize: warning: the model was trained on cache " << art.cache_hash
              << ", this is " << cache.hash() << "; its held-out clips may have been seen in training\n";
  fs::create_directories(a.out);

  // (a) the rollout strip
  const geolam::Domain domain = geolam::domain_from_string(a.domain);
  const geolam::RobotScene scene = geolam::evaluation_scenes(domain, a.scene + 1).back();
  geolam::RolloutStripOptions ro;
  ro.frame_size = a.frame_size;
  ro.max_frames = a.frames;
  ro.execute = art.spec.execute;
  ro.max_steps = a.max_steps;
  ro.frames.width = ro.frames.height = static_cast<int>(policy->encoder().config().image_size);
  const std::string strip = (fs::path(a.out) / "rollout.png").string();
  const geolam::TrialResult trial = geolam::save_rollout_strip(strip, *policy, scene, ro);
  std::cout << "rollout: " << a.domain << " scene " << a.scene << " (task " << scene.config.task << "), "
            << (trial.success ? "success" : "no success") << " after " << trial.steps << " steps (" << trial.time
            << " s), " << trial.replans << " replans; wrote '" << strip << "'\n";

  // (b) decoded one-step estimates on held-out clips
  geolam::WamDataOptions dopt;
  dopt.spec = art.spec;
  dopt.lam = art.lam;
  dopt.holdout_fraction = a.holdout_fraction;
  dopt.split_seed = a.split_seed;
  const geolam::WamClipSource source(cache, art.model->config(), dopt);
  const std::vector<geolam::WamClipIndex>& held = source.held_out().empty() ? source.train() : source.held_out();
  if (held.empty()) throw std::runtime_error("--cache '" + a.cache + "' has no robot clips to show");
  if (source.held_out().empty())
    std::cerr << kWamProgram << " visualize: warning: no held-out clips (--holdout 0?); showing training clips\n";
  const auto n = static_cast<int64_t>(held.size());
  const int64_t k = std::min(a.clips, n);
  std::vector<int64_t> idx;
  for (int64_t i = 0; i < k; ++i) idx.push_back(i * n / k);  // spread over the held-out demos
  const geolam::WamBatch batch = source.batch(held, idx, a.seed, 0);
  const std::string est = (fs::path(a.out) / "one_step.png").string();
  const geolam::OneStepEstimates e =
      geolam::save_one_step_estimates(est, *art.model, art.stats.video, policy->encoder(), batch, a.s, a.seed);
  std::cout << "one-step estimates at s = " << e.s << " on " << e.samples << " held-out clips: token MSE";
  for (std::size_t f = 0; f < e.token_mse.size(); ++f)
    std::cout << (f ? ", " : " ") << "future " << f + 1 << " " << e.token_mse[f] << " (noisy input "
              << e.noisy_mse[f] << ")";
  std::cout << "; wrote '" << est << "'\n";
}

const geolam::cli::RegisterCommand register_visualize{70, [](CLI::App& app) {
  auto args = std::make_shared<VisualizeArgs>();
  using geolam::cli::at_least;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "visualize", "Write rollout.png (a closed-loop trial with the executed chunks drawn) and one_step.png "
                   "(decoded one-step estimates of the future frames beside the truth)");
  sub->footer(
      "rollout.png: one frame per replan (at most --frames, evenly spaced), the end-effector path of the chunk "
      "projected with the scene camera: yellow the executed prefix, cyan the rest, red the start; the last cell "
      "is the final state. one_step.png: a row per held-out clip: anchor | true future 1 | estimate 1 | ...; "
      "the estimate is x = V_+,s - s * u_vid at one s, decoded through E_v's decoder (its only use).");
  sub->add_option("--wam", args->wam, "WAM artifact (<run>/wam.safetensors)")->required()->check(CLI::ExistingFile);
  sub->add_option("--ev", args->ev, "The E_v the cache was built with")->required()->check(CLI::ExistingFile);
  sub->add_option("--cache", args->cache, "The feature cache the model was trained on (for held-out clips)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--out", args->out, "Folder for rollout.png and one_step.png (created)")->required();
  sub->add_option("--domain", args->domain, "Domain of the rollout's scene: id or ood")
      ->check(CLI::IsMember({"id", "ood"}))
      ->capture_default_str();
  sub->add_option("--scene", args->scene, "Index of the rollout's scene in the evaluation list of --domain")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--frames", args->frames, "Replans shown in the strip (evenly spaced)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--frame-size", args->frame_size, "Pixels of each drawn frame of the strip")
      ->check(at_least(8))
      ->capture_default_str();
  sub->add_option("--max-steps", args->max_steps, "Control steps of the rollout before it stops")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--euler-steps", args->euler_steps, "N: Euler steps per replan")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--clips", args->clips, "Held-out clips (rows) of one_step.png")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--s", args->s, "Video flow time s of the one-step estimates, in (0, 1]")
      ->check(CLI::Range(1e-6, 1.0))
      ->capture_default_str();
  sub->add_option("--holdout", args->holdout_fraction, "The run's held-out share (train --holdout)")
      ->check(CLI::Range(0.0, 0.99))
      ->capture_default_str();
  sub->add_option("--split-seed", args->split_seed, "The run's split seed (train --split-seed)")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--seed", args->seed, "Seed of the policy's and the estimates' noise")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--threads", args->threads, "Worker threads (0: physical cores)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->callback([args] { run_visualize(*args); });
}};

}  // namespace
