#pragma once
// The WamTrainOptions flags that `train` and `compare` share (compare trains
// every WAM row with the same ones; wam_compare.hpp sets out, lam, latent,
// seed, row and resume per row itself).
#include <CLI/CLI.hpp>

#include <string>

#include "geolam/cli/cli_checks.hpp"
#include "geolam/cli/precision_option.hpp"
#include "geolam/wam/wam_trainer.hpp"
#include "wam_cli.hpp"

namespace geolam::cli {

inline void add_train_flags(CLI::App* sub, WamTrainOptions& o) {
  sub->add_option("--cache", o.cache, "Feature cache (geolam_wam cache) with robot demonstrations")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--prior", o.prior,
                  "Video prior (geolam_wam prior) the Video DiT starts from; every compared row uses the same one "
                  "(omit only for an ablation: the Video DiT then starts from its random initialization)")
      ->check(CLI::ExistingFile);
  auto preset_text = [](const char* name) {
    const WamTrainPreset p = wam_train_preset(name);
    return std::string(name) + " " + std::to_string(p.steps) + " steps x " + std::to_string(p.batch) + " clips";
  };
  add_preset_flags(sub, o.preset, o.config,
                   "; also sets steps, batch, lr and warmup (" + preset_text("tiny") + ", " + preset_text("small") + ")");
  sub->add_option("--steps", o.steps, "Optimizer steps (default: the preset's)")->check(at_least(1));
  sub->add_option("--batch", o.batch, "Clips per step (default: the preset's)")->check(at_least(1));
  sub->add_option("--lr", o.lr, "Peak AdamW learning rate (default: the preset's)")->check(positive_real());
  sub->add_option("--warmup", o.warmup, "Steps of linear lr warmup (default: the preset's)")->check(at_least(0));
  sub->add_option("--min-lr-ratio", o.min_lr_ratio, "The cosine ends at lr x this, in [0, 1]")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--weight-decay", o.weight_decay, "AdamW weight decay (none on biases and norms)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--clip-grad", o.clip_grad, "Max global gradient norm (0: no clipping)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--ema-decay", o.ema_decay,
                  "Decay of the EMA of the weights the artifact holds (warm-up: min(decay, (1+n)/(10+n)))")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  sub->add_option("--holdout", o.holdout_fraction, "Share of the robot demos held out for evaluation, in [0, 1)")
      ->check(CLI::Range(0.0, 0.99))
      ->capture_default_str();
  sub->add_option("--split-seed", o.split_seed,
                  "Seed of the held-out split and of the evaluation's clips and noise (kept apart from --seed)")
      ->check(unsigned_integer())
      ->capture_default_str();
  add_clip_flags(sub, o.spec);
  sub->add_option("--checkpoint-every", o.checkpoint_every,
                  "Save a checkpoint every N steps (0: only at the end and on SIGINT/SIGTERM)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--keep-checkpoints", o.keep_checkpoints, "Checkpoints kept in a run folder (the newest)")
      ->check(at_least(1))
      ->capture_default_str();
  add_precision_option(sub, o.precision);
}

// --threads, --no-progress, --log-every into the trainer's options.
inline void apply_run_flags(const RunFlags& run, WamTrainOptions& o) {
  o.progress = !run.no_progress;
  o.threads = run.threads;
  o.log_every = run.log_every;
}

}  // namespace geolam::cli
