// geolam_wam train: one world-action model run (wam/wam_trainer.hpp) on the
// feature cache: the Video DiT initialised from the video prior, the Action
// DiT denoising Z* and the action chunk with one shared τ, L_wam with all
// three terms, AdamW + warmup + cosine, clipping, EMA, a run folder with
// checkpoints and metrics, and the deployable artifact at the end.
//
//   geolam_wam train --cache runs/cache.safetensors --prior runs/prior.safetensors --out runs/wam_tiny
//   geolam_wam train ... --out runs/fast_wam --baseline          # row 2: no latent tokens at all
//   geolam_wam train ... --out runs/wam_pixel --lam pixel        # row 3: Z* of the pixel-only LAM
//   geolam_wam train ... --out runs/wam_tiny --resume auto       # continue a stopped run
//   mpirun -np 2 --bind-to core geolam_wam train ... --threads 1 # data-parallel over 2 ranks
#include <CLI/CLI.hpp>

#include <memory>
#include <string>

#include "geolam/cli/commands.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/wam/wam_trainer.hpp"
#include "train_flags.hpp"

namespace {

struct TrainArgs {
  geolam::WamTrainOptions o;
  bool baseline = false, fixed_global_batch = false;
  geolam::cli::RunFlags run;
};

void run_train(TrainArgs a) {
  geolam::WamTrainOptions& o = a.o;
  if (a.baseline) o.latent = false;
  geolam::cli::apply_run_flags(a.run, o);
  geolam::cli::MpiLaunch mpi;  // under mpirun: one rank of a data-parallel job
  o.ranks = {.parallel = mpi.parallel(), .fixed_global_batch = a.fixed_global_batch};
  // train_wam prints the run's summary (losses, held-out evaluation, files) itself.
  geolam::WamTrainResult r;
  mpi.run([&] { r = geolam::train_wam(o); });
  if (r.stopped) throw CLI::RuntimeError(128 + r.signal);
}

const geolam::cli::RegisterCommand register_train{40, [](CLI::App& app) {
  auto args = std::make_shared<TrainArgs>();
  geolam::WamTrainOptions& o = args->o;
  using geolam::cli::at_least;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "train", "Train the world-action model (Video DiT from the prior + Action DiT, coupled transition-control "
               "flow matching) on the feature cache and write its artifact");
  sub->footer(
      "The run folder (--out) receives checkpoints/ (the last --keep-checkpoints), metrics.jsonl (train rows: "
      "loss, vid, lat, act, lr, grad_norm, ema_decay; eval rows: held-out open-loop action MSE against the mean "
      "predictor and a shuffled C^t, and the flow losses) and, at the end, wam.safetensors (the EMA weights, "
      "configs, standardization and hashes; what eval and the policy load, with E_v only).\n"
      "SIGINT/SIGTERM save a checkpoint and exit 128+signal; continue with --resume auto, which ends bitwise where "
      "an uninterrupted run would. A fresh run refuses a run folder that already holds checkpoints.");
  geolam::cli::add_train_flags(sub, o);
  sub->add_option("--out", o.out, "Run folder (created): checkpoints/, metrics.jsonl, wam.safetensors")->required();
  sub->add_option("--lam", o.lam, "The cache's LAM whose Z* is the latent target (cache --lam name)")
      ->capture_default_str();
  sub->add_flag("--baseline", args->baseline,
                "The Fast-WAM-style baseline: no latent tokens and no latent parameters at all (not merely "
                "lambda_lat = 0); --lam is ignored");
  sub->add_option("--row", o.row, "Row name stored in the artifact (eval prints it; default: none, shown as wam)");
  sub->add_option("--seed", o.seed, "Seed of the initialization, the batch order and the noise")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--eval-every", o.eval_every, "Held-out evaluation every N steps (0: at start and end only)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--eval-clips", o.eval_clips, "Held-out clips per evaluation")->check(at_least(1))->capture_default_str();
  sub->add_option("--euler-steps", o.euler_steps, "N: Euler steps of the open-loop evaluation (dt = -1/N, as openpi)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--resume", o.resume,
                  "none (a fresh run; refuses a run folder that holds checkpoints), auto (the newest "
                  "checkpoint of the run folder that opens, naming any it skips; fresh if there is none), or a "
                  "checkpoint path")
      ->capture_default_str();
  sub->add_flag("--fixed-global-batch", args->fixed_global_batch,
                "Under mpirun -np N: --batch is the global batch, each rank drawing batch / N clips (by default each "
                "rank draws --batch clips, so the global batch is N x --batch)");
  args->run.add_to(sub);
  sub->callback([args] { run_train(*args); });
}};

}  // namespace
