// The robot task: scene layout, the kinematic simulator's rules (clamping,
// workspace, gripper rate, grasp and release), the scripted expert through
// the closed-loop harness (ceiling), the zero policy (floor), blind replays,
// per-interval labels, determinism, the Wilson interval and the configs' JSON.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "geolam/world/robot.hpp"
#include "geolam/world/robot_scene.hpp"
#include "geolam/world/robot_sim.hpp"
#include "geolam/world/rollout.hpp"
#include "geolam/world/wilson.hpp"

namespace {

using geolam::Action;
using geolam::Domain;
using geolam::RobotPhase;
using geolam::RobotEpisodeConfig;
using geolam::RobotSceneConfig;
using geolam::RobotSim;
using geolam::Vec3;

double dist_xy(const Vec3& a, const Vec3& b) { return std::hypot(a.x() - b.x(), a.y() - b.y()); }

RobotSceneConfig scene_config(Domain d, int task) {
  RobotSceneConfig c;
  c.domain = d;
  c.task = task;
  return c;
}

// Drives the end effector to `target` with straight moves (at most max_step each).
void move_to(RobotSim& sim, const Vec3& target, double gripper) {
  for (int i = 0; i < 200 && (sim.ee() - target).norm() > 1e-9; ++i) sim.step(Action{target - sim.ee(), gripper});
  ASSERT_LT((sim.ee() - target).norm(), 1e-9) << "could not reach the target";
}

// The end-effector pose at which the pads grip the bowl where it stands.
Vec3 grasp_point(const RobotSim& sim) { return sim.bowl_position() + Vec3(0, 0, sim.grasp_height()); }

// ---------------------------------------------------------------- layout

TEST(RobotScene, LayoutIsAFunctionOfTheSeedAndNotOfTheTask) {
  const auto a = geolam::sample_robot_layout(scene_config(Domain::InDomain, 0), 11);
  const auto b = geolam::sample_robot_layout(scene_config(Domain::InDomain, 1), 11);
  const auto c = geolam::sample_robot_layout(scene_config(Domain::InDomain, 0), 12);
  EXPECT_EQ(a.bowl_start, b.bowl_start);
  EXPECT_EQ(a.plate_position, b.plate_position);
  EXPECT_EQ(a.ee_start, b.ee_start);
  EXPECT_NE(a.goal, b.goal);  // only the goal depends on the task
  EXPECT_NEAR(b.goal.y() - a.goal.y(), geolam::RobotPhysics{}.beside_offset, 1e-12);
  EXPECT_NE(a.bowl_start, c.bowl_start);
}

TEST(RobotScene, PlacementKeepsTheGoalsAwayFromTheBowl) {
  std::set<long> cells;  // 5 cm cells the bowl starts in
  for (Domain d : {Domain::InDomain, Domain::OutOfDomain})
    for (uint64_t seed = 0; seed < 200; ++seed) {
      const auto L = geolam::sample_robot_layout(scene_config(d, 0), seed);
      const geolam::RobotPhysics P;
      EXPECT_GE(dist_xy(L.bowl_start, L.plate_position), 0.19);
      EXPECT_GE(dist_xy(L.bowl_start, geolam::robot_goal(L, 0, P)), 0.12);
      EXPECT_GE(dist_xy(L.bowl_start, geolam::robot_goal(L, 1, P)), 0.12);
      EXPECT_LE(std::abs(geolam::robot_goal(L, 1, P).y()), 0.23 + 1e-12);
      EXPECT_EQ(L.bowl_start.z(), 0.0);
      cells.insert(std::lround(L.bowl_start.x() / 0.05) * 100 + std::lround(L.bowl_start.y() / 0.05));
    }
  EXPECT_GT(cells.size(), 40u);  // spread over the region, so a blind policy cannot know where to go
}

TEST(RobotScene, OutOfDomainShiftsTheBowlOrTheBackground) {
  const auto id = geolam::sample_robot_layout(scene_config(Domain::InDomain, 0), 5);
  EXPECT_EQ(id.base.bodies.size(), 6u);  // table, plate, bowl, two fingers, wrist
  EXPECT_EQ(id.base.bodies[0].material.pattern, geolam::Pattern::Wood);
  for (uint64_t seed = 0; seed < 20; ++seed) {
    RobotSceneConfig c = scene_config(Domain::OutOfDomain, 0);
    c.ood_shift = geolam::OodShift::Bowl;
    const auto bowl = geolam::sample_robot_layout(c, seed);
    EXPECT_LT(bowl.bowl.radius, 0.047);  // in-domain bowls are 0.048..0.052
    EXPECT_GT(bowl.bowl.rim_height / bowl.bowl.radius, 0.84);  // and deeper
    EXPECT_EQ(bowl.base.bodies.size(), 6u);
    c.ood_shift = geolam::OodShift::Background;
    const auto bg = geolam::sample_robot_layout(c, seed);
    EXPECT_NE(bg.base.bodies[0].material.pattern, geolam::Pattern::Wood);
    int distractors = 0;
    for (const auto& b : bg.base.bodies) {
      if (b.role != geolam::BodyRole::Distractor) continue;
      ++distractors;
      EXPECT_GE(dist_xy(b.pose.t, bg.bowl_start), 0.11);
      EXPECT_GE(dist_xy(b.pose.t, bg.plate_position), 0.11);
    }
    EXPECT_GE(distractors, 2);
    EXPECT_LE(distractors, 3);
    EXPECT_GE(bg.bowl.radius, 0.048);  // the bowl is the in-domain one
  }
}

// ---------------------------------------------------------------- simulator rules

TEST(RobotSim, ClampsTheDeltaToMaxStepKeepingItsDirection) {
  RobotSim sim(RobotSceneConfig{}, 3);
  const Vec3 start = sim.ee();
  const Vec3 applied = sim.step(Action{Vec3(0.3, -0.4, 0.0), 1.0});
  const double max_step = sim.physics().max_step;
  EXPECT_NEAR(applied.norm(), max_step, 1e-12);
  EXPECT_NEAR(applied.x() / applied.y(), -0.75, 1e-12);
  EXPECT_EQ(sim.ee(), start + applied);
  const Vec3 small = sim.step(Action{Vec3(0.001, 0.002, -0.003), 1.0});
  EXPECT_NEAR((small - Vec3(0.001, 0.002, -0.003)).norm(), 0.0, 1e-15);  // small moves pass unchanged
  EXPECT_NEAR(sim.time(), 0.2, 1e-12);
}

TEST(RobotSim, StaysInTheWorkspaceWithTheFingersAboveTheTable) {
  RobotSim sim(RobotSceneConfig{}, 3);
  for (int i = 0; i < 40; ++i) sim.step(Action{Vec3(1.0, 0.0, -1.0), 1.0});
  const auto& P = sim.physics();
  EXPECT_DOUBLE_EQ(sim.ee().x(), P.workspace_hi.x());
  EXPECT_DOUBLE_EQ(sim.ee().z(), P.gripper.tip_depth() + P.tip_clearance);
  const Vec3 applied = sim.step(Action{Vec3(0.01, 0.0, -0.01), 1.0});
  EXPECT_EQ(applied, Vec3::Zero());  // pinned in the corner: nothing is applied
}

TEST(RobotSim, GripperOpeningMovesAtAFiniteRate) {
  RobotSim sim(RobotSceneConfig{}, 3);  // the gripper starts far above the bowl: nothing to grasp
  ASSERT_EQ(sim.opening(), 1.0);
  std::vector<double> seen;
  for (int i = 0; i < 12; ++i) {
    sim.step(Action{Vec3::Zero(), 0.0});
    seen.push_back(sim.opening());
  }
  EXPECT_NEAR(seen[0], 0.9, 1e-12);
  EXPECT_NEAR(seen[4], 0.5, 1e-12);
  EXPECT_NEAR(seen[9], 0.0, 1e-12);
  EXPECT_EQ(seen[11], 0.0);
  sim.step(Action{Vec3::Zero(), 0.35});
  EXPECT_NEAR(sim.opening(), 0.1, 1e-12);
  EXPECT_FALSE(sim.holding());
}

TEST(RobotSim, GraspCarriesTheBowlAndReleaseOverThePlateRestsItThere) {
  RobotSim sim(scene_config(Domain::InDomain, 0), 21);
  const Vec3 bowl0 = sim.bowl_position();
  move_to(sim, grasp_point(sim) + Vec3(0, 0, 0.06), 1.0);
  move_to(sim, grasp_point(sim), 1.0);
  EXPECT_EQ(sim.bowl_position(), bowl0);  // open fingers pass around it
  const double width = sim.bowl_width_at(sim.grasp_height());
  for (int i = 0; i < 6; ++i) sim.step(Action{Vec3::Zero(), 0.0});
  ASSERT_TRUE(sim.holding());
  // The bowl stops the fingers at its width.
  EXPECT_NEAR(sim.physics().gripper.gap(sim.opening()), width, 1e-12);
  const Vec3 up(0, 0, 0.1);
  move_to(sim, sim.ee() + up, 0.0);
  EXPECT_NEAR((sim.bowl_position() - (bowl0 + up)).norm(), 0.0, 1e-12);
  // Over the plate centre, then open: the bowl drops onto the plate.
  const Vec3 plate = sim.layout().plate_position;
  const Vec3 offset = sim.bowl_position() - sim.ee();
  move_to(sim, Vec3(plate.x() - offset.x(), plate.y() - offset.y(), sim.ee().z()), 0.0);
  EXPECT_FALSE(sim.success());  // still held
  for (int i = 0; i < 3 && sim.holding(); ++i) sim.step(Action{Vec3::Zero(), 1.0});
  ASSERT_FALSE(sim.holding());
  EXPECT_TRUE(sim.bowl_on_plate());
  EXPECT_DOUBLE_EQ(sim.bowl_position().z(), sim.layout().plate_top());
  EXPECT_NEAR(dist_xy(sim.bowl_position(), plate), 0.0, 1e-12);
  EXPECT_TRUE(sim.success());
  // The same end state is a failure of task 1 (bowl beside the plate).
  RobotSim other(scene_config(Domain::InDomain, 1), 21);
  EXPECT_FALSE(other.success());
}

TEST(RobotSim, ReleaseAwayFromThePlateDropsTheBowlOnTheTable) {
  RobotSim sim(scene_config(Domain::InDomain, 1), 21);
  move_to(sim, grasp_point(sim) + Vec3(0, 0, 0.06), 1.0);
  move_to(sim, grasp_point(sim), 1.0);
  for (int i = 0; i < 6; ++i) sim.step(Action{Vec3::Zero(), 0.0});
  ASSERT_TRUE(sim.holding());
  const Vec3 goal = sim.goal();
  const Vec3 offset = sim.bowl_position() - sim.ee();
  move_to(sim, sim.ee() + Vec3(0, 0, 0.1), 0.0);
  move_to(sim, Vec3(goal.x() - offset.x(), goal.y() - offset.y(), sim.ee().z()), 0.0);
  for (int i = 0; i < 3; ++i) sim.step(Action{Vec3::Zero(), 1.0});
  ASSERT_FALSE(sim.holding());
  EXPECT_FALSE(sim.bowl_on_plate());
  EXPECT_EQ(sim.bowl_position().z(), 0.0);
  EXPECT_TRUE(sim.success());  // task 1: on the table at the goal
}

TEST(RobotSim, ClosingOffTheBowlsAxisGraspsNothing) {
  RobotSim sim(RobotSceneConfig{}, 21);
  const Vec3 off = grasp_point(sim) + Vec3(1.25 * sim.funnel().pads, 0, 0);
  move_to(sim, off + Vec3(0, 0, 0.06), 1.0);
  move_to(sim, off, 1.0);
  for (int i = 0; i < 12; ++i) sim.step(Action{Vec3::Zero(), 0.0});
  EXPECT_FALSE(sim.holding());
  EXPECT_EQ(sim.opening(), 0.0);  // closed on air
  const Vec3 bowl = sim.bowl_position();
  move_to(sim, sim.ee() + Vec3(0, 0, 0.1), 0.0);
  EXPECT_EQ(sim.bowl_position(), bowl);
}

TEST(RobotSim, RejectsNonFiniteActions) {
  RobotSim sim;
  EXPECT_THROW(sim.step(Action{Vec3(NAN, 0, 0), 1.0}), std::runtime_error);
  EXPECT_THROW(sim.step(Action{Vec3::Zero(), INFINITY}), std::runtime_error);
  EXPECT_EQ(sim.steps(), 0);
}

// ---------------------------------------------------------------- expert, ceiling and floor

TEST(RobotRollout, ExpertThroughTheChunkHarnessSucceedsInDomainAndOutOfDomain) {
  for (Domain d : {Domain::InDomain, Domain::OutOfDomain}) {
    const auto scenes = geolam::evaluation_scenes(d, 24);
    int tasks[2] = {0, 0};
    for (const auto& s : scenes) ++tasks[s.config.task];
    EXPECT_EQ(tasks[0], 12);
    EXPECT_EQ(tasks[1], 12);
    geolam::ExpertChunkPolicy expert(16);
    const auto r = geolam::evaluate(expert, scenes, 5, 200);
    EXPECT_GE(r.success_rate, 0.95) << geolam::to_string(d);
    EXPECT_EQ(r.trials.size(), scenes.size());
    // About 5 simulated seconds per trial; the mean counts only successes.
    EXPECT_GT(r.mean_time, 2.0);
    EXPECT_LT(r.mean_time, 12.0);
    EXPECT_LE(r.ci95.lo, r.success_rate);
    EXPECT_GE(r.ci95.hi, r.success_rate);
    double approach_sum = 0.0;
    for (const auto& t : r.trials) {
      if (t.success) {
        EXPECT_EQ(t.replans, (t.steps + 4) / 5);  // 5-step prefixes, stopped at success
      }
      // The expert always gets the bowl in hand, so it went inside the capture funnel.
      const geolam::CaptureFunnel funnel = RobotSim(t.scene.config, t.scene.seed).funnel();
      EXPECT_TRUE(t.grasped) << geolam::to_string(d) << " seed " << t.scene.seed;
      EXPECT_LE(t.closest_approach, std::max(funnel.pads, funnel.closing))
          << geolam::to_string(d) << " seed " << t.scene.seed;
      approach_sum += t.closest_approach;
    }
    EXPECT_EQ(r.grasps, static_cast<int64_t>(scenes.size()));
    EXPECT_DOUBLE_EQ(r.grasp_rate, 1.0);
    EXPECT_NEAR(r.mean_closest_approach, approach_sum / static_cast<double>(scenes.size()), 1e-15);
  }
}

TEST(RobotRollout, ZeroPolicyNeverSucceeds) {
  for (Domain d : {Domain::InDomain, Domain::OutOfDomain}) {
    geolam::ZeroPolicy zero;
    const auto r = geolam::evaluate(zero, geolam::evaluation_scenes(d, 20), 5, 60);
    EXPECT_EQ(r.successes, 0);
    EXPECT_TRUE(std::isnan(r.mean_time));
    EXPECT_EQ(r.grasps, 0);
    EXPECT_EQ(r.grasp_rate, 0.0);
    double start_sum = 0.0;
    for (const auto& t : r.trials) {
      EXPECT_EQ(t.steps, 60);
      EXPECT_NEAR(t.time, 6.0, 1e-12);
      EXPECT_EQ(t.replans, 12);
      // The gripper closes on the spot: no grasp, and the closest approach is where it started.
      EXPECT_FALSE(t.grasped);
      const RobotSim fresh(t.scene.config, t.scene.seed);
      const double start = dist_xy(fresh.ee(), fresh.bowl_position());
      EXPECT_GT(start, std::max(fresh.funnel().pads, fresh.funnel().closing));  // outside the funnel's reach
      EXPECT_DOUBLE_EQ(t.closest_approach, start);
      start_sum += start;
    }
    EXPECT_NEAR(r.mean_closest_approach, start_sum / 20.0, 1e-12);
  }
}

TEST(RobotRollout, ClosestApproachIsTheMinimumOverTheTrialNotTheEnd) {
  const geolam::RobotScene scene{scene_config(Domain::InDomain, 0), 7};
  const RobotSim fresh(scene.config, scene.seed);
  const double start = dist_xy(fresh.ee(), fresh.bowl_position());
  // Horizontally toward the bowl's axis for k steps of length L, then straight
  // back; the gripper stays open, so nothing is grasped. The path lies between
  // two points of the workspace box, so no clamp shortens it.
  const double L = 0.5 * fresh.physics().max_step;
  const int k = 7;  // not a multiple of the 5-step prefix: the turn falls inside a chunk
  ASSERT_GT(start - k * L, 2 * std::max(fresh.funnel().pads, fresh.funnel().closing))
      << "the scene puts the bowl too close to test this";
  Vec3 toward = fresh.bowl_position() - fresh.ee();
  toward.z() = 0;
  toward *= L / toward.norm();
  std::vector<Action> actions(k, Action{toward, 1.0});
  actions.insert(actions.end(), k, Action{-toward, 1.0});
  geolam::OpenLoopPolicy there_and_back(actions);
  const auto r = geolam::evaluate(there_and_back, {scene}, 5, 2 * k);
  ASSERT_EQ(r.trials.size(), 1u);
  const auto& t = r.trials.front();
  EXPECT_EQ(t.steps, 2 * k);
  EXPECT_FALSE(t.grasped);
  // The turning point, ... (the harness passes the chunk as float rows, so
  // each step's delta is rounded to float: about 1e-9 m per step here)
  EXPECT_NEAR(t.closest_approach, start - k * L, 1e-7);
  RobotSim replay(scene.config, scene.seed);
  for (const Action& a : actions) replay.step(a);
  const double final_distance = dist_xy(replay.ee(), replay.bowl_position());
  EXPECT_NEAR(final_distance, start, 1e-9);
  EXPECT_LT(t.closest_approach, final_distance - 0.5 * k * L);  // ... well short of where it ended
  EXPECT_DOUBLE_EQ(r.mean_closest_approach, t.closest_approach);

  // Straight away from the bowl: the closest it came is where it started (the
  // start state counts, before any step).
  geolam::OpenLoopPolicy away(std::vector<Action>(k, Action{-toward, 1.0}));
  const auto a = geolam::evaluate(away, {scene}, 5, k).trials.front();
  EXPECT_FALSE(a.grasped);
  EXPECT_DOUBLE_EQ(a.closest_approach, start);
}

TEST(RobotRollout, BlindReplayOfAnotherScenesDemoMostlyFails) {
  const auto scenes = geolam::evaluation_scenes(Domain::InDomain, 20);
  int successes = 0;
  for (std::size_t i = 0; i < scenes.size(); ++i) {
    // The demonstration of the next scene, posed with this scene's task.
    RobotEpisodeConfig c;
    c.scene = scenes[(i + 1) % scenes.size()].config;
    c.scene.task = scenes[i].config.task;
    const auto demo = geolam::run_expert_episode(c, scenes[(i + 1) % scenes.size()].seed);
    ASSERT_TRUE(demo.success);
    geolam::OpenLoopPolicy replay(demo.actions);
    successes += static_cast<int>(geolam::evaluate(replay, {scenes[i]}, 5, 200).successes);
  }
  EXPECT_LE(successes, 2);
}

TEST(RobotRollout, TheTaskDecidesWhatSuccessIs) {
  for (uint64_t seed : {4u, 9u}) {
    RobotEpisodeConfig c;
    c.scene.task = 0;
    const auto onto = geolam::run_expert_episode(c, seed);
    ASSERT_TRUE(onto.success);
    geolam::RobotScene beside{scene_config(Domain::InDomain, 1), seed};
    geolam::OpenLoopPolicy replay(onto.actions);
    EXPECT_EQ(geolam::evaluate(replay, {beside}, 5, 200).successes, 0);  // the same layout, the other task
    geolam::RobotScene same{scene_config(Domain::InDomain, 0), seed};
    EXPECT_EQ(geolam::evaluate(replay, {same}, 5, 200).successes, 1);   // the open-loop replay is exact
  }
}

TEST(RobotRollout, PoliciesSeeRenderedFramesAndChunksAreChecked) {
  struct Looking : geolam::Policy {
    std::vector<strata::Tensor<uint8_t>> frames;
    std::string name() const override { return "looking"; }
    strata::Tensor<float> act(const geolam::Observation& obs) override {
      frames.push_back(obs.rgb);
      EXPECT_FLOAT_EQ(obs.proprio.data()[3], static_cast<float>(obs.privileged->opening()));
      return expert.act(obs);
    }
    geolam::ExpertChunkPolicy expert{8};
  } looking;
  geolam::FrameOptions fo;
  fo.width = fo.height = 32;
  geolam::evaluate(looking, {geolam::RobotScene{RobotSceneConfig{}, 2}}, 5, 10, fo);
  ASSERT_EQ(looking.frames.size(), 2u);
  ASSERT_TRUE(looking.frames[0].defined());
  EXPECT_EQ(looking.frames[0].shape(), strata::Shape({32, 32, 3}));
  // The gripper moved between the two replans, so the pictures differ.
  int differ = 0;
  for (int64_t i = 0; i < looking.frames[0].numel(); ++i)
    differ += looking.frames[0].data()[i] != looking.frames[1].data()[i];
  EXPECT_GT(differ, 0);

  struct Wrong : geolam::Policy {
    std::string name() const override { return "wrong"; }
    bool wants_frames() const override { return false; }
    strata::Tensor<float> act(const geolam::Observation&) override { return strata::Tensor<float>(strata::Shape{3, 5}); }
  } wrong;
  try {
    geolam::evaluate(wrong, {geolam::RobotScene{}}, 5, 10);
    FAIL() << "expected a shape error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("[H, 4], got [3,5]"), std::string::npos) << e.what();
  }
}

// ---------------------------------------------------------------- episodes and labels

TEST(RobotEpisode, PhasesRunThroughTheScriptInOrder) {
  for (uint64_t seed = 0; seed < 6; ++seed) {
    RobotEpisodeConfig c;
    c.scene.task = static_cast<int>(seed % 2);
    const auto ep = geolam::run_expert_episode(c, seed);
    ASSERT_TRUE(ep.success);
    ASSERT_EQ(ep.phases.size(), ep.states.size());
    ASSERT_EQ(ep.actions.size(), ep.states.size());
    std::set<RobotPhase> seen(ep.phases.begin(), ep.phases.end());
    EXPECT_EQ(seen.size(), static_cast<std::size_t>(geolam::kRobotPhases));
    for (std::size_t t = 1; t < ep.phases.size(); ++t) EXPECT_GE(ep.phases[t], ep.phases[t - 1]) << "step " << t;
    EXPECT_EQ(ep.phases.back(), RobotPhase::Idle);
    // c.idle_steps idle frames close the episode.
    int idle = 0;
    for (RobotPhase m : ep.phases) idle += m == RobotPhase::Idle;
    EXPECT_EQ(idle, c.idle_steps);
  }
}

TEST(RobotEpisode, IntervalLabelIsTheSumOfAppliedDeltas) {
  RobotEpisodeConfig c;
  const auto ep = geolam::run_expert_episode(c, 7);
  ASSERT_GT(ep.frames(), 30);
  for (int64_t t : {0, 5, 17}) {
    for (int64_t k : {1, 4, 12}) {
      const auto l = geolam::robot_interval_label(ep, t, k);
      Vec3 sum = Vec3::Zero();
      for (int64_t s = t; s < t + k; ++s) sum += ep.applied[static_cast<std::size_t>(s)];
      EXPECT_EQ(l.displacement, sum);
      const auto& q = ep.proprio;
      const Vec3 moved = q[static_cast<std::size_t>(t + k)].head<3>() - q[static_cast<std::size_t>(t)].head<3>();
      EXPECT_NEAR((l.displacement - moved).norm(), 0.0, 1e-12);
      EXPECT_DOUBLE_EQ(l.gripper_change, q[static_cast<std::size_t>(t + k)][3] - q[static_cast<std::size_t>(t)][3]);
    }
  }
  // An interval inside one phase takes that phase; a mixed one the majority.
  const RobotPhase reach_then_grasp[] = {RobotPhase::Reach, RobotPhase::Grasp, RobotPhase::Grasp};
  EXPECT_EQ(geolam::interval_motion(reach_then_grasp, 3), RobotPhase::Grasp);
  EXPECT_EQ(geolam::interval_motion(reach_then_grasp, 2), RobotPhase::Reach);  // a tie goes to the first
  EXPECT_EQ(geolam::robot_interval_label(ep, 0, 3).motion, RobotPhase::Reach);
  EXPECT_EQ(geolam::robot_interval_label(ep, ep.frames() - 4, 3).motion, RobotPhase::Idle);
  EXPECT_THROW(geolam::robot_interval_label(ep, ep.frames() - 3, 3), std::runtime_error);
  EXPECT_THROW(geolam::robot_interval_label(ep, 0, 0), std::runtime_error);
}

TEST(RobotEpisode, IsAFunctionOfConfigAndSeed) {
  RobotEpisodeConfig c;
  c.scene.domain = Domain::OutOfDomain;
  const auto a = geolam::run_expert_episode(c, 99);
  const auto b = geolam::run_expert_episode(c, 99);
  const auto other = geolam::run_expert_episode(c, 100);
  ASSERT_EQ(a.frames(), b.frames());
  for (std::size_t t = 0; t < a.actions.size(); ++t) {
    EXPECT_EQ(a.actions[t].delta, b.actions[t].delta);
    EXPECT_EQ(a.actions[t].gripper, b.actions[t].gripper);
    EXPECT_EQ(a.proprio[t], b.proprio[t]);
    ASSERT_EQ(a.states[t].bodies.size(), b.states[t].bodies.size());
    for (std::size_t i = 0; i < a.states[t].bodies.size(); ++i)
      EXPECT_EQ(a.states[t].bodies[i].pose.t, b.states[t].bodies[i].pose.t);
  }
  EXPECT_NE(a.actions[0].delta, other.actions[0].delta);
  // The recorded states show the simulator's bowl and gripper.
  RobotSim sim(c.scene, 99);
  for (std::size_t t = 0; t < 20; ++t) {
    const auto s = sim.state();
    EXPECT_EQ(s.bodies[static_cast<std::size_t>(sim.layout().bowl_index)].pose.t,
              a.states[t].bodies[static_cast<std::size_t>(sim.layout().bowl_index)].pose.t);
    EXPECT_DOUBLE_EQ(s.time, a.states[t].time);
    sim.step(a.actions[t]);
  }
}

TEST(RobotEpisode, DemonstrationsOfOneLayoutVaryWithTheExpertsNoise) {
  RobotEpisodeConfig c;
  RobotSim a(c.scene, 5), b(c.scene, 5);
  const auto oa = geolam::expert_options_for(1, c.expert), ob = geolam::expert_options_for(2, c.expert);
  EXPECT_NE(oa.speed, ob.speed);
  const Action first_a = geolam::expert_action(a, oa), first_b = geolam::expert_action(b, ob);
  EXPECT_NE(first_a.delta, first_b.delta);
  EXPECT_NEAR((first_a.delta - first_b.delta).norm(), 0.0, 0.02);  // same direction up to the noise
}

// ---------------------------------------------------------------- Wilson, JSON

TEST(Wilson, MatchesKnownIntervals) {
  const auto a = geolam::wilson_interval(19, 20);
  EXPECT_NEAR(a.lo, 0.7639, 1e-4);
  EXPECT_NEAR(a.hi, 0.9911, 1e-4);
  const auto zero = geolam::wilson_interval(0, 20);
  EXPECT_EQ(zero.lo, 0.0);
  EXPECT_NEAR(zero.hi, 0.1611, 1e-4);
  const auto all = geolam::wilson_interval(20, 20);
  EXPECT_NEAR(all.lo, 0.8389, 1e-4);
  EXPECT_EQ(all.hi, 1.0);
  EXPECT_THROW(geolam::wilson_interval(3, 2), std::runtime_error);
}

TEST(RobotConfig, JsonRoundTripsAndRejectsTypos) {
  RobotEpisodeConfig c;
  c.scene.domain = Domain::OutOfDomain;
  c.scene.ood_shift = geolam::OodShift::Background;
  c.scene.task = 1;
  c.scene.physics.max_step = 0.025;
  c.scene.physics.variant = geolam::TaskVariant::Strict;
  c.max_steps = 123;
  c.expert.noise = 0.0;
  const nlohmann::json j = c;
  const auto back = j.get<RobotEpisodeConfig>();
  EXPECT_EQ(nlohmann::json(back), j);
  EXPECT_EQ(back.scene.physics.max_step, 0.025);
  EXPECT_EQ(back.scene.ood_shift, geolam::OodShift::Background);
  EXPECT_EQ(back.scene.physics.variant, geolam::TaskVariant::Strict);
  // A partial config edits the defaults.
  const auto partial = nlohmann::json::parse(R"({"scene": {"task": 1}})").get<RobotEpisodeConfig>();
  EXPECT_EQ(partial.scene.task, 1);
  EXPECT_EQ(partial.max_steps, RobotEpisodeConfig{}.max_steps);
  for (const char* bad : {R"({"scene": {"tsak": 1}})", R"({"scene": {"task": 2}})", R"({"scene": {"domain": "lab"}})",
                          R"({"max_steps": "many"})", R"({"scene": {"physics": {"workspace_lo": [0, 0]}}})",
                          R"({"scene": {"physics": {"task_variant": "easy"}}})",
                          R"({"expert": {"align_fraction": 0.9, "descend_fraction": 0.5}})"}) {
    EXPECT_ANY_THROW(nlohmann::json::parse(bad).get<RobotEpisodeConfig>()) << bad;
  }
}

}  // namespace

// A failed trial is filed under the phase it stopped in: a replay of the
// expert's demonstration cut after the lift holds the bowl but never brings
// it over the goal (carry); cut at the release it got there and never let go
// (place); the zero policy never reaches the funnel (reach); the expert itself
// fails nowhere.
TEST(RobotRollout, FailuresAreFiledUnderThePhaseTheyStoppedIn) {
  RobotEpisodeConfig c;
  c.scene.task = 0;
  const uint64_t seed = 21;
  const geolam::RobotEpisode demo = geolam::run_expert_episode(c, seed);
  ASSERT_TRUE(demo.success);
  auto first = [&](RobotPhase p) {
    for (std::size_t t = 0; t < demo.phases.size(); ++t)
      if (demo.phases[t] == p) return t;
    return demo.phases.size();
  };
  const std::size_t carry = first(RobotPhase::Carry), release = first(RobotPhase::Release);
  ASSERT_LT(carry, release);
  ASSERT_LT(release, demo.actions.size());
  const std::vector<geolam::RobotScene> scene{{c.scene, seed}};
  auto failures_of = [&](std::size_t cut) {
    std::vector<Action> actions(demo.actions.begin(), demo.actions.begin() + static_cast<std::ptrdiff_t>(cut));
    actions.resize(demo.actions.size() + 40, Action{Vec3::Zero(), 0.0});  // then hold still, closed
    geolam::OpenLoopPolicy replay(actions);
    return geolam::evaluate(replay, scene, 5, static_cast<int64_t>(actions.size()));
  };
  const geolam::EvalResult lifted = failures_of(carry);
  ASSERT_EQ(lifted.successes, 0);
  EXPECT_TRUE(lifted.trials[0].reached);
  EXPECT_TRUE(lifted.trials[0].grasped);
  EXPECT_FALSE(lifted.trials[0].carried);
  EXPECT_EQ(lifted.trials[0].failed_in(), geolam::FailurePhase::Carry);
  EXPECT_EQ(lifted.failures[static_cast<std::size_t>(geolam::FailurePhase::Carry)], 1);

  const geolam::EvalResult over_goal = failures_of(release);
  ASSERT_EQ(over_goal.successes, 0);
  EXPECT_TRUE(over_goal.trials[0].carried);
  EXPECT_EQ(over_goal.trials[0].failed_in(), geolam::FailurePhase::Place);
  EXPECT_EQ(over_goal.failures[static_cast<std::size_t>(geolam::FailurePhase::Place)], 1);

  const auto scenes = geolam::evaluation_scenes(Domain::InDomain, 10);
  geolam::ZeroPolicy zero;
  const geolam::EvalResult none = geolam::evaluate(zero, scenes, 5, 60);
  EXPECT_EQ(none.failures[static_cast<std::size_t>(geolam::FailurePhase::Reach)], 10);
  EXPECT_EQ(none.failures[static_cast<std::size_t>(geolam::FailurePhase::Grasp)], 0);
  geolam::ExpertChunkPolicy expert;
  const geolam::EvalResult all = geolam::evaluate(expert, scenes);
  EXPECT_EQ(all.successes, 10);
  for (int64_t f : all.failures) EXPECT_EQ(f, 0);
  EXPECT_STREQ(geolam::to_string(geolam::FailurePhase::Grasp), "grasp");
}
