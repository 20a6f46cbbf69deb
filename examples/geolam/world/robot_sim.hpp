#pragma once
// The closed-loop robot simulator: step(action) moves the gripper, closes or
// opens it, and carries the bowl when it holds it. Kinematic, not dynamic:
// contact is reduced to the few rules the task needs, which keeps a step
// exact and cheap (the evaluation harness runs thousands):
//   - the end-effector delta is clamped to max_step in length (direction kept),
//     then to the workspace box; the finger tips stay above the table and a
//     held bowl above whatever is under it;
//   - the opening moves toward the command by at most gripper_rate per step;
//   - closing grasps the bowl when the pads reach its outer wall (from outside,
//     or at most contact_slack inside) while the end effector is inside the
//     capture funnel (capture_funnel.hpp: horizontally, and at a height where
//     the pads overlap the wall); the bowl then ends centred between the pads
//     along the closing axis (the nearer pad pushed it there) and stops the
//     fingers;
//   - opening past the bowl's width (plus release_margin) releases it; it drops
//     straight down onto the plate if its centre is over the plate, else onto
//     the table.
// Fingers pass through objects they do not grasp (no collision response).
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "capture_funnel.hpp"
#include "gripper.hpp"
#include "robot_scene.hpp"
#include "scene.hpp"

namespace geolam {

// One control command: end-effector delta (world, metres) and gripper command
// in [0,1] (1 = open). As a row of an action tensor: [dx, dy, dz, gripper].
struct Action {
  Vec3 delta = Vec3::Zero();
  double gripper = 1.0;
};

// Proprioception: end-effector position (world) and gripper opening in [0,1].
using Proprio = Eigen::Vector4d;

class RobotSim {
 public:
  RobotSim() { reset(RobotSceneConfig{}, 0); }
  RobotSim(const RobotSceneConfig& config, uint64_t seed) { reset(config, seed); }

  void reset(const RobotSceneConfig& config, uint64_t seed);
  // Advances one control step (dt seconds); returns the end-effector delta actually applied.
  Vec3 step(const Action& action);

  SceneState state() const;  // for rendering: every body at its current pose
  Proprio proprio() const { return Proprio(ee_.x(), ee_.y(), ee_.z(), opening_); }
  // Task 0: the bowl rests on the plate within place_tolerance of its centre;
  // task 1: it rests on the table within place_tolerance of the beside-goal.
  // Either way released (not held).
  bool success() const;
  double time() const { return static_cast<double>(steps_) * config_.physics.dt; }
  int64_t steps() const { return steps_; }

  const RobotSceneConfig& config() const { return config_; }
  const RobotLayout& layout() const { return layout_; }
  const RobotPhysics& physics() const { return config_.physics; }
  uint64_t seed() const { return seed_; }
  int task() const { return config_.task; }
  Vec3 goal() const { return layout_.goal; }

  const Vec3& ee() const { return ee_; }
  double opening() const { return opening_; }
  const Vec3& bowl_position() const { return bowl_; }  // base centre
  bool holding() const { return holding_; }
  bool bowl_on_plate() const { return on_plate_; }
  // Lowest end-effector height (above the bowl's base) at which the pads
  // still grip the wall with the tips clear of the bowl's support, and the
  // bowl's width there: the scripted expert grasps at this height.
  double grasp_height() const;
  double bowl_width_at(double height_above_base) const { return layout_.bowl.width_at(height_above_base); }
  // Where closing grasps this layout's bowl (the task variant's rule).
  CaptureFunnel funnel() const { return capture_funnel(config_.physics, layout_.bowl); }

 private:
  double support_height(const Vec3& xy) const;  // top of the plate or of the table under xy
  bool can_grasp() const;
  void release();

  RobotSceneConfig config_;
  RobotLayout layout_;
  uint64_t seed_ = 0;
  int64_t steps_ = 0;
  Vec3 ee_ = Vec3::Zero();
  double opening_ = 1.0;
  Vec3 bowl_ = Vec3::Zero();
  bool holding_ = false, on_plate_ = false;
  Vec3 hold_offset_ = Vec3::Zero();  // bowl base − end effector while held
  double held_width_ = 0.0;          // bowl width between the pads while held
};

// ---------------------------------------------------------------- inline definitions

inline void RobotSim::reset(const RobotSceneConfig& config, uint64_t seed) {
  config_ = config;
  seed_ = seed;
  layout_ = sample_robot_layout(config, seed);
  steps_ = 0;
  ee_ = layout_.ee_start;
  opening_ = 1.0;
  bowl_ = layout_.bowl_start;
  holding_ = false;
  on_plate_ = false;
  hold_offset_ = Vec3::Zero();
  held_width_ = 0.0;
}

inline double RobotSim::support_height(const Vec3& p) const {
  return robot_detail::dist_xy(p, layout_.plate_position) <= layout_.plate_radius ? layout_.plate_top() : 0.0;
}

inline double RobotSim::grasp_height() const {
  const auto& g = config_.physics.gripper;
  const double lowest = g.tip_depth() + config_.physics.tip_clearance + 0.002;
  return std::min(std::max(0.5 * layout_.bowl.rim_height, lowest), layout_.bowl.rim_height - 0.005);
}

inline bool RobotSim::can_grasp() const { return funnel().captures(ee_, bowl_); }

inline void RobotSim::release() {
  holding_ = false;
  on_plate_ = robot_detail::dist_xy(bowl_, layout_.plate_position) <= layout_.plate_radius;
  bowl_.z() = on_plate_ ? layout_.plate_top() : 0.0;
}

inline Vec3 RobotSim::step(const Action& action) {
  const RobotPhysics& P = config_.physics;
  if (!action.delta.allFinite() || !std::isfinite(action.gripper))
    throw std::runtime_error("RobotSim::step: the action must be finite, got [" + std::to_string(action.delta.x()) +
                             ", " + std::to_string(action.delta.y()) + ", " + std::to_string(action.delta.z()) + ", " +
                             std::to_string(action.gripper) + "]");
  Vec3 d = action.delta;
  const double n = d.norm();
  if (n > P.max_step) d *= P.max_step / n;
  Vec3 target = (ee_ + d).cwiseMax(P.workspace_lo).cwiseMin(P.workspace_hi);
  double floor = P.gripper.tip_depth() + P.tip_clearance;
  if (holding_) floor = std::max(floor, support_height(target + hold_offset_) - hold_offset_.z());
  target.z() = std::max(target.z(), floor);
  const Vec3 applied = target - ee_;
  ee_ = target;
  if (holding_) bowl_ = ee_ + hold_offset_;

  const double command = std::clamp(action.gripper, 0.0, 1.0);
  double next = opening_ + std::clamp(command - opening_, -P.gripper_rate, P.gripper_rate);
  const auto& g = P.gripper;
  if (holding_) {
    next = std::max(next, g.opening_for_gap(held_width_));  // the bowl stops the fingers
    if (g.gap(next) > held_width_ + P.release_margin) {
      opening_ = next;
      release();
    }
  } else if (next < opening_ && can_grasp()) {
    const double w = layout_.bowl.width_at(ee_.z() - bowl_.z());
    if (g.gap(opening_) >= w - P.contact_slack && g.gap(next) <= w) {
      next = g.opening_for_gap(w);
      holding_ = true;
      on_plate_ = false;
      held_width_ = w;
      bowl_.y() = ee_.y();
      hold_offset_ = bowl_ - ee_;
    }
  }
  opening_ = next;
  ++steps_;
  return applied;
}

inline bool RobotSim::success() const {
  if (holding_) return false;
  const double tol = config_.physics.place_tolerance;
  const bool near_goal = robot_detail::dist_xy(bowl_, layout_.goal) <= tol;
  return config_.task == 0 ? (on_plate_ && near_goal) : (!on_plate_ && near_goal);
}

inline SceneState RobotSim::state() const {
  SceneState s = layout_.base;
  s.time = time();
  s.bodies[static_cast<std::size_t>(layout_.bowl_index)].pose.t = bowl_;
  const auto& base = layout_.base.bodies;
  const auto gi = static_cast<std::size_t>(layout_.gripper_index);
  const auto parts = gripper_bodies(config_.physics.gripper, ee_, opening_, base[gi].id, base[gi].material,
                                    base[gi + kWrist].material);
  for (std::size_t i = 0; i < parts.size(); ++i) s.bodies[gi + i] = parts[i];
  return s;
}

}  // namespace geolam
