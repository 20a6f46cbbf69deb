#pragma once
// Training clips of the world-action model from robot demonstrations (paper,
// "Transition Targets and Visual Context": a clip is an anchor frame I^t, future
// frames I_+^t, the latent target Z*^t = E_la(I^t, I^{t+k}) and the action
// chunk A^t of H steps):
//   anchor       frame t
//   future       frames t + f for f in future_offsets (default 5, 10)
//   latent end   frame t + k (default k = 10, one of the LAM's strides)
//   actions      rows t .. t+H−1 of the demo (default H = 10)
//   proprio q    the proprioception at frame t
// One clip starts at every frame of a demonstration. Past the last frame,
// frame indices are clamped to it and action rows are "hold" (zero motion,
// the gripper command of the demo's last row) with mask 0, so padded steps
// are left out of the loss only (they still enter the model as inputs).
#include <algorithm>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/data/episode.hpp"
#include "geolam/world/config_json.hpp"

namespace geolam {

struct WamClipSpec {
  int64_t k = 10;                              // stride of the latent target
  int64_t horizon = 10;                        // H: action steps per chunk
  std::vector<int64_t> future_offsets{5, 10};  // T future frames
  int64_t execute = 5;                         // steps executed before replanning (inference only)

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("WamClipSpec: " + what);
    };
    need(k >= 1, "k must be >= 1, got " + std::to_string(k));
    need(horizon >= 1, "horizon must be >= 1, got " + std::to_string(horizon));
    need(!future_offsets.empty(), "at least one future frame is needed");
    for (int64_t f : future_offsets) need(f >= 1, "future offsets must be >= 1, got " + std::to_string(f));
    need(execute >= 1 && execute <= horizon, "execute must be in [1, horizon], got " + std::to_string(execute));
  }
  bool operator==(const WamClipSpec&) const = default;

  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& s, Visit&& v) {
    v("k", s.k);
    v("horizon", s.horizon);
    v("future_offsets", s.future_offsets);
    v("execute", s.execute);
  }
};

// Where one clip's pieces come from in its episode.
struct WamClipIndex {
  int64_t episode = 0;
  int64_t t = 0;                      // anchor frame
  std::vector<int64_t> future;        // future frames, clamped
  int64_t latent_end = 0;             // t + k, clamped
};

// The clip's action chunk and what of it is real.
struct WamChunk {
  strata::Tensor<float> actions;  // [H, 4]: dx, dy, dz (world, metres), gripper command
  strata::Tensor<float> mask;     // [H]: 1 = a recorded step, 0 = hold padding
};

inline void require_robot_demo(const Episode& e, const std::string& where) {
  if (e.kind != EpisodeKind::Robot || !e.actions.defined() || !e.proprio.defined())
    throw std::invalid_argument(where + ": the world-action model trains on robot demonstrations with actions; got a " +
                                std::string(to_string(e.kind)) + " episode" +
                                (e.actions.defined() ? "" : " without actions"));
  if (e.num_frames() < 1 || e.actions.size(0) != e.num_frames())
    throw std::invalid_argument(where + ": expected one action row per frame");
}

// From the episode's frame count alone (the feature cache holds no Episode).
inline WamClipIndex wam_clip_index(int64_t num_frames, int64_t episode, int64_t t, const WamClipSpec& spec) {
  const int64_t last = num_frames - 1;
  if (t < 0 || t > last)
    throw std::out_of_range("wam_clip_index: anchor frame " + std::to_string(t) + " outside [0, " +
                            std::to_string(last) + "]");
  WamClipIndex c;
  c.episode = episode;
  c.t = t;
  for (int64_t f : spec.future_offsets) c.future.push_back(std::min(t + f, last));
  c.latent_end = std::min(t + spec.k, last);
  return c;
}

inline WamClipIndex wam_clip_index(const Episode& e, int64_t episode, int64_t t, const WamClipSpec& spec) {
  return wam_clip_index(e.num_frames(), episode, t, spec);
}

// Rows t .. t+H−1 of a demo's actions [rows, 4], hold-padded past its end.
inline WamChunk wam_chunk(const strata::Tensor<float>& actions, int64_t t, const WamClipSpec& spec) {
  if (!actions.defined() || actions.ndim() != 2 || actions.size(0) < 1 || actions.size(1) != 4)
    throw std::invalid_argument("wam_chunk: expected the demo's actions as [frames >= 1, 4], got " +
                                (actions.defined() ? actions.shape().str() : std::string("an undefined tensor")));
  const int64_t rows = actions.size(0);
  if (t < 0 || t >= rows)
    throw std::out_of_range("wam_chunk: anchor frame " + std::to_string(t) + " outside [0, " +
                            std::to_string(rows - 1) + "]");
  const strata::Tensor<float> a = actions.contiguous();
  WamChunk c{strata::zeros<float>({spec.horizon, 4}), strata::zeros<float>({spec.horizon})};
  const float hold_gripper = a.data()[(rows - 1) * 4 + 3];
  for (int64_t h = 0; h < spec.horizon; ++h) {
    float* out = c.actions.data() + h * 4;
    const int64_t r = t + h;
    if (r < rows) {
      std::copy_n(a.data() + r * 4, 4, out);
      c.mask.data()[h] = 1.0f;
    } else {
      out[3] = hold_gripper;  // hold: no motion, the gripper as last commanded
    }
  }
  return c;
}

inline WamChunk wam_chunk(const Episode& e, int64_t t, const WamClipSpec& spec) {
  require_robot_demo(e, "wam_chunk");
  return wam_chunk(e.actions, t, spec);
}

// Every clip of an episode of `num_frames` frames: one per anchor frame.
inline std::vector<WamClipIndex> wam_clips(int64_t num_frames, int64_t episode, const WamClipSpec& spec) {
  spec.validate();
  std::vector<WamClipIndex> out;
  for (int64_t t = 0; t < num_frames; ++t) out.push_back(wam_clip_index(num_frames, episode, t, spec));
  return out;
}

inline std::vector<WamClipIndex> wam_clips(const Episode& e, int64_t episode, const WamClipSpec& spec) {
  require_robot_demo(e, "wam_clips");
  return wam_clips(e.num_frames(), episode, spec);
}

inline void to_json(nlohmann::json& j, const WamClipSpec& s) { j = config_json::write_fields(s); }
// Overlays the keys present in j (unknown keys, wrong types and invalid results are errors).
inline void from_json(const nlohmann::json& j, WamClipSpec& s) {
  config_json::read_fields(j, s, "WamClipSpec");
  s.validate();
}

}  // namespace geolam
