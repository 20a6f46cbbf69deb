// geolam_wam compare: the closed-loop comparison at toy scale
// (wam/wam_compare.hpp): ours (GeoLAM Z*), the Fast-WAM-style baseline (no
// latent tokens) and ours with the pixel-only LAM's Z*, trained on the same
// cache with the same prior, steps and budget per seed, then the scripted
// expert (ceiling) and the zero policy (floor), all on the same seeded ID and
// OOD scenes; on request (--rows) the rows that bound the result: the
// privileged-state rows (state-flow, state-mse) and the perception ceiling.
// Resumable: rerun the same command after a stop or a crash.
//
//   geolam_wam compare --preset small --cache runs/cache.safetensors --prior runs/prior_small.safetensors
//     --ev runs/ev.safetensors --out runs/compare_small
#include <CLI/CLI.hpp>

#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "geolam/cli/commands.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/wam_compare.hpp"
#include "train_flags.hpp"

namespace {

struct CompareArgs {
  geolam::CompareOptions o;
  std::string probe_kind = "mlp";
  bool no_figures = false;
  geolam::cli::RunFlags run;
};

void run_compare_cmd(CompareArgs a) {
  geolam::CompareOptions& o = a.o;
  geolam::cli::apply_run_flags(a.run, o.train);
  a.run.apply();
  o.figures = !a.no_figures;
  o.probe.kind = geolam::bowl_probe_kind_from_string(a.probe_kind);
  o.train.euler_steps = o.policy.euler_steps;  // the trainer's held-out evaluation integrates as deployed
  if (!o.ev.empty()) {
    const int size = static_cast<int>(geolam::load_frame_autoencoder(o.ev)->config().image_size);
    o.frames.width = o.frames.height = size;  // the policies see frames of E_v's size
  }
  geolam::cli::MpiLaunch mpi;  // under mpirun: the units spread over the ranks
  o.ranks = {.parallel = mpi.parallel()};
  geolam::CompareResult r;
  mpi.run([&] { r = geolam::run_compare(o); });
  if (!o.ranks.rank().is_main()) return;
  std::cout << r.markdown;
  if (r.stopped) throw CLI::RuntimeError(128 + r.signal);
}

const geolam::cli::RegisterCommand register_compare{80, [](CLI::App& app) {
  auto args = std::make_shared<CompareArgs>();
  geolam::CompareOptions& o = args->o;
  using geolam::cli::at_least;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "compare", "Train and evaluate every row of the comparison (ours, Fast-WAM-style baseline, ours with the "
                 "pixel-only LAM, expert, zero) per seed on the same scenes and write compare.md");
  sub->footer(
      "The cache must hold the LAMs 'geolam' and 'pixel' (cache --lam geolam=... --lam pixel=...) and their E_la "
      "hashes must differ; every trained row must share the cache hash and the step count (checked before "
      "training and after every row). --out receives <row>-seed<k>/ (the run folder, result.json when the row is "
      "done, rollout.png) and compare.md / compare.json, rewritten after every row. A row with result.json is "
      "skipped, an unfinished one resumes from its newest checkpoint; SIGINT/SIGTERM stop after a checkpoint "
      "(exit 128+signal). A projected total is printed after the first 20 training steps.");
  geolam::cli::add_train_flags(sub, o.train);
  sub->add_option("--ev", o.ev, "The E_v the cache was built with (the policies encode frames with it)")
      ->check(CLI::ExistingFile);
  sub->add_option("--out", o.out, "Comparison folder (created)")->required();
  sub->add_option("--rows", o.rows,
                  "Rows to run, in table order (default: ours fast-wam ours-pixel-lam expert zero; also state-flow, "
                  "state-mse: the privileged-state rows, and ceiling: the perception ceiling)")
      ->delimiter(',')
      ->check(CLI::IsMember(
          {"ours", "fast-wam", "ours-pixel-lam", "state-flow", "state-mse", "ceiling", "expert", "zero"}));
  sub->add_option("--data", o.data,
                  "state rows: the dataset folder the cache was built from (default: the path the cache records)")
      ->check(CLI::ExistingDirectory);
  sub->add_option("--state-config", o.state_config,
                  "state rows: JSON of WamConfig keys laid over the preset for their Action DiT, in place of "
                  "--config (which the WAM rows keep)")
      ->check(CLI::ExistingFile);
  sub->add_option("--state-mlp-width", o.state_mlp_width, "state-mse: the MLP's hidden width")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--state-mlp-blocks", o.state_mlp_blocks, "state-mse: the MLP's residual blocks")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--probe", args->probe_kind, "ceiling: the probe, mlp, kernel or linear (perception_ceiling.hpp)")
      ->check(CLI::IsMember({"linear", "kernel", "mlp"}))
      ->capture_default_str();
  sub->add_option("--probe-layouts", o.probe.layouts, "ceiling: layouts of the probe's fitting set")
      ->check(at_least(2))
      ->capture_default_str();
  sub->add_option("--probe-frames", o.probe.frames_per_layout, "ceiling: fitting frames per layout, over the approach")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--probe-ridge", o.probe.ridge, "ceiling: the probe's ridge (mlp: AdamW's weight decay)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--probe-width", o.probe.width_scale, "ceiling (kernel): the Gaussian's width in median distances")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--seeds", o.seeds, "Seeds per trained row (default: 1 at tiny, 2 at small)")->check(at_least(1));
  sub->add_option("--first-seed", o.first_seed, "The first seed; row seeds are first, first+1, ...")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--trials", o.trials, "Closed-loop trials per domain (default: 20 at tiny, 50 at small)")
      ->check(at_least(1));
  sub->add_option("--euler-steps", o.policy.euler_steps, "N: Euler steps per replan (and of the open-loop MSE)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--max-steps", o.max_steps, "Control steps before a trial counts as failed")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--eval-clips", o.eval_clips, "Held-out clips of each row's open-loop action MSE")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_flag("--no-figures", args->no_figures, "Skip the rollout.png of each trained row");
  args->run.add_to(sub);
  sub->callback([args] { run_compare_cmd(*args); });
}};

}  // namespace
