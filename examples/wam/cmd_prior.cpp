// geolam_wam prior: the video prior, the stand-in for the paper's Wan2.2-5B
// initialization (wam/video_prior.hpp): the Video DiT pretrained with L_vid
// alone on the action-free clips of the cache (human clips and the robot
// training demos' frames, no actions), saved once and loaded by every row of
// the comparison.
//
//   geolam_wam prior --cache runs/cache.safetensors --out runs/prior.safetensors
//   geolam_wam prior --cache runs/cache.safetensors --out runs/prior_small.safetensors --preset small
//   mpirun -np 2 --bind-to core geolam_wam prior ... --threads 1   # 2 ranks, the same --batch split over them
#include <CLI/CLI.hpp>

#include <cmath>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "geolam/cli/commands.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/video_prior.hpp"
#include "geolam/cli/precision_option.hpp"
#include "wam_cli.hpp"

namespace {

struct PriorArgs {
  std::string cache, out, preset = "tiny", config;
  geolam::VideoPriorOptions o;
  std::optional<int64_t> steps;
  strata::Precision precision = strata::Precision::fp32;
  geolam::cli::RunFlags run;
};

void run_prior(PriorArgs a) {
  using geolam::cli::kWamProgram;
  geolam::check_output_file(a.out, "--out");
  a.run.apply();
  const geolam::WamConfig cfg = geolam::cli::wam_config_from(a.preset, a.config);
  a.o.steps = a.steps.value_or(geolam::video_prior_preset_steps(a.preset));
  geolam::cli::MpiLaunch mpi;  // under mpirun: one rank of a data-parallel job
  const strata::train::Ranks<float> ranks{.parallel = mpi.parallel()};
  std::ostream& say = ranks.rank().is_main() ? std::cerr : strata::train::nowhere();
  std::optional<geolam::FeatureCache> loaded;
  mpi.run([&] { loaded.emplace(geolam::FeatureCache::load(a.cache)); });
  const geolam::FeatureCache& cache = *loaded;
  say << kWamProgram << " prior: preset " << a.preset << " (video width " << cfg.video_width << ", depth "
            << cfg.video_depth << "), " << a.o.steps << " steps of " << a.o.batch << " clips, "
            << strata::precision_name(a.precision) << ", " << strata::get_num_threads() << " threads" << (ranks.size() > 1 ? " per rank, " + std::to_string(ranks.size()) + " ranks" : std::string())
            << "; cache " << cache.hash() << "\n";
  geolam::VideoPriorResult r;
  strata::train::LoopOptions loop = a.run.loop(std::string(kWamProgram) + " prior", "prior");
  loop.precision = a.precision;
  mpi.run([&] { r = geolam::train_video_prior(cache, cfg, a.o, a.out, {}, std::move(loop), ranks); });
  if (!ranks.rank().is_main()) return;
  if (const std::string cost = ranks.summary(); !cost.empty()) say << kWamProgram << " prior: " << cost << "\n";
  std::cout << "video prior: " << r.steps << " steps in " << r.seconds << " s, L_vid " << r.loss_head
            << " (first steps) -> " << r.loss_tail << " (last steps); saved '" << r.path << "'\n";
}

const geolam::cli::RegisterCommand register_prior{30, [](CLI::App& app) {
  auto args = std::make_shared<PriorArgs>();
  geolam::VideoPriorOptions& o = args->o;
  using geolam::cli::at_least;
  using geolam::cli::positive_real;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "prior", "Pretrain the Video DiT with video-only flow matching (L_vid, clean anchor) on the cache's "
               "action-free clips: the video prior every WAM row starts from");
  sub->footer(
      "Clips: every anchor of every prior episode (human clips, videos and the robot training demos' frames), "
      "futures clamped at episode ends. Unconditioned: the task embedder is left out of the update (Fast-WAM's "
      "Wan prior is text-conditioned; action-free video has no task). The file records E_v's hash and the Video "
      "DiT's configuration; train --prior checks both.");
  sub->add_option("--cache", args->cache, "Feature cache (geolam_wam cache)")->required()->check(CLI::ExistingFile);
  sub->add_option("--out", args->out, "Prior weights file to write (safetensors)")->required();
  geolam::cli::add_preset_flags(sub, args->preset, args->config, "; also sets the step count (tiny 200, small 1000)");
  sub->add_option("--steps", args->steps, "Optimizer steps (default: the preset's)")->check(at_least(1));
  sub->add_option("--batch", o.batch, "Clips per step")->check(at_least(1))->capture_default_str();
  sub->add_option("--lr", o.lr, "Peak AdamW learning rate")->check(positive_real())->capture_default_str();
  sub->add_option("--min-lr-ratio", o.min_lr_ratio, "The cosine ends at lr x this, in [0, 1]")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--warmup", o.warmup, "Steps of linear lr warmup")->check(at_least(0))->capture_default_str();
  sub->add_option("--weight-decay", o.weight_decay, "AdamW weight decay")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--clip-grad", o.clip_grad, "Max global gradient norm (0: no clipping)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--seed", o.seed, "Seed of the initialization, batches and noise")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--holdout", o.holdout_fraction,
                  "Share of the robot demos held out (their frames stay out of the prior, as they do out of WAM "
                  "training); must equal train's --holdout")
      ->check(CLI::Range(0.0, 0.99))
      ->capture_default_str();
  sub->add_option("--split-seed", o.split_seed, "Seed of the held-out split; must equal train's --split-seed")
      ->check(unsigned_integer())
      ->capture_default_str();
  geolam::cli::add_clip_flags(sub, o.spec, /*future_only=*/true);
  geolam::cli::add_precision_option(sub, args->precision);
  args->run.add_to(sub);
  sub->callback([args] { run_prior(*args); });
}};

}  // namespace
