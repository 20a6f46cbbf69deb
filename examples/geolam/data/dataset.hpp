#pragma once
// From generated clips to episode files, and back from a dataset folder.
//
//   geolam::Episode e = geolam::to_episode(geolam::run_expert_episode(cfg, seed), 64, 64);
//   geolam::save_episode(dir + "/" + geolam::episode_file_name(0), e);
//
//   geolam::Dataset data(dir);               // reads and checks manifest.json
//   geolam::Episode e0 = data.load(0);      // checks the file against its manifest entry
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <strata/ops/tensor_ops.hpp>

#include "../world/human.hpp"
#include "../world/render.hpp"
#include "../world/robot.hpp"
#include "episode.hpp"
#include "manifest.hpp"

namespace geolam {

// states -> frames [T, H, W, 3]
strata::Tensor<uint8_t> render_frames(const std::vector<SceneState>& states, int width, int height,
                                      const RenderOptions& options = {});

// A robot demonstration as an episode: frames rendered at width x height,
// the commanded actions, proprioception, task and phases; config and seed in
// the metadata regenerate its states.
Episode to_episode(const RobotEpisode& ep, int width, int height, const RenderOptions& options = {},
                   const std::string& generator = "");
// A human clip with its evaluation record.
Episode to_episode(const HumanClip& clip, int width, int height, const RenderOptions& options = {},
                   const std::string& generator = "");

// The probes' labels from a robot episode file: displacement from the
// proprioception (the sum of the applied deltas, to float precision), gripper
// change, and the interval's motion class (robot.hpp's majority rule).
RobotIntervalLabel robot_interval_label(const Episode& e, int64_t t, int64_t k);

class Dataset {
 public:
  explicit Dataset(std::string dir) : dir_(std::move(dir)), manifest_(read_manifest(dir_)) {}

  const std::string& dir() const { return dir_; }
  const Manifest& manifest() const { return manifest_; }
  int64_t size() const { return static_cast<int64_t>(manifest_.episodes.size()); }
  std::string path(int64_t i) const;
  // Loads episode i; the file must agree with its manifest entry (kind, frames, size, task).
  Episode load(int64_t i) const;

 private:
  std::string dir_;
  Manifest manifest_;
};

// ---------------------------------------------------------------- inline definitions

inline strata::Tensor<uint8_t> render_frames(const std::vector<SceneState>& states, int width, int height,
                                             const RenderOptions& options) {
  const auto T = static_cast<int64_t>(states.size());
  strata::Tensor<uint8_t> frames(strata::Shape{T, height, width, 3});
  const int64_t per = static_cast<int64_t>(height) * width * 3;
  for (int64_t t = 0; t < T; ++t) {
    const Frame f = render(states[static_cast<std::size_t>(t)], width, height, options);
    const strata::Tensor<uint8_t> rgb = f.rgb.contiguous();
    std::copy(rgb.data(), rgb.data() + per, frames.data() + t * per);
  }
  return frames;
}

namespace dataset_detail {

inline void put_vec(float* row, const Vec3& v) {
  for (int i = 0; i < 3; ++i) row[i] = static_cast<float>(v[i]);
}
inline void put_mat(float* row, const Mat3& m) {  // row-major 3x3
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) row[3 * r + c] = static_cast<float>(m(r, c));
}

}  // namespace dataset_detail

inline Episode to_episode(const RobotEpisode& ep, int width, int height, const RenderOptions& options,
                          const std::string& generator) {
  const int64_t T = ep.frames();
  Episode e;
  e.kind = EpisodeKind::Robot;
  e.frames = render_frames(ep.states, width, height, options);
  e.actions = strata::Tensor<float>(strata::Shape{T, 4});
  e.proprio = strata::Tensor<float>(strata::Shape{T, 4});
  e.phase = strata::Tensor<int64_t>(strata::Shape{T});
  for (int64_t t = 0; t < T; ++t) {
    const auto s = static_cast<std::size_t>(t);
    const Action& a = ep.actions[s];
    float* arow = e.actions.data() + 4 * t;
    dataset_detail::put_vec(arow, a.delta);
    arow[3] = static_cast<float>(a.gripper);
    for (int i = 0; i < 4; ++i) e.proprio.data()[4 * t + i] = static_cast<float>(ep.proprio[s][i]);
    e.phase.data()[t] = static_cast<int64_t>(ep.phases[s]);
  }
  e.task = strata::Tensor<int64_t>(strata::Shape{1});
  e.task.data()[0] = ep.task();
  e.fps = 1.0 / ep.config.scene.physics.dt;
  e.generator = generator;
  e.seed = ep.seed;
  e.config = ep.config;
  e.domain = to_string(ep.config.scene.domain);
  return e;
}

inline Episode to_episode(const HumanClip& clip, int width, int height, const RenderOptions& options,
                          const std::string& generator) {
  const int64_t T = clip.frames();
  const HumanRecord& r = clip.record;
  Episode e;
  e.kind = EpisodeKind::Human;
  e.frames = render_frames(clip.states, width, height, options);
  e.hand_position = strata::Tensor<float>(strata::Shape{T, 3});
  e.camera_position = strata::Tensor<float>(strata::Shape{T, 3});
  e.hand_rotation = strata::Tensor<float>(strata::Shape{T, 3, 3});
  e.camera_rotation = strata::Tensor<float>(strata::Shape{T, 3, 3});
  e.motion_class = strata::Tensor<int64_t>(strata::Shape{T});
  for (int64_t t = 0; t < T; ++t) {
    const auto s = static_cast<std::size_t>(t);
    dataset_detail::put_vec(e.hand_position.data() + 3 * t, r.hand_position[s]);
    dataset_detail::put_vec(e.camera_position.data() + 3 * t, r.camera_position[s]);
    dataset_detail::put_mat(e.hand_rotation.data() + 9 * t, r.hand_rotation[s]);
    dataset_detail::put_mat(e.camera_rotation.data() + 9 * t, r.camera_rotation[s]);
    e.motion_class.data()[t] = static_cast<int64_t>(r.motion_class[s]);
  }
  e.fps = clip.config.fps;
  e.generator = generator;
  e.seed = clip.seed;
  e.config = clip.config;
  return e;
}

inline RobotIntervalLabel robot_interval_label(const Episode& e, int64_t t, int64_t k) {
  if (e.kind != EpisodeKind::Robot)
    throw EpisodeError(std::string("robot_interval_label: expected a robot episode, got a ") + to_string(e.kind) +
                       " episode");
  const int64_t T = e.num_frames();
  if (t < 0 || k < 1 || t + k >= T)
    throw EpisodeError("robot_interval_label: need 0 <= t, k >= 1 and t + k < " + std::to_string(T) +
                       " frames, got t = " + std::to_string(t) + ", k = " + std::to_string(k));
  const strata::Tensor<float> q = e.proprio.contiguous();
  const strata::Tensor<int64_t> ph = e.phase.contiguous();
  RobotIntervalLabel l;
  const float* a = q.data() + 4 * t;
  const float* b = q.data() + 4 * (t + k);
  for (int i = 0; i < 3; ++i) l.displacement[i] = static_cast<double>(b[i]) - static_cast<double>(a[i]);
  l.gripper_change = static_cast<double>(b[3]) - static_cast<double>(a[3]);
  std::vector<RobotPhase> phases(static_cast<std::size_t>(k));
  for (int64_t s = 0; s < k; ++s) phases[static_cast<std::size_t>(s)] = static_cast<RobotPhase>(ph.data()[t + s]);
  l.motion = interval_motion(phases.data(), k);
  return l;
}

inline std::string Dataset::path(int64_t i) const {
  if (i < 0 || i >= size())
    throw EpisodeError("Dataset '" + dir_ + "': episode " + std::to_string(i) + " out of range [0, " +
                       std::to_string(size()) + ")");
  return (std::filesystem::path(dir_) / manifest_.episodes[static_cast<std::size_t>(i)].file).string();
}

inline Episode Dataset::load(int64_t i) const {
  const std::string p = path(i);
  Episode e = load_episode(p);
  const ManifestEntry& m = manifest_.episodes[static_cast<std::size_t>(i)];
  auto mismatch = [&](const std::string& what, const std::string& file, const std::string& listed) {
    throw EpisodeError("Dataset '" + dir_ + "': '" + m.file + "' has " + what + " " + file + " but the manifest says " +
                       listed);
  };
  if (e.kind != m.kind) mismatch("kind", to_string(e.kind), to_string(m.kind));
  if (e.num_frames() != m.frames) mismatch("frames", std::to_string(e.num_frames()), std::to_string(m.frames));
  if (e.width() != manifest_.width || e.height() != manifest_.height)
    mismatch("size", std::to_string(e.width()) + "x" + std::to_string(e.height()),
             std::to_string(manifest_.width) + "x" + std::to_string(manifest_.height));
  if (e.kind == EpisodeKind::Robot && e.task_id() != m.task)
    mismatch("task", std::to_string(e.task_id()), std::to_string(m.task));
  return e;
}

}  // namespace geolam
