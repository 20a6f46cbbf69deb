#pragma once
// A parallel gripper as three boxes: two fingers and the wrist that carries
// them. It always points straight down and its fingers slide along the world
// y axis (the camera's left-right, so the opening is visible in every frame);
// the robot's 4-D action has no rotation, and the bowls it handles are round.
//
// The end-effector point (what proprioception reports and actions move) is
// the centre of the grasp region: midway between the finger pads, at the
// pads' mid-height. Opening o ∈ [0,1] maps linearly to the gap between the
// pads: gap = gap_min + o·(gap_max − gap_min).
#include <algorithm>
#include <array>

#include "scene.hpp"

namespace geolam {

// The stroke and the pads' width set the capture funnel (capture_funnel.hpp):
// a 16 cm stroke over bowls at most 10.1 cm wide at the rim leaves 2.9 cm each
// side along the closing axis, and 4.8 cm wide pads (finger_half.x) 2.4 cm
// along their faces: wide, soft-jawed pads of the kind fitted for round ware,
// chosen so that the narrower radius spans at least 3 pixels of the frame.
struct GripperGeometry {
  double gap_min = 0.0;                     // pad-to-pad gap when closed, metres
  double gap_max = 0.16;                    // when fully open
  Vec3 finger_half{0.024, 0.006, 0.02};     // half extents of a finger box; x is the pad's half-width
  Vec3 wrist_half{0.028, 0.0, 0.014};       // y is derived: it spans both fingers when open

  double gap(double opening) const { return gap_min + std::clamp(opening, 0.0, 1.0) * (gap_max - gap_min); }
  // The opening whose pad gap is `g` (clamped to [0,1]).
  double opening_for_gap(double g) const { return std::clamp((g - gap_min) / (gap_max - gap_min), 0.0, 1.0); }
  // Distance from the end-effector point down to the finger tips.
  double tip_depth() const { return finger_half.z(); }
};

// Indices of the gripper's bodies within the three it contributes.
enum GripperPart : int { kLeftFinger = 0, kRightFinger = 1, kWrist = 2 };

// The three bodies (left finger at −y, right finger at +y, wrist) of a gripper
// whose end-effector point is `ee`; ids first_id, first_id+1, first_id+2.
inline std::array<Body, 3> gripper_bodies(const GripperGeometry& g, const Vec3& ee, double opening, int first_id,
                                          const Material& finger_material, const Material& wrist_material) {
  const double half_gap = 0.5 * g.gap(opening);
  const double finger_y = half_gap + g.finger_half.y();
  std::array<Body, 3> out;
  for (int i = 0; i < 3; ++i) {
    out[i].id = first_id + i;
    out[i].role = BodyRole::Gripper;
    out[i].shape = ShapeKind::Box;
  }
  out[kLeftFinger].size = g.finger_half;
  out[kLeftFinger].material = finger_material;
  out[kLeftFinger].pose.t = ee + Vec3(0, -finger_y, 0);
  out[kRightFinger].size = g.finger_half;
  out[kRightFinger].material = finger_material;
  out[kRightFinger].pose.t = ee + Vec3(0, finger_y, 0);
  // The wrist is as wide as the fully open fingers, so it does not change size
  // with the opening (a tracked wrist point then moves rigidly).
  const double wrist_y = 0.5 * g.gap_max + 2.0 * g.finger_half.y();
  out[kWrist].size = Vec3(g.wrist_half.x(), wrist_y, g.wrist_half.z());
  out[kWrist].material = wrist_material;
  out[kWrist].pose.t = ee + Vec3(0, 0, g.finger_half.z() + g.wrist_half.z());
  return out;
}

}  // namespace geolam
