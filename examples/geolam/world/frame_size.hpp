#pragma once
// The side, in pixels, of the square frames the GeoLAM models read by
// default: the geometric model, the latent-action model, E_v and the
// closed-loop harness. 96 is the smallest of the sizes tried (64, 80, 96,
// 128) at which the robot gripper's capture funnel spans at least 3 pixels
// on its narrower axis everywhere in the bowl's start region with the robot
// camera of robot_scene.hpp (docs/geolam/calibration.md has the figures).
// The models keep their token grids at this size by taking larger patches.
namespace geolam {

inline constexpr int kFrameSize = 96;

}  // namespace geolam
