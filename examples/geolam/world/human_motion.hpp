#pragma once
// The motion classes of human clips: the one list of names, in the order of
// their integer codes (the `motion_class` array of an episode file stores the
// codes). Labels are for evaluation only; no trainer reads them. (Robot
// episodes have their own phase vocabulary, RobotPhase in robot.hpp.)
#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>

namespace geolam {

enum class HumanMotion : int { Reach, PushLeft, PushRight, PushForward, Pull, Lift, Place, Rotate, Idle };

inline constexpr int kNumHumanMotions = 9;
// "left", "right" and "forward" are as seen from the camera; "pull" is toward it.
inline constexpr std::array<std::string_view, kNumHumanMotions> kHumanMotionNames = {
    "reach", "push-left", "push-right", "push-forward", "pull", "lift", "place", "rotate", "idle"};

inline const char* to_string(HumanMotion c) {
  int i = static_cast<int>(c);
  return i >= 0 && i < kNumHumanMotions ? kHumanMotionNames[static_cast<size_t>(i)].data() : "?";
}

inline HumanMotion human_motion_from_string(const std::string& name) {
  for (int i = 0; i < kNumHumanMotions; ++i)
    if (kHumanMotionNames[static_cast<size_t>(i)] == name) return static_cast<HumanMotion>(i);
  std::string all;
  for (auto n : kHumanMotionNames) {
    if (!all.empty()) all += ", ";
    all += n;
  }
  throw std::invalid_argument("human_motion_from_string: unknown class '" + name + "'; expected one of " + all);
}

inline HumanMotion human_motion_from_int(int64_t code) {
  if (code < 0 || code >= kNumHumanMotions)
    throw std::invalid_argument("human_motion_from_int: expected a code in [0, " + std::to_string(kNumHumanMotions) +
                                "), got " + std::to_string(code));
  return static_cast<HumanMotion>(code);
}

}  // namespace geolam
