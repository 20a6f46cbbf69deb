// geolam_lam train: trains the latent-action model on the human clips of a
// dataset folder (examples/geolam/lam/lam_trainer.hpp) and exports its
// frozen encoder.
//
//   geolam_lam train --data data/train --tokens data/train/tokens --gfm runs/gfm_tiny.safetensors --out runs/lam_tiny
//   geolam_lam train --data data/videos --gfm runs/gfm_tiny.safetensors --out runs/lam_video   # no teacher: L_pixel only
//   geolam_lam train ... --out runs/lam_tiny --resume auto     # continue a stopped run
//   mpirun -np 2 --bind-to core geolam_lam train ... --threads 1 # data-parallel over 2 ranks
#include <CLI/CLI.hpp>

#include <cstdint>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "geolam/cli/cli_checks.hpp"
#include "geolam/cli/commands.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/cli/precision_option.hpp"
#include "geolam/lam/lam_trainer.hpp"

namespace {

struct TrainArgs {
  geolam::LamTrainOptions o;
  std::string objective = "full";
  std::optional<int64_t> steps, batch;
  std::optional<double> lr;
  bool no_progress = false, untrained = false, fixed_global_batch = false;
  double bucket_mb = 25;
};

void run_train(const TrainArgs& a) {
  geolam::LamTrainOptions o = geolam::lam_train_preset(a.o.preset);
  // Every option but the preset's three comes from the flags (whose defaults are LamTrainOptions').
  const std::string preset = o.preset;
  const int64_t steps = o.steps, batch = o.batch;
  const double lr = o.lr;
  o = a.o;
  o.preset = preset;
  o.steps = a.steps.value_or(steps);
  o.batch = a.batch.value_or(batch);
  o.lr = a.lr.value_or(lr);
  o.objective = geolam::parse_objective(a.objective);
  o.progress = !a.no_progress;
  o.train = !a.untrained;
  geolam::cli::MpiLaunch mpi(a.bucket_mb);  // under mpirun: one rank of a data-parallel job
  o.ranks = {.parallel = mpi.parallel(), .fixed_global_batch = a.fixed_global_batch};
  geolam::LamTrainResult r;
  mpi.run([&] { r = geolam::train_lam(o); });
  if (r.stopped) throw CLI::RuntimeError(128 + r.signal);
}

const geolam::cli::RegisterCommand register_train{10, [](CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  geolam::LamTrainOptions& o = args->o;
  CLI::App* sub = app.add_subcommand(
      "train", "Train the latent-action model (IDM, bottleneck, FDM, h_geo) on a frozen GFM and export its encoder");
  sub->footer(
      "The run folder (--out) receives checkpoints/ (the last --keep-checkpoints), metrics.jsonl (train rows with "
      "the loss terms, lambda_pixel and lambda_geo in force, lr, grad_norm; eval rows with the held-out L_pixel for "
      "the clip's own Z, a shuffled clip's Z, and copying I^t) and, at the end, encoder.safetensors.\n"
      "SIGINT/SIGTERM save a checkpoint and exit 128+signal; continue with --resume auto. A fresh run refuses a run "
      "folder that already holds checkpoints.");
  using geolam::cli::at_least;
  using geolam::cli::positive_real;
  using geolam::cli::unsigned_integer;
  sub->add_option("--data", o.data,
                  "Dataset folder (geolam_data generate or from-videos); the LAM trains on its human clips and "
                  "videos, never on robot demonstrations")
      ->required();
  sub->add_option("--tokens", o.tokens,
                  "Geometry-motion tokens (a geolam_tokenizer folder, or one token file) of that dataset: the clips "
                  "they describe are the training clips and M* supervises h_geo. Without it: every endpoint pair "
                  "(--strides) and no geometry loss");
  sub->add_option("--gfm", o.gfm, "Pretrained geometric model (geolam_pretrain_gfm), loaded frozen")->required();
  sub->add_option("--out", o.out, "Run folder (created): checkpoints, metrics.jsonl, encoder.safetensors")->required();
  sub->add_option("--preset", o.preset, "Model and training defaults: tiny (CI, about a minute on 2 cores) or small")
      ->check(CLI::IsMember({"tiny", "small"}))
      ->capture_default_str();
  sub->add_option("--config", o.config, "JSON file of LamConfig keys overlaid on the preset's architecture");
  sub->add_option("--objective", args->objective,
                  "full (L_pixel + λ_geo·L_geo), pixel (no teacher), feature-f0, feature-f1, feature-f01 (feature "
                  "reconstruction ablations)")
      ->check(CLI::IsMember({"full", "pixel", "feature-f0", "feature-f1", "feature-f01"}))
      ->capture_default_str();
  sub->add_option("--steps", args->steps, "Optimizer steps (default: the preset's; tiny 300, small 400)")
      ->check(at_least(1));
  sub->add_option("--batch", args->batch, "Clips per step (default: the preset's; tiny 16, small 32)")
      ->check(at_least(1));
  sub->add_option("--lr", args->lr,
                  "Peak AdamW learning rate (default: the preset's; tiny 2e-3, small 1e-3 — the paper's 1e-4 is for "
                  "batch 2048 over 200k steps)")
      ->check(positive_real());
  sub->add_option("--seed", o.seed, "Seed of the initialization and of the batch order")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--lambda-pixel", o.lambda_pixel,
                  "λ_pixel, the weight of L_pixel (the default balances its gradient at the IDM against L_geo's on "
                  "standardized M*; see lam_train_options.hpp)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--geo-hold", o.geo_hold,
                  "Steps of L_pixel alone before λ_geo ramps up (default: 5% of --steps, the paper's 10k of 200k)")
      ->check(at_least(0));
  sub->add_option("--geo-ramp", o.geo_ramp,
                  "Steps of the linear λ_geo ramp from 0 to 1 (default: 0.5% of --steps, at least 1; the paper's 1k "
                  "of 200k)")
      ->check(at_least(0));
  sub->add_option("--warmup", o.warmup, "Steps of linear lr warmup before the cosine decay (default: 5% of --steps)")
      ->check(at_least(0));
  sub->add_option("--weight-decay", o.weight_decay, "AdamW weight decay (none on biases and norms)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--clip-grad", o.clip_grad, "Max global gradient norm (0: no clipping)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--strides", o.strides, "Endpoint strides k, used without --tokens")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--holdout", o.holdout_fraction, "Share of the episodes held out for evaluation, in [0, 1)")
      ->check(CLI::Range(0.0, 0.99))
      ->capture_default_str();
  sub->add_option("--split-seed", o.split_seed, "Seed of the held-out split (kept apart from --seed)")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--eval-clips", o.eval_clips, "Held-out clips evaluated (own Z vs a shuffled Z)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--eval-every", o.eval_every, "Evaluate the held-out clips every N steps (0: at start and end)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--checkpoint-every", o.checkpoint_every,
                  "Save a checkpoint every N steps (0: only at the end and on SIGINT/SIGTERM)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--keep-checkpoints", o.keep_checkpoints, "Checkpoints kept in the run folder (the newest)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--resume", o.resume,
                  "none (a fresh run; refuses a run folder that holds checkpoints), auto (the newest "
                  "checkpoint of the run folder that opens, naming any it skips; a fresh start if there is none), "
                  "or a checkpoint path")
      ->capture_default_str();
  sub->add_option("--threads", o.threads, "Worker threads (0: physical cores)")->check(at_least(0))->capture_default_str();
  sub->add_option("--prefetch", o.prefetch, "Batches made ahead on a background thread (0: none)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--log-every", o.log_every, "Progress line every N steps when stderr is not a terminal")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_flag("--fixed-global-batch", args->fixed_global_batch,
                "Under mpirun -np N: --batch is the global batch, each rank drawing batch / N clips (by default each "
                "rank draws --batch clips, so the global batch is N x --batch)");
  sub->add_option("--bucket-mb", args->bucket_mb,
                  "Under mpirun: MiB of gradient per all-reduce; each starts as soon as its gradients are in, while "
                  "backward goes on")
      ->check(geolam::cli::positive_real())
      ->capture_default_str();
  geolam::cli::add_precision_option(sub, o.precision);
  sub->add_flag("--no-progress", args->no_progress, "No progress bar");
  sub->add_flag("--untrained", args->untrained,
                "Do not train: save the random initialization as checkpoint and encoder (the ablation's random-IDM "
                "floor)");
  sub->callback([args] { run_train(*args); });
}};

}  // namespace
