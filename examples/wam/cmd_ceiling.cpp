// geolam_wam ceiling: the perception ceiling of the robot task
// (wam/perception_ceiling.hpp): a ridge probe from one frame's E_v tokens to
// the bowl's position, fitted on layouts of its own, driving the scripted
// expert closed loop on the fixed evaluation scenes. It learns nothing from
// the demonstrations, so it belongs to the task's calibration
// (docs/geolam/calibration.md).
//
//   geolam_wam ceiling --ev runs/ev.safetensors --layouts 500 --trials 100
#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include <strata/io/json_file.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/perception_ceiling.hpp"
#include "geolam/world/rollout.hpp"
#include "wam_cli.hpp"

namespace {

struct CeilingArgs {
  std::string ev;
  std::string probe_kind = "linear";
  geolam::BowlProbeOptions probe;
  int trials = 100;
  std::string task = "calibrated";
  std::string out;  // results JSON; empty: print only
  geolam::cli::RunFlags run;
};

void run_ceiling(const CeilingArgs& a) {
  a.run.apply();
  geolam::BowlProbeOptions po = a.probe;
  po.kind = geolam::bowl_probe_kind_from_string(a.probe_kind);
  const auto t0 = std::chrono::steady_clock::now();
  const geolam::BowlProbe probe = geolam::BowlProbe::fit(geolam::load_frame_autoencoder(a.ev), po);
  const double fit_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  geolam::RobotPhysics physics;
  physics.variant = geolam::task_variant_from_string(a.task);
  geolam::FrameOptions frames;
  frames.width = frames.height = probe.size();
  std::printf("probe: %s, %d layouts x %d frames, ridge %g", geolam::to_string(po.kind), po.layouts,
              po.frames_per_layout, po.ridge);
  if (po.kind == geolam::BowlProbeKind::Kernel) std::printf(", width %g median distances", po.width_scale);
  if (po.kind == geolam::BowlProbeKind::Mlp)
    std::printf(", hidden %lld, lr %g, at most %lld epochs (patience %lld)", static_cast<long long>(po.hidden), po.lr,
                static_cast<long long>(po.epochs), static_cast<long long>(po.patience));
  std::printf(", fitted in %.1f s; task %s, %d trials per domain\n\n", fit_s, a.task.c_str(), a.trials);
  std::printf("| domain | probe error at the start, x / y (cm, RMS) | success | rate | Wilson 95 %% | grasped |\n"
              "|---|---|---|---|---|---|\n");
  geolam::PerceptionCeilingPolicy ceiling(probe);
  nlohmann::json domains = nlohmann::json::object();
  for (geolam::Domain d : {geolam::Domain::InDomain, geolam::Domain::OutOfDomain}) {
    const auto scenes = geolam::evaluation_scenes(d, a.trials, physics);
    double ex = 0, ey = 0;
    for (const geolam::RobotScene& s : scenes) {
      const geolam::RobotSim sim(s.config, s.seed);
      const geolam::Vec3 e = probe.predict(geolam::render(sim.state(), frames.width, frames.height).rgb) -
                             sim.bowl_position();
      ex += e.x() * e.x();
      ey += e.y() * e.y();
    }
    const geolam::EvalResult r = geolam::evaluate(ceiling, scenes, 5, 200, frames);
    std::printf("| %s | %.1f / %.1f | %lld/%d | %.0f %% | [%.0f, %.0f] %% | %lld/%d |\n", geolam::to_string(d),
                100 * std::sqrt(ex / a.trials), 100 * std::sqrt(ey / a.trials), static_cast<long long>(r.successes),
                a.trials, 100 * r.success_rate, 100 * r.ci95.lo, 100 * r.ci95.hi, static_cast<long long>(r.grasps),
                a.trials);
    domains[geolam::to_string(d)] = {{"successes", r.successes}, {"trials", a.trials},
                                     {"success_rate", r.success_rate}, {"ci95_lo", r.ci95.lo},
                                     {"ci95_hi", r.ci95.hi}, {"grasps", r.grasps},
                                     {"probe_rms_x", std::sqrt(ex / a.trials)}, {"probe_rms_y", std::sqrt(ey / a.trials)}};
  }
  if (!a.out.empty()) {
    const nlohmann::json j = {{"ev", a.ev},
                              {"probe", a.probe_kind},
                              {"layouts", po.layouts},
                              {"frames_per_layout", po.frames_per_layout},
                              {"ridge", po.ridge},
                              {"task", a.task},
                              {"fit_seconds", fit_s},
                              {"domains", domains}};
    strata::io::write_json_file(a.out, j);
    std::printf("\nwrote %s\n", a.out.c_str());
  }
}

const geolam::cli::RegisterCommand register_ceiling{55, [](CLI::App& app) {
  auto args = std::make_shared<CeilingArgs>();
  using geolam::cli::at_least;
  CLI::App* sub = app.add_subcommand(
      "ceiling", "The perception ceiling: a probe from E_v tokens to the bowl's position driving the expert");
  sub->add_option("--ev", args->ev, "E_v weights (geolam_wam encoder)")->required()->check(CLI::ExistingFile);
  sub->add_option("--layouts", args->probe.layouts, "Layouts of the probe's fitting set")
      ->check(at_least(2))
      ->capture_default_str();
  sub->add_option("--frames-per-layout", args->probe.frames_per_layout, "Frames per layout, over the approach")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--probe", args->probe_kind,
                  "linear: a ridge-regularized linear map; kernel: kernel ridge regression, Gaussian kernel; mlp: a "
                  "two-hidden-layer MLP trained with AdamW, early-stopped on a tenth of the layouts")
      ->check(CLI::IsMember({"linear", "kernel", "mlp"}))
      ->capture_default_str();
  sub->add_option("--ridge", args->probe.ridge,
                  "linear: L2 penalty on the weights; kernel: added to the kernel's diagonal per fitting frame; mlp: "
                  "AdamW's weight decay")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--width", args->probe.width_scale, "kernel: the Gaussian's width in median feature distances")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--hidden", args->probe.hidden, "mlp: width of both hidden layers")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--epochs", args->probe.epochs, "mlp: at most this many passes over the fitting frames")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--patience", args->probe.patience, "mlp: epochs without a better held-out error before it stops")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--lr", args->probe.lr, "mlp: AdamW's learning rate")->check(CLI::PositiveNumber)->capture_default_str();
  sub->add_option("--trials", args->trials, "Closed-loop trials per domain")->check(at_least(1))->capture_default_str();
  sub->add_option("--task", args->task, "Task variant: calibrated or strict")
      ->check(CLI::IsMember({"calibrated", "strict"}))
      ->capture_default_str();
  sub->add_option("--out", args->out, "Also write the results as JSON to this file (for plot-layouts)");
  args->run.add_to(sub);
  sub->callback([args] {
    if (!args->out.empty()) geolam::check_output_file(args->out, "--out");
    run_ceiling(*args);
  });
}};

}  // namespace
