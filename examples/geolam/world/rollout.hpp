#pragma once
// Closed-loop evaluation of action-chunk policies in the robot simulator, as
// the paper evaluates its world-action model: at each replanning point the
// policy sees the current frame, proprioception and task, returns an H-step
// chunk, and the harness executes its first `execute_prefix` steps before
// asking again. A trial ends when the task succeeds (its time is the simulated
// time at that step) or after max_steps.
//
// Besides success, each trial records whether the bowl was ever grasped and
// how close (horizontally) the end effector came to the bowl's axis before
// that: the success rate is binary and reads 0 % for every policy that never
// completes the task, while the closest approach is a graded signal that
// still orders such policies down to (and below) the grasp tolerance.
//
// Reference policies bracket a learned one:
//   ExpertChunkPolicy  the ceiling: the scripted expert, planned H steps ahead
//                      on a copy of the simulator (privileged state); given a
//                      bowl error sigma, it aims for the bowl displaced by a
//                      fixed Gaussian error per horizontal axis, drawn per
//                      scene: the tolerance curve of a policy that perceives
//                      the bowl that well and controls perfectly;
//   ZeroPolicy         the floor: all-zero actions;
//   OpenLoopPolicy     a fixed action sequence (a blind replay of a demo).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/core/generator.hpp>
#include <strata/ops/tensor_ops.hpp>

#include "frame_size.hpp"
#include "render.hpp"
#include "robot.hpp"
#include "robot_scene.hpp"
#include "robot_sim.hpp"
#include "wilson.hpp"

namespace geolam {

struct Observation {
  strata::Tensor<uint8_t> rgb;     // [H, W, 3]; undefined when the policy does not want frames
  strata::Tensor<float> proprio;   // [4]: end-effector xyz (world), gripper opening
  int task = 0;
  int64_t step = 0;                // control steps since the trial began
  double time = 0.0;               // simulated seconds
  const RobotSim* privileged = nullptr;  // the simulator itself: for scripted policies only
};

class Policy {
 public:
  virtual ~Policy() = default;
  virtual std::string name() const = 0;
  virtual void reset() {}  // a trial begins
  // observation -> action chunk [H, 4] (rows as in actions: dx, dy, dz, gripper), H >= 1
  virtual strata::Tensor<float> act(const Observation& observation) = 0;
  // False lets the harness skip rendering (the reference policies never look).
  virtual bool wants_frames() const { return true; }
};

// One evaluation scene: a config (domain, task) and the seed of its layout.
struct RobotScene {
  RobotSceneConfig config;
  uint64_t seed = 0;
};

// The fixed scene lists of the closed-loop evaluation, n per domain (the paper
// runs 20 ID and 20 OOD trials). Tasks alternate; OOD scenes alternate a novel
// bowl and a novel table with distractors, in pairs so each meets both tasks.
// At most kMaxEvaluationScenes per domain, so every training layout can be
// checked against all of them (check_not_evaluation_scene).
std::vector<RobotScene> evaluation_scenes(Domain domain, int n = 20, const RobotPhysics& physics = {});
inline constexpr int kMaxEvaluationScenes = 1000;

// Throws when `seed` is the layout seed of an evaluation scene (any domain,
// any n up to kMaxEvaluationScenes): a layout that training or a probe's
// fitting set uses must not be one the evaluation meets. A layout is a
// function of its seed, so distinct seeds are distinct layouts.
void check_not_evaluation_scene(uint64_t seed, const std::string& what);

struct FrameOptions {
  int width = kFrameSize, height = kFrameSize;
  RenderOptions render;
};

// Where a failed trial stopped making progress, in the task's order: it never
// had the end effector inside the capture funnel (reach), was there but never
// held the bowl (grasp), held it but never brought it over the goal (carry),
// or got it there and did not set it down and let go (place).
enum class FailurePhase : int { Reach = 0, Grasp, Carry, Place };
inline constexpr int kFailurePhases = 4;
inline const char* to_string(FailurePhase p) {
  switch (p) {
    case FailurePhase::Reach: return "reach";
    case FailurePhase::Grasp: return "grasp";
    case FailurePhase::Carry: return "carry";
    case FailurePhase::Place: return "place";
  }
  return "?";
}

struct TrialResult {
  RobotScene scene;
  bool success = false;
  double time = 0.0;   // simulated seconds at success (or when the trial stopped)
  int64_t steps = 0;
  int64_t replans = 0;
  // The simulator held the bowl after some step (RobotSim::holding()).
  bool grasped = false;
  // Metres: the least horizontal distance from the end effector to the bowl's
  // axis, over the start state and every step until the grasp (the grasping
  // step included: its pose passed the capture funnel's test, so a grasp
  // implies closest_approach <= the funnel's wider radius); after a grasp the
  // bowl moves with the gripper and the distance says nothing.
  double closest_approach = std::numeric_limits<double>::quiet_NaN();
  // The end effector was inside the capture funnel (RobotSim::funnel()) at
  // some step before the grasp; a grasp implies it.
  bool reached = false;
  // While held, the bowl came within place_tolerance of the goal horizontally.
  bool carried = false;

  // The phase a failed trial failed in (meaningless for a success).
  FailurePhase failed_in() const {
    if (!reached) return FailurePhase::Reach;
    if (!grasped) return FailurePhase::Grasp;
    if (!carried) return FailurePhase::Carry;
    return FailurePhase::Place;
  }
};

struct EvalResult {
  std::vector<TrialResult> trials;
  int64_t successes = 0;
  double success_rate = 0.0;
  Interval ci95;  // Wilson
  double mean_time = std::numeric_limits<double>::quiet_NaN();  // over successful trials
  // Graded signals for policies that never succeed: how often they got the
  // bowl in hand, and how close they came to its axis (metres, over all
  // trials; NaN without trials). The capture funnel's radii are 2.4 cm along
  // the pads and about 3 cm along the closing axis (1.2 cm in the strict
  // variant), so a mean well above them says the gripper never got near, one
  // close to them that it homed in but missed.
  int64_t grasps = 0;
  double grasp_rate = 0.0;
  double mean_closest_approach = std::numeric_limits<double>::quiet_NaN();
  // Failed trials by the phase they failed in (FailurePhase order): where a
  // policy short of the ceiling loses its trials.
  std::array<int64_t, kFailurePhases> failures{};
};

EvalResult evaluate(Policy& policy, const std::vector<RobotScene>& scenes, int64_t execute_prefix = 5,
                    int64_t max_steps = 200, const FrameOptions& frames = {});

// ---- reference policies

class ExpertChunkPolicy : public Policy {
 public:
  explicit ExpertChunkPolicy(int64_t horizon = 16, ExpertOptions base = {}, double bowl_sigma = 0.0)
      : horizon_(horizon), base_(base), bowl_sigma_(bowl_sigma) {
    if (horizon < 1) throw std::runtime_error("ExpertChunkPolicy: horizon must be >= 1");
    if (!(bowl_sigma >= 0)) throw std::runtime_error("ExpertChunkPolicy: bowl_sigma must be >= 0");
  }
  std::string name() const override;
  // The error of the bowl estimate in the scene of this seed (zero without a sigma).
  Vec3 bowl_error(uint64_t scene_seed) const;
  // The chunk the expert plans from `sim`'s state aiming for the bowl displaced by `bowl_error`
  // (act() passes this scene's; a perception ceiling passes its estimate's).
  strata::Tensor<float> plan(const RobotSim& sim, const Vec3& bowl_error) const;
  bool wants_frames() const override { return false; }
  strata::Tensor<float> act(const Observation& obs) override;

 private:
  int64_t horizon_;
  ExpertOptions base_;
  double bowl_sigma_;
};

class ZeroPolicy : public Policy {
 public:
  explicit ZeroPolicy(int64_t horizon = 16) : horizon_(horizon) {}
  std::string name() const override { return "zero"; }
  bool wants_frames() const override { return false; }
  strata::Tensor<float> act(const Observation&) override;

 private:
  int64_t horizon_;
};

// Plays `actions` in order whatever it observes (zeros, gripper open, once they run out).
class OpenLoopPolicy : public Policy {
 public:
  explicit OpenLoopPolicy(std::vector<Action> actions, int64_t horizon = 16)
      : actions_(std::move(actions)), horizon_(horizon) {}
  std::string name() const override { return "open-loop"; }
  bool wants_frames() const override { return false; }
  strata::Tensor<float> act(const Observation& obs) override;

 private:
  std::vector<Action> actions_;
  int64_t horizon_;
};

// ---- action rows <-> Action

inline Action action_from_row(const float* row) {
  return Action{Vec3(row[0], row[1], row[2]), static_cast<double>(row[3])};
}
inline void action_to_row(const Action& a, float* row) {
  row[0] = static_cast<float>(a.delta.x());
  row[1] = static_cast<float>(a.delta.y());
  row[2] = static_cast<float>(a.delta.z());
  row[3] = static_cast<float>(a.gripper);
}

// ---------------------------------------------------------------- inline definitions

inline std::vector<RobotScene> evaluation_scenes(Domain domain, int n, const RobotPhysics& physics) {
  if (n < 0 || n > kMaxEvaluationScenes)
    throw std::runtime_error("evaluation_scenes: n must be in [0, " + std::to_string(kMaxEvaluationScenes) + "], got " +
                             std::to_string(n));
  // Seeds from their own stream, far from the dataset generator's.
  const uint64_t stream = domain == Domain::InDomain ? 0xE7A1'0001ull : 0xE7A1'0002ull;
  std::vector<RobotScene> out;
  for (int i = 0; i < n; ++i) {
    RobotScene s;
    s.config.domain = domain;
    s.config.task = i % 2;
    s.config.physics = physics;
    if (domain == Domain::OutOfDomain) s.config.ood_shift = (i / 2) % 2 == 0 ? OodShift::Bowl : OodShift::Background;
    s.seed = mix_seed(stream, static_cast<uint64_t>(i));
    out.push_back(s);
  }
  return out;
}

inline void check_not_evaluation_scene(uint64_t seed, const std::string& what) {
  static const std::set<uint64_t> seeds = [] {
    std::set<uint64_t> out;
    for (Domain d : {Domain::InDomain, Domain::OutOfDomain})
      for (const RobotScene& s : evaluation_scenes(d, kMaxEvaluationScenes)) out.insert(s.seed);
    return out;
  }();
  if (seeds.count(seed) != 0)
    throw std::runtime_error(what + ": layout seed " + std::to_string(seed) +
                             " is an evaluation scene's; training and probe layouts must be disjoint from them");
}

inline EvalResult evaluate(Policy& policy, const std::vector<RobotScene>& scenes, int64_t execute_prefix,
                           int64_t max_steps, const FrameOptions& frames) {
  if (execute_prefix < 1 || max_steps < 1)
    throw std::runtime_error("evaluate: execute_prefix and max_steps must be >= 1, got " +
                             std::to_string(execute_prefix) + " and " + std::to_string(max_steps));
  EvalResult r;
  double time_sum = 0.0, approach_sum = 0.0;
  RobotSim sim;
  for (const RobotScene& scene : scenes) {
    sim.reset(scene.config, scene.seed);
    policy.reset();
    TrialResult trial;
    trial.scene = scene;
    // Horizontal distance to the bowl's axis, the centre of the capture funnel (robot_sim.hpp, can_grasp).
    auto approach = [&sim] { return robot_detail::dist_xy(sim.ee(), sim.bowl_position()); };
    trial.closest_approach = approach();
    while (sim.steps() < max_steps && !trial.success) {
      Observation obs;
      if (policy.wants_frames()) obs.rgb = render(sim.state(), frames.width, frames.height, frames.render).rgb;
      obs.proprio = strata::Tensor<float>(strata::Shape{4});
      const Proprio q = sim.proprio();
      for (int i = 0; i < 4; ++i) obs.proprio.data()[i] = static_cast<float>(q[i]);
      obs.task = sim.task();
      obs.step = sim.steps();
      obs.time = sim.time();
      obs.privileged = &sim;
      strata::Tensor<float> chunk = policy.act(obs);
      if (!chunk.defined() || chunk.ndim() != 2 || chunk.shape()[1] != 4 || chunk.shape()[0] < 1)
        throw std::runtime_error("evaluate: policy '" + policy.name() + "' must return an action chunk [H, 4], got " +
                                 (chunk.defined() ? strata::str(chunk.shape()) : std::string("nothing")));
      chunk = chunk.contiguous();
      ++trial.replans;
      const int64_t n = std::min(execute_prefix, chunk.shape()[0]);
      for (int64_t s = 0; s < n && sim.steps() < max_steps; ++s) {
        sim.step(action_from_row(chunk.data() + 4 * s));
        if (!trial.grasped) {
          trial.closest_approach = std::min(trial.closest_approach, approach());
          trial.grasped = sim.holding();
          trial.reached = trial.reached || trial.grasped || sim.funnel().captures(sim.ee(), sim.bowl_position());
        } else if (!trial.carried && sim.holding()) {
          trial.carried = robot_detail::dist_xy(sim.bowl_position(), sim.goal()) <= sim.physics().place_tolerance;
        }
        if (sim.success()) {
          trial.success = true;
          break;
        }
      }
    }
    trial.steps = sim.steps();
    trial.time = sim.time();
    if (trial.success) {
      ++r.successes;
      time_sum += trial.time;
    }
    if (trial.grasped) ++r.grasps;
    if (!trial.success) ++r.failures[static_cast<std::size_t>(trial.failed_in())];
    approach_sum += trial.closest_approach;
    r.trials.push_back(trial);
  }
  const auto n = static_cast<long>(scenes.size());
  r.success_rate = n > 0 ? static_cast<double>(r.successes) / static_cast<double>(n) : 0.0;
  r.ci95 = wilson_interval(static_cast<long>(r.successes), n);
  if (r.successes > 0) r.mean_time = time_sum / static_cast<double>(r.successes);
  r.grasp_rate = n > 0 ? static_cast<double>(r.grasps) / static_cast<double>(n) : 0.0;
  if (n > 0) r.mean_closest_approach = approach_sum / static_cast<double>(n);
  return r;
}

inline std::string ExpertChunkPolicy::name() const {
  if (bowl_sigma_ == 0) return "expert";
  char buf[48];
  std::snprintf(buf, sizeof buf, "expert, bowl sigma %g cm", 100.0 * bowl_sigma_);
  return buf;
}

inline Vec3 ExpertChunkPolicy::bowl_error(uint64_t scene_seed) const {
  if (bowl_sigma_ == 0) return Vec3::Zero();
  // A stream of the scene's seed of its own, so the error is the scene's whatever the trial order.
  const strata::Generator g(mix_seed(scene_seed, 0xB0E1ull));
  return Vec3(bowl_sigma_ * g.normal_at(0, 0), bowl_sigma_ * g.normal_at(0, 1), 0.0);
}

inline strata::Tensor<float> ExpertChunkPolicy::act(const Observation& obs) {
  if (obs.privileged == nullptr)
    throw std::runtime_error("ExpertChunkPolicy: needs the simulator (Observation::privileged)");
  return plan(*obs.privileged, bowl_error(obs.privileged->seed()));
}

inline strata::Tensor<float> ExpertChunkPolicy::plan(const RobotSim& sim, const Vec3& error) const {
  RobotSim ahead = sim;  // plan on a copy: the harness executes a prefix of it
  const ExpertOptions o = expert_options_for(ahead.seed(), base_);
  strata::Tensor<float> chunk(strata::Shape{horizon_, 4});
  for (int64_t h = 0; h < horizon_; ++h) {
    const Action a = expert_decide(ahead, o, ahead.bowl_position() + error).action;
    action_to_row(a, chunk.data() + 4 * h);
    // Step with what the chunk holds (floats), so the plan matches what will run.
    ahead.step(action_from_row(chunk.data() + 4 * h));
  }
  return chunk;
}

inline strata::Tensor<float> ZeroPolicy::act(const Observation&) {
  strata::Tensor<float> chunk(strata::Shape{horizon_, 4});
  std::fill(chunk.data(), chunk.data() + chunk.numel(), 0.0f);
  return chunk;
}

inline strata::Tensor<float> OpenLoopPolicy::act(const Observation& obs) {
  strata::Tensor<float> chunk(strata::Shape{horizon_, 4});
  for (int64_t h = 0; h < horizon_; ++h) {
    const auto t = static_cast<std::size_t>(obs.step + h);
    action_to_row(t < actions_.size() ? actions_[t] : Action{}, chunk.data() + 4 * h);
  }
  return chunk;
}

}  // namespace geolam
