#pragma once
// The gripper's capture funnel: the end-effector offsets from a bowl's axis
// at which closing the gripper ends with the bowl held. It is what the
// simulator's grasp test checks (robot_sim.hpp), what the scripted expert's
// gates are fractions of (robot.hpp), and what the camera and resolution are
// chosen to resolve (calibration.hpp).
//
// Calibrated task, from the geometry of an open parallel gripper over a
// round bowl (fingers slide along world y, the pads' faces span world x):
//   closing axis (y)  the open pads descend past the rim only if each stays
//                     outside it: |dy| <= (open gap − rim width) / 2. Once
//                     down, the nearer pad meets the wall first and pushes the
//                     bowl until the far pad touches too, so the bowl ends
//                     centred between the pads (the funnel);
//   pads' axis (x)    a flat pad touches a round wall where the wall is
//                     widest, at the bowl's own x; the squeeze holds the bowl
//                     while that line of force crosses the pad, and pushes it
//                     out sideways once it misses: |dx| <= pad half-width.
// The two conditions together are a rectangle; the funnel is the ellipse
// inscribed in it, (dx/r_pads)² + (dy/r_closing)² <= 1, because near a corner
// both margins are spent at once and the pads' contact slides off either way.
//
// Vertically the pads' mid-height must lie on the wall: above wall_floor
// (lower, the wall curves under the bowl and a squeeze lifts it out) and
// rim_margin below the rim (higher, the pads grip nothing but the rim's edge).
//
// Strict task: a disc of RobotPhysics::grasp_tolerance, the original rule.
#include <algorithm>
#include <cmath>

#include "robot_scene.hpp"
#include "scene.hpp"
#include "task_variant.hpp"

namespace geolam {

struct CaptureFunnel {
  double pads = 0.0;     // radius along the pads' faces (world x), metres
  double closing = 0.0;  // radius along the closing axis (world y), metres
  double z_lo = 0.0, z_hi = 0.0;  // end-effector height above the bowl's base where the pads grip the wall

  static constexpr double wall_floor = 0.005;
  static constexpr double rim_margin = 0.003;

  double narrow() const { return std::min(pads, closing); }
  // 0 on the bowl's axis, 1 on the funnel's edge (horizontally).
  double offset(const Vec3& ee, const Vec3& bowl) const {
    return std::hypot((ee.x() - bowl.x()) / pads, (ee.y() - bowl.y()) / closing);
  }
  bool height_ok(double z_above_base) const { return z_above_base >= z_lo && z_above_base <= z_hi; }
  bool captures(const Vec3& ee, const Vec3& bowl) const {
    return offset(ee, bowl) <= 1.0 && height_ok(ee.z() - bowl.z());
  }
};

// The funnel of this gripper over this bowl, for the physics' task variant.
inline CaptureFunnel capture_funnel(const RobotPhysics& physics, const BowlSpec& bowl) {
  CaptureFunnel f;
  f.z_lo = CaptureFunnel::wall_floor;
  f.z_hi = bowl.rim_height - CaptureFunnel::rim_margin;
  if (physics.variant == TaskVariant::Strict) {
    f.pads = f.closing = physics.grasp_tolerance;
    return f;
  }
  const GripperGeometry& g = physics.gripper;
  f.pads = g.finger_half.x();
  f.closing = std::max(0.0, 0.5 * (g.gap_max - 2.0 * bowl.outer_radius()));
  return f;
}

}  // namespace geolam
