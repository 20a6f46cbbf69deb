#pragma once
// Which grasp rule the robot task is posed with. The observation (camera,
// frames) is the same for both, so a policy trained on one can be evaluated
// on the other without retraining:
//   calibrated  the gripper's capture funnel (capture_funnel.hpp): an
//               ellipse whose radii follow from the open gap, the pads and
//               the bowl's rim; the default, and the task the demos teach;
//   strict      the original stand-in's rule: the end effector within
//               RobotPhysics::grasp_tolerance (1.2 cm) of the bowl's axis,
//               whatever the gripper's shape; kept as a harder variant.
#include <stdexcept>
#include <string>

namespace geolam {

enum class TaskVariant : int { Calibrated, Strict };

inline const char* to_string(TaskVariant v) { return v == TaskVariant::Strict ? "strict" : "calibrated"; }

inline TaskVariant task_variant_from_string(const std::string& s) {
  if (s == "calibrated") return TaskVariant::Calibrated;
  if (s == "strict") return TaskVariant::Strict;
  throw std::invalid_argument("task variant: expected \"calibrated\" or \"strict\", got \"" + s + "\"");
}

}  // namespace geolam
