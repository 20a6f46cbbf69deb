#pragma once
// Human clips: a hand (hand.hpp) on a random tabletop (tabletop.hpp) reaches
// for, pushes, pulls, lifts, places and turns objects, in a chain of scripted
// segments of random classes, while confounders that make pixels alone
// ambiguous act independently: camera pan, dolly and shake, light drift, a
// change of the table's covering, and an object sliding by itself.
//
// A clip carries no action labels for training. Its evaluation record (hand
// and camera pose and motion class per frame) is kept apart, and
// interval_label() turns it into the ground truth of any interval [t, t+k].
// A clip is a pure function of (config, seed): the teacher and the dataset
// writer regenerate the same SceneStates from the two.
//
// How a segment moves the hand: from its start pose to a goal pose along a
// minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ over the segment's frames;
// reaches also rise in an arc (height · sin(π s)) to clear the objects; the
// hand turns only about the world vertical. An object in contact moves
// rigidly with the hand (a pushed sphere also rolls). Classes:
//   reach          hand moves to hover above, or to a contact pose next to, an object
//   push-left/-right/-forward  hand pushes an object along the camera's −x / +x /
//                  viewing direction (projected on the table), as the camera stands
//                  when the push is planned (at the start of the reach before it)
//   pull           hand, grasping an object from above, drags it toward the camera
//   lift / place   hand raises / lowers a grasped object vertically
//   rotate         hand turns about the vertical, turning a grasped object with it
//   idle           hand holds still
// Segments a class needs first (a reach before a push, a place before a reach
// while holding something) are inserted automatically.
#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/generator.hpp>

#include "hand.hpp"
#include "human_config.hpp"
#include "human_motion.hpp"
#include "human_script.hpp"
#include "sampler.hpp"
#include "scene.hpp"
#include "tabletop.hpp"

namespace geolam {

// The evaluation record: per frame f (all of size T).
struct HumanRecord {
  std::vector<Vec3> hand_position;    // palm centre, world
  std::vector<Mat3> hand_rotation;    // hand frame -> world
  std::vector<Vec3> camera_position;  // world
  std::vector<Mat3> camera_rotation;  // camera -> world
  // Class of the step f -> f+1 (the last frame repeats the last step's class).
  std::vector<HumanMotion> motion_class;

  int frames() const { return static_cast<int>(hand_position.size()); }
};

struct HumanClip {
  HumanClipConfig config;
  uint64_t seed = 0;
  std::vector<SceneState> states;  // one per frame, at time f / fps
  HumanRecord record;
  std::vector<HumanSegment> segments;
  HumanConfounders confounders;
  HandAppearance hand;
  int hand_first_body = 0;  // bodies [hand_first_body, + kHandParts) are the hand

  int frames() const { return static_cast<int>(states.size()); }
};

HumanClip make_human_clip(const HumanClipConfig& config, uint64_t seed);

// The paired-confounder test's second rendering: the same clip (scene,
// appearance, script, so the same hand and object motion in the world) seen
// through one changed confounder — another table covering for the whole clip,
// another light drift at the configuration's largest rates, or camera shake at
// its largest amplitudes added to the clip's camera motion. `change_seed`
// draws the change. The script is planned under the original cameras, so the
// motion does not depend on the change; the record's camera poses are the
// changed ones (shake moves the camera, so camera-frame labels move slightly).
enum class AppearanceChange { TableCovering, LightDrift, CameraShake };
inline constexpr int kNumAppearanceChanges = 3;
const char* to_string(AppearanceChange c);
HumanClip make_human_clip(const HumanClipConfig& config, uint64_t seed, AppearanceChange change, uint64_t change_seed);

// Ground truth of the interval [t, t+k] (0 <= t, k >= 1, t + k < T):
//   displacement_world  hand position at t+k minus at t
//   rotation_world      axis-angle vector of R_{t+k} · R_tᵀ (hand rotations)
//   *_camera            the same vectors in the camera frame at t (R_cam,tᵀ · v)
//   motion              the class of most steps f -> f+1 in the interval (ties:
//                       the class whose step comes first); but idle whenever the
//                       hand barely moves: path length (sum of per-step
//                       displacements) below kIdlePathLength and summed per-step
//                       turn below kIdleTurn.
struct HumanIntervalLabel {
  int t = 0, k = 0;
  Vec3 displacement_world = Vec3::Zero(), rotation_world = Vec3::Zero();
  Vec3 displacement_camera = Vec3::Zero(), rotation_camera = Vec3::Zero();
  HumanMotion motion = HumanMotion::Idle;
  double path_length = 0.0;  // metres
  double turn = 0.0;         // radians
};
inline constexpr double kIdlePathLength = 0.01;                   // metres
inline constexpr double kIdleTurn = 5.0 * 3.14159265358979323846 / 180.0;  // radians

HumanIntervalLabel interval_label(const HumanRecord& record, int t, int k);
HumanIntervalLabel interval_label(const HumanClip& clip, int t, int k);

// ---------------------------------------------------------------- inline definitions

namespace human_detail {

struct ChangeRequest {
  AppearanceChange change;
  uint64_t seed;
};

// What the frames are rendered under: the clip's own confounders, or those
// with one of them replaced (make_human_clip's second overload).
inline HumanConfounders rendered_confounders(const HumanClipConfig& config, const HumanConfounders& own,
                                             const ChangeRequest* request) {
  if (request == nullptr) return own;
  strata::Generator gen(request->seed);
  Sampler rng(gen);
  HumanConfounders c = own;
  switch (request->change) {
    case AppearanceChange::TableCovering:
      c.table_after = random_table_material(rng);
      c.table_change_time = 0.0;  // from the first frame on
      break;
    case AppearanceChange::LightDrift:
      c.light_drift = true;
      c.light = LightDrift{rng.sign() * config.max_light_yaw_deg_per_s * kDeg,
                           rng.sign() * config.max_light_intensity_per_s};
      break;
    case AppearanceChange::CameraShake:
      c.shake = true;
      sample_shake(c.camera, rng);
      c.camera.shake_angle = config.max_shake_deg * kDeg;
      c.camera.shake_offset = config.max_shake_m;
      break;
  }
  return c;
}

inline HumanClip make_human_clip(const HumanClipConfig& config, uint64_t seed, const ChangeRequest* request);

}  // namespace human_detail

inline const char* to_string(AppearanceChange c) {
  switch (c) {
    case AppearanceChange::TableCovering: return "table covering";
    case AppearanceChange::LightDrift: return "light drift";
    case AppearanceChange::CameraShake: return "camera shake";
  }
  return "?";
}

inline HumanClip make_human_clip(const HumanClipConfig& config, uint64_t seed) {
  return human_detail::make_human_clip(config, seed, nullptr);
}

inline HumanClip make_human_clip(const HumanClipConfig& config, uint64_t seed, AppearanceChange change,
                                 uint64_t change_seed) {
  const human_detail::ChangeRequest request{change, change_seed};
  return human_detail::make_human_clip(config, seed, &request);
}

inline HumanClip human_detail::make_human_clip(const HumanClipConfig& config, uint64_t seed,
                                               const ChangeRequest* request) {
  config.validate();
  // Independent streams for the scene, the appearance, the confounders and the
  // script, so that e.g. a confounder switched off leaves the scene as it was.
  strata::Generator scene_gen(seed * 4 + 0), look_gen(seed * 4 + 1), conf_gen(seed * 4 + 2), script_gen(seed * 4 + 3);
  Sampler look_rng(look_gen), conf_rng(conf_gen), script_rng(script_gen);

  HumanClip clip;
  clip.config = config;
  clip.seed = seed;
  SceneState base = make_tabletop(config.scene, scene_gen);
  clip.hand = random_hand_appearance(look_rng);
  clip.confounders = sample_confounders(config, base, conf_rng);
  const HumanConfounders& conf = clip.confounders;

  const int T = config.frames;
  std::vector<Camera> cameras(static_cast<size_t>(T));
  for (int f = 0; f < T; ++f) cameras[static_cast<size_t>(f)] = camera_at(base.camera, conf.camera, f / config.fps);

  std::vector<int> movable;
  for (size_t j = 0; j < base.bodies.size(); ++j)
    if (base.bodies[j].role != BodyRole::Table && static_cast<int>(j) != conf.sliding_body)
      movable.push_back(static_cast<int>(j));

  // The hand starts raised on the camera's side of the table, fingers pointing
  // roughly along the view.
  const Vec3 fwd = horizontal(base.camera.pose.R.col(2)), right = horizontal(base.camera.pose.R.col(0));
  HandPose h0;
  const double yaw = std::atan2(fwd.y(), fwd.x()) + script_rng.uniform(-25.0, 25.0) * kDeg;
  h0.rotation = rot_z(yaw - kPi / 2);  // hand y (fingers) along the heading
  h0.position = -script_rng.uniform(0.12, 0.2) * fwd + script_rng.uniform(-0.1, 0.1) * right +
                Vec3(0, 0, script_rng.uniform(0.12, 0.18));
  h0.curl = script_rng.uniform(0.2, 0.5);

  Script script(config, script_rng, base, clip.hand, cameras, conf, movable);
  script.start(h0);
  script.run();
  clip.segments = script.segments;

  // Hand bodies go after the scene's; their poses are set per frame.
  clip.hand_first_body = static_cast<int>(base.bodies.size());
  for (const Body& b : hand_bodies(clip.hand, h0, 0)) add_body(base, b);
  const int first_id = base.bodies[static_cast<size_t>(clip.hand_first_body)].id;

  // The frames: the script's poses under the confounders they are rendered with.
  const HumanConfounders shown = rendered_confounders(config, conf, request);
  if (request != nullptr)
    for (int f = 0; f < T; ++f) cameras[static_cast<size_t>(f)] = camera_at(base.camera, shown.camera, f / config.fps);

  HumanRecord& rec = clip.record;
  clip.states.reserve(static_cast<size_t>(T));
  for (int f = 0; f < T; ++f) {
    const size_t fs = static_cast<size_t>(f);
    const double t = f / config.fps;
    SceneState s = base;
    s.time = t;
    for (size_t j = 0; j < script.poses[fs].size(); ++j) s.bodies[j].pose = script.poses[fs][j];
    const auto parts = hand_bodies(clip.hand, script.hand[fs], first_id);
    for (int p = 0; p < kHandParts; ++p)
      s.bodies[static_cast<size_t>(clip.hand_first_body + p)] = parts[static_cast<size_t>(p)];
    s.camera = cameras[fs];
    s.light = light_at(base.light, shown.light, t);
    if (shown.table_change_time >= 0 && t >= shown.table_change_time) s.bodies[0].material = shown.table_after;
    clip.states.push_back(std::move(s));

    rec.hand_position.push_back(script.hand[fs].position);
    rec.hand_rotation.push_back(script.hand[fs].rotation);
    rec.camera_position.push_back(cameras[fs].pose.t);
    rec.camera_rotation.push_back(cameras[fs].pose.R);
    rec.motion_class.push_back(f + 1 < T ? script.step_class[fs] : script.step_class[fs - 1]);
  }
  clip.confounders = shown;
  return clip;
}

inline HumanIntervalLabel interval_label(const HumanRecord& r, int t, int k) {
  const int T = r.frames();
  if (t < 0 || k < 1 || t + k >= T)
    throw std::invalid_argument("interval_label: expected 0 <= t, k >= 1 and t + k < " + std::to_string(T) +
                                " frames, got t = " + std::to_string(t) + ", k = " + std::to_string(k));
  if (static_cast<int>(r.hand_rotation.size()) != T || static_cast<int>(r.camera_rotation.size()) != T ||
      static_cast<int>(r.motion_class.size()) != T)
    throw std::invalid_argument("interval_label: the record's arrays differ in length");
  const auto at = [](int f) { return static_cast<size_t>(f); };
  HumanIntervalLabel L;
  L.t = t;
  L.k = k;
  L.displacement_world = r.hand_position[at(t + k)] - r.hand_position[at(t)];
  L.rotation_world = rotation_vector(r.hand_rotation[at(t + k)] * r.hand_rotation[at(t)].transpose());
  const Mat3& Rc = r.camera_rotation[at(t)];
  L.displacement_camera = Rc.transpose() * L.displacement_world;
  L.rotation_camera = Rc.transpose() * L.rotation_world;

  std::array<int, kNumHumanMotions> count{};
  for (int f = t; f < t + k; ++f) {
    ++count[static_cast<size_t>(r.motion_class[at(f)])];
    L.path_length += (r.hand_position[at(f + 1)] - r.hand_position[at(f)]).norm();
    L.turn += rotation_vector(r.hand_rotation[at(f + 1)] * r.hand_rotation[at(f)].transpose()).norm();
  }
  int best = -1;
  for (int f = t; f < t + k; ++f) {  // scanning in time order makes ties go to the earliest class
    const int c = static_cast<int>(r.motion_class[at(f)]);
    if (best < 0 || count[static_cast<size_t>(c)] > count[static_cast<size_t>(best)]) best = c;
  }
  L.motion = static_cast<HumanMotion>(best);
  if (L.path_length < kIdlePathLength && L.turn < kIdleTurn) L.motion = HumanMotion::Idle;
  return L;
}

inline HumanIntervalLabel interval_label(const HumanClip& clip, int t, int k) { return interval_label(clip.record, t, k); }

}  // namespace geolam
