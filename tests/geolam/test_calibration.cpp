// The robot task's calibration: the capture funnel spans at least 3 pixels
// of the frame on its narrower axis everywhere in the bowl's start region,
// the simulator's grasp follows the funnel on each axis (and the strict
// variant keeps the old disc), and the scripted expert succeeds with the
// exact state and degrades with the error of its bowl estimate.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "geolam/world/calibration.hpp"
#include "geolam/world/capture_funnel.hpp"
#include "geolam/world/frame_size.hpp"
#include "geolam/world/robot.hpp"
#include "geolam/world/robot_scene.hpp"
#include "geolam/world/robot_sim.hpp"
#include "geolam/world/rollout.hpp"

namespace {

using geolam::Action;
using geolam::Domain;
using geolam::RobotSceneConfig;
using geolam::RobotSim;
using geolam::TaskVariant;
using geolam::Vec3;

// Goes (gripper open) above `target`, down to it, and closes there; true if the bowl is then held.
bool close_at(RobotSim& sim, const Vec3& target) {
  const Vec3 above = target + Vec3(0, 0, 0.06);
  for (int i = 0; i < 200 && (sim.ee() - above).norm() > 1e-9; ++i) sim.step(Action{above - sim.ee(), 1.0});
  for (int i = 0; i < 200 && (sim.ee() - target).norm() > 1e-9; ++i) sim.step(Action{target - sim.ee(), 1.0});
  EXPECT_LT((sim.ee() - target).norm(), 1e-9) << "could not reach the target";
  for (int i = 0; i < 12 && !sim.holding(); ++i) sim.step(Action{Vec3::Zero(), 0.0});
  return sim.holding();
}

TEST(Calibration, FunnelSpansThreePixelsOnItsNarrowAxisEverywhereInTheBowlRegion) {
  const geolam::WorstFunnel w = geolam::worst_funnel(geolam::RobotPhysics{});
  const geolam::FunnelPixels p =
      geolam::funnel_pixels(geolam::robot_camera(), geolam::kFrameSize, geolam::kFrameSize, w.funnel, w.grasp_height);
  EXPECT_GE(p.narrow_px(), 3.0) << "least at (" << p.worst.x() << ", " << p.worst.y() << ")";
  // ... and the camera frames the whole start region with the plate's radius around it.
  const geolam::RegionView view = geolam::region_view(geolam::robot_camera());
  EXPECT_GT(view.u_lo, 0.0);
  EXPECT_LT(view.u_hi, 1.0);
  EXPECT_GT(view.v_lo, 0.0);
  EXPECT_LT(view.v_hi, 1.0);
  // Anisotropic as the gripper is: the closing axis allows more than the pads' axis.
  EXPECT_GT(w.funnel.closing, w.funnel.pads);
  // The strict variant is the harder task: its 1.2 cm disc spans under 2 pixels at the same frame size.
  geolam::RobotPhysics strict;
  strict.variant = TaskVariant::Strict;
  const geolam::WorstFunnel s = geolam::worst_funnel(strict, 50);
  EXPECT_LT(geolam::funnel_pixels(geolam::robot_camera(), geolam::kFrameSize, geolam::kFrameSize, s.funnel,
                                  s.grasp_height)
                .narrow_px(),
            2.0);
}

TEST(Calibration, PixelSpanScalesWithTheFrameAndVanishesBehindTheCamera) {
  const geolam::Camera cam = geolam::robot_camera();
  const Vec3 p(0, 0, 0.02), dx(0.01, 0, 0);
  EXPECT_NEAR(geolam::pixel_span(cam, 128, 128, p, dx), 2.0 * geolam::pixel_span(cam, 64, 64, p, dx), 1e-9);
  EXPECT_EQ(geolam::pixel_span(cam, 64, 64, Vec3(0, 0, 2.0), dx), 0.0);  // above the eye, behind the image plane
}

TEST(CaptureFunnel, RadiiFollowTheGapThePadsAndTheRim) {
  RobotSim sim(RobotSceneConfig{}, 3);
  const auto& g = sim.physics().gripper;
  const geolam::CaptureFunnel f = sim.funnel();
  EXPECT_DOUBLE_EQ(f.pads, g.finger_half.x());
  EXPECT_DOUBLE_EQ(f.closing, 0.5 * (g.gap_max - 2.0 * sim.layout().bowl.outer_radius()));
  RobotSceneConfig strict;
  strict.physics.variant = TaskVariant::Strict;
  const geolam::CaptureFunnel s = RobotSim(strict, 3).funnel();
  EXPECT_DOUBLE_EQ(s.pads, strict.physics.grasp_tolerance);
  EXPECT_DOUBLE_EQ(s.closing, strict.physics.grasp_tolerance);
}

TEST(CaptureFunnel, GraspAcceptsInsideAndRejectsOutsideOnEachAxis) {
  for (TaskVariant variant : {TaskVariant::Calibrated, TaskVariant::Strict}) {
    RobotSceneConfig c;
    c.physics.variant = variant;
    const RobotSim fresh(c, 21);
    const geolam::CaptureFunnel f = fresh.funnel();
    const Vec3 axis = fresh.bowl_position() + Vec3(0, 0, fresh.grasp_height());
    for (const Vec3& unit : {Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(-1, 0, 0), Vec3(0, -1, 0)}) {
      const double r = unit.x() != 0 ? f.pads : f.closing;
      const char* what = geolam::to_string(variant);
      RobotSim inside = fresh;
      EXPECT_TRUE(close_at(inside, axis + 0.95 * r * unit)) << what << " " << unit.transpose();
      // Both pads touch the wall, so the bowl ends centred between them along the closing axis.
      EXPECT_NEAR(inside.bowl_position().y(), inside.ee().y(), 1e-12) << what;
      RobotSim outside = fresh;
      EXPECT_FALSE(close_at(outside, axis + 1.05 * r * unit)) << what << " " << unit.transpose();
    }
  }
}

TEST(CaptureFunnel, HeightWindowIsTheWallBetweenItsFloorAndBelowTheRim) {
  RobotSim sim(RobotSceneConfig{}, 5);
  const geolam::CaptureFunnel f = sim.funnel();
  const Vec3 bowl = sim.bowl_position();
  EXPECT_TRUE(f.captures(bowl + Vec3(0, 0, 0.5 * (f.z_lo + f.z_hi)), bowl));
  EXPECT_FALSE(f.captures(bowl + Vec3(0, 0, f.z_hi + 1e-4), bowl));
  EXPECT_FALSE(f.captures(bowl + Vec3(0, 0, f.z_lo - 1e-4), bowl));
  EXPECT_TRUE(f.height_ok(sim.grasp_height()));
}

TEST(Calibration, ExpertGatesAreFractionsOfTheFunnel) {
  RobotSim sim(RobotSceneConfig{}, 9);
  geolam::ExpertOptions o;
  o.noise = 0.0;
  const geolam::CaptureFunnel f = sim.funnel();
  const Vec3 pre = sim.bowl_position() + Vec3(0, 0, sim.grasp_height() + o.hover);
  // At the hover point, off the axis along the pads by a fraction of the funnel: it descends
  // inside align_fraction and re-centres (without descending) outside it.
  auto dz_at = [&](double fraction) {
    RobotSim s = sim;
    const Vec3 at = pre + Vec3(fraction * f.pads, 0, 0);
    for (int i = 0; i < 200 && (s.ee() - at).norm() > 1e-9; ++i) s.step(Action{at - s.ee(), 1.0});
    return geolam::expert_decide(s, o).action.delta.z();
  };
  EXPECT_LT(dz_at(0.9 * o.align_fraction), -1e-3);
  EXPECT_NEAR(dz_at(1.1 * o.align_fraction), 0.0, 1e-12);
  // The same offset in metres is inside the gate of the wider closing axis.
  RobotSim s = sim;
  const Vec3 at = pre + Vec3(0, 1.1 * o.align_fraction * f.pads, 0);
  for (int i = 0; i < 200 && (s.ee() - at).norm() > 1e-9; ++i) s.step(Action{at - s.ee(), 1.0});
  EXPECT_LT(geolam::expert_decide(s, o).action.delta.z(), -1e-3);
}

// The expert rows the calibration is frozen with (docs/geolam/calibration.md
// has them at 100 trials): loose floors, so that a change to the task, the
// expert or the harness that breaks them shows here.
TEST(Calibration, ExpertSucceedsWithTheExactStateAndDegradesWithItsBowlError) {
  auto rate = [](Domain d, double sigma, TaskVariant variant = TaskVariant::Calibrated) {
    geolam::RobotPhysics physics;
    physics.variant = variant;
    geolam::ExpertChunkPolicy expert(16, {}, sigma);
    return geolam::evaluate(expert, geolam::evaluation_scenes(d, 40, physics), 5, 200).success_rate;
  };
  EXPECT_GE(rate(Domain::InDomain, 0.0), 0.95);
  EXPECT_GE(rate(Domain::OutOfDomain, 0.0), 0.90);
  EXPECT_GE(rate(Domain::InDomain, 0.0, TaskVariant::Strict), 0.90);
  // A sub-pixel error (0.6 cm, under a pixel at 96 px) costs the calibrated task next to nothing ...
  EXPECT_GE(rate(Domain::InDomain, 0.006), 0.90);
  // ... an error of twice the funnel's width most of it.
  EXPECT_LE(rate(Domain::InDomain, 0.06), 0.40);
}

TEST(Calibration, TheBowlErrorIsTheScenesAndScalesWithSigma) {
  const geolam::ExpertChunkPolicy a(16, {}, 0.02), b(16, {}, 0.04), exact(16);
  EXPECT_EQ(a.bowl_error(7), a.bowl_error(7));
  EXPECT_NE(a.bowl_error(7), a.bowl_error(8));
  EXPECT_TRUE((2.0 * a.bowl_error(7)).isApprox(b.bowl_error(7)));
  EXPECT_EQ(a.bowl_error(7).z(), 0.0);
  EXPECT_EQ(exact.bowl_error(7), Vec3::Zero());
  EXPECT_EQ(exact.name(), "expert");
}

}  // namespace
