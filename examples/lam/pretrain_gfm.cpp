// geolam_pretrain_gfm: the command line of a GFM pretraining run
// (geolam/gfm/gfm_trainer.hpp): the geometric foundation model stand-in
// pretrained on frames of the synthetic world and saved as safetensors for
// the latent-action model, which loads and freezes it.
//
//   geolam_pretrain_gfm --preset tiny --out runs/gfm_tiny.safetensors --metrics runs/gfm_tiny.jsonl
//   geolam_pretrain_gfm --preset small --out runs/gfm_small.safetensors --data data/train
//   mpirun -np 2 --bind-to core geolam_pretrain_gfm --preset small --threads 1 --out ...   # 2 ranks
//
// A run is a function of its flags: frames are drawn from --seed and the
// sample index, so the same command gives the same weights for any --threads,
// and --resume continues a stopped run to the weights it would have reached.
#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

#include "geolam/cli/cli_checks.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/cli/precision_option.hpp"
#include "geolam/gfm/gfm_trainer.hpp"

namespace {

using geolam::cli::at_least;
using geolam::cli::positive_real;
using geolam::cli::unsigned_integer;
constexpr const char* kProgram = geolam::kGfmProgram;

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Pretrains the GeoLAM geometric foundation model stand-in (a small ViT with depth and normal heads "
               "and a multi-level RGB decoder) on synthetic-world frames, and saves it as safetensors.",
               kProgram};
  app.footer(
      "Losses: depth L1 and normal (1 - cos) on pixels that hit a surface, RGB MSE of the reconstruction from all "
      "feature levels.\nOn a shared, busy machine set OMP_WAIT_POLICY=passive: spinning OpenMP threads of competing "
      "processes slow every step many times over.");
  geolam::GfmRunOptions a;
  app.add_option("--preset", a.preset, "Model and training defaults: tiny (CI, a minute on 2 cores) or small")
      ->check(CLI::IsMember({"tiny", "small"}))
      ->capture_default_str();
  app.add_option("--config", a.config,
                 "JSON file overriding the preset: {\"model\": {GfmConfig keys}, \"train\": {GfmTrainOptions keys}}")
      ->check(CLI::ExistingFile);
  app.add_option("--out", a.out, "Weights file to write (safetensors; written atomically)")->required();
  app.add_option("--steps", a.steps, "Optimizer steps (default: the preset's)")->check(at_least(1));
  app.add_option("--batch", a.batch, "Frames per step (default: the preset's)")->check(at_least(1));
  app.add_option("--lr", a.lr, "Peak AdamW learning rate (default: the preset's)")->check(positive_real());
  app.add_option("--seed", a.seed, "Seed of the initialization and of the rendered frames (default 0)")
      ->check(unsigned_integer());
  app.add_option("--threads", a.threads, "Worker threads (default: physical cores)")->check(at_least(0));
  app.add_option("--data", a.data,
                 "Dataset folder (manifest.json + episodes) to take frames from instead of rendering new ones; "
                 "geometry targets are regenerated from each episode's seed and config")
      ->check(CLI::ExistingDirectory);
  app.add_option("--metrics", a.metrics, "Write per-step metrics as JSON Lines to this file");
  app.add_option("--preview", a.preview,
                 "At the end, write a PNG of 8 held-out frames: input, reconstruction, depth and normals (target and "
                 "prediction)");
  app.add_option("--resume", a.resume, "none (a fresh run; refuses a --checkpoint-dir that holds checkpoints), auto (the newest checkpoint "
                 "that opens, naming any it skips), or a checkpoint path")
      ->capture_default_str();
  app.add_option("--checkpoint-dir", a.checkpoint_dir, "Folder of training checkpoints (default: <out>.ckpt)");
  app.add_option("--checkpoint-every", a.checkpoint_every,
                 "Save a checkpoint every N steps (0: only at the end and on SIGINT/SIGTERM)")
      ->check(at_least(0))
      ->capture_default_str();
  app.add_option("--eval-every", a.eval_every, "Evaluate the held-out batch every N steps (0: at start and end only)")
      ->check(at_least(0))
      ->capture_default_str();
  app.add_option("--prefetch", a.prefetch, "Batches rendered ahead on a background thread (0: none)")
      ->check(at_least(0))
      ->capture_default_str();
  app.add_option("--log-every", a.log_every, "Progress line every N steps when stderr is not a terminal")
      ->check(at_least(1))
      ->capture_default_str();
  app.add_flag("--fixed-global-batch", a.ranks.fixed_global_batch,
               "Under mpirun -np N: --batch is the global batch, each rank drawing batch / N frames (by default each "
               "rank draws --batch frames, so the global batch is N x --batch)");
  geolam::cli::add_precision_option(&app, a.precision);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    geolam::cli::MpiLaunch mpi;  // under mpirun: one rank of a data-parallel job
    a.ranks.parallel = mpi.parallel();
    geolam::GfmRunResult r;
    mpi.run([&] { r = geolam::train_gfm(a); });
    return r.stopped ? 128 + r.signal : 0;
  } catch (const std::exception& e) {
    std::cerr << kProgram << ": error: " << e.what() << "\n";
    return 1;
  }
}
