#pragma once
// geolam_data calibrate: the figures the robot task's calibration is chosen
// and frozen by, from rows that learn nothing (docs/geolam/calibration.md):
//   1. geometry: centimetres per pixel at grasp height over the bowl's start
//      region and the pixels the capture funnel spans on each axis, at
//      several frame sizes, for the task variant's funnel;
//   2. the renderer's cost per robot frame with and without supersampling;
//   3. the scripted expert, closed loop through the evaluation harness, on
//      the fixed in-domain and out-of-domain scenes: with the exact state,
//      and aiming for a bowl estimate with a fixed Gaussian error per axis.
//
//   geolam_data calibrate --trials 100 --sigmas 0.6,2,6
//   geolam_data calibrate --task strict --eye 0.30,0,0.55 --target -0.04,0,0 --fov 60 --pad-half 0.009 --gap-max 0.12
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <limits>
#include <cstdio>
#include <string>
#include <vector>

#include <strata/core/parallel.hpp>

#include "geolam/world/calibration.hpp"
#include "geolam/world/frame_size.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/robot_scene.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam_data {

struct CalibrateArgs {
  std::string task = "calibrated";
  std::vector<int> sizes{64, 80, geolam::kFrameSize, 128};
  std::vector<double> eye, target;  // empty: the robot camera's
  double fov = 0.0;                 // 0: the robot camera's
  double pad_half = 0.0, gap_max = 0.0;  // 0: the gripper's defaults
  int trials = 100;                      // per domain
  std::vector<double> sigmas{0.6, 2.0, 6.0};  // cm
  int render_frames = 20;
  bool skip_expert = false;
};

inline CLI::App* add_calibrate(CLI::App& app, CalibrateArgs& a) {
  CLI::App* cmd = app.add_subcommand(
      "calibrate", "The robot task's calibration figures: pixels per capture-funnel radius, render cost, expert rows");
  cmd->add_option("--task", a.task, "Task variant: calibrated (the capture funnel) or strict (1.2 cm disc)")
      ->check(CLI::IsMember({"calibrated", "strict"}));
  cmd->add_option("--sizes", a.sizes, "Frame sizes to report the geometry at")->delimiter(',');
  cmd->add_option("--eye", a.eye, "Camera eye x,y,z (metres; default: the robot camera's)")
      ->delimiter(',')
      ->expected(3);
  cmd->add_option("--target", a.target, "Camera target x,y,z")->delimiter(',')->expected(3);
  cmd->add_option("--fov", a.fov, "Horizontal field of view, degrees")->check(CLI::Range(1.0, 170.0));
  cmd->add_option("--pad-half", a.pad_half, "Pad half-width, metres (GripperGeometry::finger_half.x)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--gap-max", a.gap_max, "Open pad-to-pad gap, metres")->check(CLI::PositiveNumber);
  cmd->add_option("--trials", a.trials, "Expert trials per domain (evaluation_scenes)")->check(CLI::Range(1, 100000));
  cmd->add_option("--sigmas", a.sigmas, "Bowl-estimate errors, cm per horizontal axis")->delimiter(',');
  cmd->add_option("--render-frames", a.render_frames, "Frames timed per render setting")->check(CLI::Range(1, 100000));
  cmd->add_flag("--skip-expert", a.skip_expert, "Geometry and render cost only");
  return cmd;
}

inline int run_calibrate(const CalibrateArgs& a) {
  using namespace geolam;
  RobotPhysics physics;
  physics.variant = task_variant_from_string(a.task);
  if (a.pad_half > 0) physics.gripper.finger_half.x() = a.pad_half;
  if (a.gap_max > 0) physics.gripper.gap_max = a.gap_max;
  RobotCameraSpec spec;
  if (!a.eye.empty()) spec.eye = Vec3(a.eye[0], a.eye[1], a.eye[2]);
  if (!a.target.empty()) spec.target = Vec3(a.target[0], a.target[1], a.target[2]);
  if (a.fov > 0) spec.fov_x_deg = a.fov;
  const Camera camera = robot_camera(spec);

  const WorstFunnel w = worst_funnel(physics);
  std::printf("## Geometry (task %s)\n\ncamera eye (%.2f, %.2f, %.2f) target (%.2f, %.2f, %.2f) fov %.0f deg; "
              "narrowest funnel over 500 ID + 500 OOD layouts: pads %.2f cm, closing %.2f cm; grasp height %.1f mm\n\n",
              a.task.c_str(), spec.eye.x(), spec.eye.y(), spec.eye.z(), spec.target.x(), spec.target.y(),
              spec.target.z(), spec.fov_x_deg, 100 * w.funnel.pads, 100 * w.funnel.closing, 1000 * w.grasp_height);
  const RegionView view = region_view(camera);
  std::printf("the start region widened by 8 cm (and its corners 20 cm up) spans u %.3f-%.3f, v %.3f-%.3f of the "
              "frame\n\n",
              view.u_lo, view.u_hi, view.v_lo, view.v_hi);
  std::printf("| frame | cm per px | pads radius (px) | closing radius (px) | narrower (px) | least at (x, y) |\n"
              "|---|---|---|---|---|---|\n");
  for (int s : a.sizes) {
    const FunnelPixels p = funnel_pixels(camera, s, s, w.funnel, w.grasp_height);
    std::printf("| %d | %.2f-%.2f | %.2f | %.2f | %.2f | (%.2f, %.2f) |\n", s, p.cm_per_px_min, p.cm_per_px_max,
                p.pads_px, p.closing_px, p.narrow_px(), p.worst.x(), p.worst.y());
  }

  // The least of 5 repeats: the cores may be shared, and the least is the cost without the others' load.
  std::printf("\n## Render cost (one robot frame, least of 5 repeats of %d frames, %d threads)\n\n"
              "| frame | samples | ms per frame |\n|---|---|---|\n", a.render_frames, strata::get_num_threads());
  RobotSceneConfig rc;
  rc.physics = physics;
  for (int s : {64, kFrameSize})
    for (int ss : {1, 2}) {
      RenderOptions ro;
      ro.supersample = ss;
      std::vector<SceneState> scenes;
      for (int i = 0; i < a.render_frames; ++i) {
        scenes.push_back(RobotSim(rc, static_cast<uint64_t>(i)).state());
        scenes.back().camera = camera;
      }
      double best = std::numeric_limits<double>::infinity();
      for (int rep = 0; rep < 5; ++rep) {
        const auto t0 = std::chrono::steady_clock::now();
        for (const SceneState& st : scenes) (void)render(st, s, s, ro);
        best = std::min(best, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      }
      std::printf("| %d | %dx%d | %.2f |\n", s, ss, ss, best / a.render_frames);
    }
  if (a.skip_expert) return 0;

  std::printf("\n## Expert (task %s, %d trials per domain, chunk 16 executing 5, 200 steps)\n\n"
              "| policy | domain | success | rate | Wilson 95 %% | grasped |\n|---|---|---|---|---|---|\n",
              a.task.c_str(), a.trials);
  std::vector<double> sigmas{0.0};
  for (double s : a.sigmas) sigmas.push_back(s / 100.0);
  for (double sigma : sigmas) {
    ExpertChunkPolicy expert(16, {}, sigma);
    for (Domain d : {Domain::InDomain, Domain::OutOfDomain}) {
      const EvalResult r = evaluate(expert, evaluation_scenes(d, a.trials, physics), 5, 200);
      std::printf("| %s | %s | %lld/%d | %.0f %% | [%.0f, %.0f] %% | %lld/%d |\n", expert.name().c_str(),
                  to_string(d), static_cast<long long>(r.successes), a.trials, 100 * r.success_rate,
                  100 * r.ci95.lo, 100 * r.ci95.hi, static_cast<long long>(r.grasps), a.trials);
    }
  }
  return 0;
}

}  // namespace geolam_data
