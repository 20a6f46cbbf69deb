#pragma once
// Robot demonstrations: a scripted expert for the pick-and-place task of
// robot_sim.hpp, recorded episodes, and the per-interval labels the probes
// read (end-effector displacement, gripper change, motion class).
//
// The expert is a pure function of the simulator's state (and of a noise
// stream indexed by the step count), so it can be run step by step, planned
// ahead on a copy of the simulator (rollout.hpp's chunk policy), and replayed
// exactly. Its phase at each step is the motion class recorded with the step:
//   reach    open, move above the bowl, then down to the grasp height
//   grasp    close on the bowl's wall
//   lift     straight up to the carry height
//   carry    across to above the goal
//   place    down until the bowl is just above its support
//   release  open (until fully open)
//   idle     no motion
// Small seeded perturbations of every move (and a per-episode speed) make
// demonstrations differ; the closed loop corrects them.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/generator.hpp>

#include "capture_funnel.hpp"
#include "config_json.hpp"
#include "robot_scene.hpp"
#include "robot_sim.hpp"
#include "scene.hpp"

namespace geolam {

enum class RobotPhase : int { Reach = 0, Grasp, Lift, Carry, Place, Release, Idle };
inline constexpr int kRobotPhases = 7;
const char* to_string(RobotPhase m);

struct ExpertOptions {
  double speed = 0.02;          // metres per step when far from a waypoint
  double noise = 0.15;          // per-step perturbation std, relative to the step taken
  double hover = 0.06;          // pre-grasp height above the grasp point
  double carry_height = 0.15;   // end-effector height while carrying
  double place_clearance = 0.004;  // bowl base above its support at release
  // The grasp gates, as fractions of the capture funnel (capture_funnel.hpp)
  // so that the demonstrations' decisions are as coarse as the task allows:
  // descend from the hover point once within align_fraction of the funnel's
  // edge, keep descending while within descend_fraction (wider, so a perturbed
  // step does not send the expert back up), and close once the end effector
  // is within height_fraction of the room between the grasp height and the
  // top of the funnel's height window.
  double align_fraction = 0.4;
  double descend_fraction = 0.8;
  double height_fraction = 0.4;
  uint64_t noise_seed = 0;      // Philox key of the perturbation stream
};

struct ExpertDecision {
  Action action;
  RobotPhase phase = RobotPhase::Idle;
};

// The expert's next command and the phase it belongs to.
ExpertDecision expert_decide(const RobotSim& sim, const ExpertOptions& options = {});
// The same, aiming for the bowl at `bowl` (its base centre) rather than where
// the simulator has it: the expert driven by an estimate (a perception
// ceiling, or an error of a chosen size). Once the bowl is held its position
// follows from the gripper's, so the estimate is no longer read.
ExpertDecision expert_decide(const RobotSim& sim, const ExpertOptions& options, const Vec3& bowl);
inline Action expert_action(const RobotSim& sim, const ExpertOptions& options = {}) {
  return expert_decide(sim, options).action;
}
// The options a demonstration with this seed uses: its own noise stream and a
// speed drawn in [speed·(1 − speed_jitter), speed].
ExpertOptions expert_options_for(uint64_t seed, const ExpertOptions& base = {}, double speed_jitter = 0.15);

struct RobotEpisodeConfig {
  RobotSceneConfig scene;
  int64_t max_steps = 300;   // the recording stops here even if the expert has not finished
  int64_t idle_steps = 5;    // idle steps kept after the task is done
  ExpertOptions expert;      // noise_seed is replaced by one derived from the episode seed
  double speed_jitter = 0.15;
};

// One demonstration. Frame t is states[t]; actions[t] leads from frame t to
// t+1 (the state after the last action is not recorded).
struct RobotEpisode {
  RobotEpisodeConfig config;
  uint64_t seed = 0;
  RobotLayout layout;
  std::vector<SceneState> states;
  std::vector<Action> actions;      // as commanded
  std::vector<Vec3> applied;        // end-effector delta the simulator applied (after clamping)
  std::vector<Proprio> proprio;     // at frame t
  std::vector<RobotPhase> phases;  // the expert's phase at step t
  bool success = false;
  double success_time = std::numeric_limits<double>::quiet_NaN();  // simulated seconds

  int64_t frames() const { return static_cast<int64_t>(states.size()); }
  int task() const { return config.scene.task; }
};

RobotEpisode run_expert_episode(const RobotEpisodeConfig& config, uint64_t seed);

// What happened between frames t and t+k (0 <= t, k >= 1, t + k < frames):
// displacement = sum of the applied end-effector deltas of steps t..t+k−1
// (= proprio[t+k] − proprio[t]), the change of the gripper opening, and the
// interval's motion class: the most frequent phase among those steps (a tie
// goes to the phase that comes first in the interval).
struct RobotIntervalLabel {
  Vec3 displacement = Vec3::Zero();
  double gripper_change = 0.0;
  RobotPhase motion = RobotPhase::Idle;
};
RobotIntervalLabel robot_interval_label(const RobotEpisode& episode, int64_t t, int64_t k);
// The majority rule above over any phase sequence (the episode-file version uses it too).
RobotPhase interval_motion(const RobotPhase* phases, int64_t k);

void to_json(nlohmann::json& j, const ExpertOptions& o);
void from_json(const nlohmann::json& j, ExpertOptions& o);
void to_json(nlohmann::json& j, const RobotEpisodeConfig& c);
void from_json(const nlohmann::json& j, RobotEpisodeConfig& c);

// ---------------------------------------------------------------- inline definitions

inline const char* to_string(RobotPhase m) {
  switch (m) {
    case RobotPhase::Reach: return "reach";
    case RobotPhase::Grasp: return "grasp";
    case RobotPhase::Lift: return "lift";
    case RobotPhase::Carry: return "carry";
    case RobotPhase::Place: return "place";
    case RobotPhase::Release: return "release";
    case RobotPhase::Idle: return "idle";
  }
  return "?";
}

inline ExpertOptions expert_options_for(uint64_t seed, const ExpertOptions& base, double speed_jitter) {
  ExpertOptions o = base;
  o.noise_seed = mix_seed(seed, 2);
  const double u = strata::Generator(mix_seed(seed, 3)).uniform_at(0, 0);
  o.speed = base.speed * (1.0 - speed_jitter * u);
  return o;
}

namespace robot_detail {

// Which part of a move gets the step length first. A phase that ends when
// one coordinate reaches its target corrects that coordinate first, so a
// perturbed step does not undo its exit condition (carry holds its height,
// place stays over the goal).
enum class Priority { None, Vertical, Horizontal };

// A move toward waypoint w at most `speed` long, perturbed by noise whose
// size shrinks with the move (so the expert still converges on w).
inline Vec3 move_toward(const RobotSim& sim, const ExpertOptions& o, const Vec3& w, Priority p = Priority::None) {
  const Vec3 e = w - sim.ee();
  Vec3 d = e;
  auto clip = [](Vec3 v, double len) { return v.norm() > len ? Vec3(v * (len / v.norm())) : v; };
  if (p == Priority::None) {
    d = clip(e, o.speed);
  } else {
    const Vec3 first = p == Priority::Vertical ? Vec3(0, 0, e.z()) : Vec3(e.x(), e.y(), 0);
    const Vec3 a = clip(first, o.speed);
    const double rest = std::sqrt(std::max(0.0, o.speed * o.speed - a.squaredNorm()));
    d = a + clip(e - first, rest);
  }
  if (o.noise > 0) {
    const strata::Generator g(o.noise_seed);
    const auto base = static_cast<uint64_t>(sim.steps()) * 3;
    const Vec3 n(g.normal_at(base, 0), g.normal_at(base, 1), g.normal_at(base, 2));
    d += o.noise * d.norm() * n;
  }
  return d;
}

inline ExpertDecision decision(const Vec3& delta, double gripper, RobotPhase phase) {
  return {Action{delta, gripper}, phase};
}

}  // namespace robot_detail

inline ExpertDecision expert_decide(const RobotSim& sim, const ExpertOptions& o) {
  return expert_decide(sim, o, sim.bowl_position());
}

inline ExpertDecision expert_decide(const RobotSim& sim, const ExpertOptions& o, const Vec3& bowl_estimate) {
  using robot_detail::decision;
  using robot_detail::dist_xy;
  using robot_detail::move_toward;
  using robot_detail::Priority;
  const Vec3 ee = sim.ee();
  const Vec3 bowl = sim.holding() ? sim.bowl_position() : bowl_estimate;
  const double g = sim.grasp_height();
  const auto& gripper = sim.physics().gripper;

  if (sim.holding()) {
    const Vec3 offset = bowl - ee;
    const Vec3 goal = sim.goal();
    const Vec3 over_goal(goal.x() - offset.x(), goal.y() - offset.y(), o.carry_height);
    const Vec3 place(over_goal.x(), over_goal.y(), goal.z() + o.place_clearance - offset.z());
    const double to_goal = dist_xy(bowl, goal);
    // Place starts over the goal and keeps going once below the carry height.
    const bool placing = to_goal < 0.005 || (to_goal < 0.02 && ee.z() < o.carry_height - 0.005);
    if (placing) {
      if ((ee - place).norm() < 0.003) return decision(Vec3::Zero(), 1.0, RobotPhase::Release);
      return decision(move_toward(sim, o, place, Priority::Horizontal), 0.0, RobotPhase::Place);
    }
    // Straight up until nearly at the carry height; carry climbs the rest first.
    if (ee.z() < o.carry_height - 0.02)
      return decision(move_toward(sim, o, Vec3(ee.x(), ee.y(), o.carry_height)), 0.0, RobotPhase::Lift);
    return decision(move_toward(sim, o, over_goal, Priority::Vertical), 0.0, RobotPhase::Carry);
  }

  if (sim.success()) {
    if (sim.opening() < 0.99) return decision(Vec3::Zero(), 1.0, RobotPhase::Release);
    return decision(Vec3::Zero(), 1.0, RobotPhase::Idle);
  }

  // Not holding and not done: (re)grasp the bowl where it is.
  const Vec3 grasp(bowl.x(), bowl.y(), bowl.z() + g);
  const Vec3 pre = grasp + Vec3(0, 0, o.hover);
  const double w = sim.bowl_width_at(g);
  const double gap = gripper.gap(sim.opening());
  const CaptureFunnel funnel = sim.funnel();
  const double off_axis = funnel.offset(ee, bowl);
  const bool below_pre = ee.z() <= pre.z() + 0.005;
  const bool aligned = off_axis < (ee.z() < pre.z() - 0.005 ? o.descend_fraction : o.align_fraction);
  const double height_gate = o.height_fraction * (funnel.z_hi - g);
  if (aligned && std::abs(ee.z() - grasp.z()) < height_gate) {
    if (gap >= w - sim.physics().contact_slack) return decision(move_toward(sim, o, grasp), 0.0, RobotPhase::Grasp);
    return decision(Vec3::Zero(), 1.0, RobotPhase::Reach);  // a missed grasp: open again
  }
  if (aligned && below_pre) {
    if (gap < w + 0.01) return decision(Vec3::Zero(), 1.0, RobotPhase::Reach);  // wait until open
    return decision(move_toward(sim, o, grasp), 1.0, RobotPhase::Reach);
  }
  return decision(move_toward(sim, o, pre), 1.0, RobotPhase::Reach);
}

inline RobotEpisode run_expert_episode(const RobotEpisodeConfig& config, uint64_t seed) {
  if (config.max_steps < 2) throw std::runtime_error("run_expert_episode: max_steps must be at least 2");
  if (config.idle_steps < 0) throw std::runtime_error("run_expert_episode: idle_steps must be >= 0");
  RobotEpisode ep;
  ep.config = config;
  ep.seed = seed;
  RobotSim sim(config.scene, seed);
  ep.layout = sim.layout();
  const ExpertOptions o = expert_options_for(seed, config.expert, config.speed_jitter);
  int64_t idle = 0;
  for (int64_t t = 0; t < config.max_steps; ++t) {
    const ExpertDecision e = expert_decide(sim, o);
    if (e.phase == RobotPhase::Idle && ++idle > config.idle_steps) break;
    ep.states.push_back(sim.state());
    ep.proprio.push_back(sim.proprio());
    ep.actions.push_back(e.action);
    ep.phases.push_back(e.phase);
    ep.applied.push_back(sim.step(e.action));
    if (!ep.success && sim.success()) {
      ep.success = true;
      ep.success_time = sim.time();
    }
  }
  return ep;
}

inline RobotPhase interval_motion(const RobotPhase* phases, int64_t k) {
  int count[kRobotPhases] = {};
  for (int64_t s = 0; s < k; ++s) ++count[static_cast<int>(phases[s])];
  RobotPhase best = phases[0];
  for (int64_t s = 0; s < k; ++s)
    if (count[static_cast<int>(phases[s])] > count[static_cast<int>(best)]) best = phases[s];
  return best;
}

inline RobotIntervalLabel robot_interval_label(const RobotEpisode& episode, int64_t t, int64_t k) {
  const int64_t T = episode.frames();
  if (t < 0 || k < 1 || t + k >= T)
    throw std::runtime_error("robot_interval_label: need 0 <= t, k >= 1 and t + k < " + std::to_string(T) +
                             " frames, got t = " + std::to_string(t) + ", k = " + std::to_string(k));
  RobotIntervalLabel l;
  for (int64_t s = t; s < t + k; ++s) l.displacement += episode.applied[static_cast<std::size_t>(s)];
  const auto& q = episode.proprio;
  l.gripper_change = q[static_cast<std::size_t>(t + k)][3] - q[static_cast<std::size_t>(t)][3];
  l.motion = interval_motion(episode.phases.data() + t, k);
  return l;
}

inline void to_json(nlohmann::json& j, const ExpertOptions& o) {
  j = nlohmann::json{{"speed", o.speed},
                     {"noise", o.noise},
                     {"hover", o.hover},
                     {"carry_height", o.carry_height},
                     {"place_clearance", o.place_clearance},
                     {"align_fraction", o.align_fraction},
                     {"descend_fraction", o.descend_fraction},
                     {"height_fraction", o.height_fraction}};
}

inline void from_json(const nlohmann::json& j, ExpertOptions& o) {
  using config_json::read;
  const char* w = "expert options";
  o = ExpertOptions{};
  config_json::check_keys(j, nlohmann::json(o), w);
  read(j, "speed", o.speed, w);
  read(j, "noise", o.noise, w);
  read(j, "hover", o.hover, w);
  read(j, "carry_height", o.carry_height, w);
  read(j, "place_clearance", o.place_clearance, w);
  read(j, "align_fraction", o.align_fraction, w);
  read(j, "descend_fraction", o.descend_fraction, w);
  read(j, "height_fraction", o.height_fraction, w);
  if (!(o.speed > 0) || !(o.noise >= 0))
    throw std::invalid_argument("expert options: speed must be > 0 and noise >= 0");
  if (!(o.align_fraction > 0 && o.align_fraction <= o.descend_fraction && o.descend_fraction < 1) ||
      !(o.height_fraction > 0 && o.height_fraction < 1))
    throw std::invalid_argument(
        "expert options: need 0 < align_fraction <= descend_fraction < 1 and 0 < height_fraction < 1");
}

inline void to_json(nlohmann::json& j, const RobotEpisodeConfig& c) {
  j = nlohmann::json{{"scene", c.scene},
                     {"max_steps", c.max_steps},
                     {"idle_steps", c.idle_steps},
                     {"expert", c.expert},
                     {"speed_jitter", c.speed_jitter}};
}

inline void from_json(const nlohmann::json& j, RobotEpisodeConfig& c) {
  using config_json::read;
  const char* w = "robot episode config";
  c = RobotEpisodeConfig{};
  config_json::check_keys(j, nlohmann::json(c), w);
  if (j.contains("scene")) c.scene = j.at("scene").get<RobotSceneConfig>();
  read(j, "max_steps", c.max_steps, w);
  read(j, "idle_steps", c.idle_steps, w);
  if (j.contains("expert")) c.expert = j.at("expert").get<ExpertOptions>();
  read(j, "speed_jitter", c.speed_jitter, w);
  if (c.max_steps < 2 || c.idle_steps < 0 || !(c.speed_jitter >= 0 && c.speed_jitter < 1))
    throw std::invalid_argument("robot episode config: need max_steps >= 2, idle_steps >= 0, 0 <= speed_jitter < 1");
}

}  // namespace geolam
