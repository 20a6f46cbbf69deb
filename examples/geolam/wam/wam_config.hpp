#pragma once
// The architecture of the world-action model (paper, "Latent Action for World
// Action Model"), its presets, and JSON.
//
//   Video DiT:  E_v tokens (grid_h·grid_w per frame, video_channels each) of
//               the clean anchor V_0 and the T noisy future frames V_{+,s}
//               -> video_depth adaLN-Zero blocks of width video_width -> û_vid
//   Action DiT: latent_tokens noisy latent-action tokens (latent_dim each)
//               and horizon noisy action tokens (action_dim each)
//               -> action_depth blocks of width action_width -> û_lat, û_act
//
// Mixture-of-transformers (as in pi0 and Fast-WAM): Action-DiT layer i
// attends to the anchor keys/values of Video-DiT layer i, so the two DiTs
// must have equal depth and equal heads and head dim; only their widths are
// free. The two sides are configured separately so that a mismatch is caught
// by validate() with a sentence rather than deep inside attention.
//
// latent = false is the Fast-WAM-style baseline: no latent tokens and no
// latent parameters at all (not merely λ_lat = 0).
#include <cmath>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "../world/config_json.hpp"

namespace geolam {

struct WamConfig {
  // Video DiT
  int64_t video_channels = 32;  // Cv: channels of an E_v token
  int64_t grid_h = 4;           // E_v token grid of one frame (Nv = grid_h·grid_w)
  int64_t grid_w = 4;
  int64_t future_frames = 2;    // T: frames of V_+ (t+5, t+10 by default)
  int64_t video_width = 48;     // a multiple of 4 (2-D sincos positions)
  int64_t video_depth = 2;
  int64_t video_heads = 2;
  int64_t video_head_dim = 16;
  // Action DiT
  bool latent = true;           // false: the Fast-WAM-style baseline without latent tokens
  int64_t latent_tokens = 4;    // the four spatial latent-action queries of Z*
  int64_t latent_dim = 32;      // channels of each Z* token
  int64_t horizon = 10;         // H: action steps per chunk
  int64_t action_dim = 4;       // end-effector delta xyz, gripper command
  int64_t proprio_dim = 4;      // q: end-effector xyz, gripper opening
  int64_t num_tasks = 2;        // task variants ℓ (bowl onto plate, bowl beside plate)
  int64_t action_width = 32;    // even (sincos initialization of the action positions)
  int64_t action_depth = 2;
  int64_t action_heads = 2;
  int64_t action_head_dim = 16;
  // Both
  int64_t mlp_ratio = 4;        // MLP hidden width = mlp_ratio · width
  int64_t freq_dim = 64;        // sinusoidal features of the timestep embeddings
  bool qk_norm = true;          // RMSNorm on queries and keys per head (as Fast-WAM's Wan backbone)
  // The paper's objective: L_wam = λ_vid L_vid + λ_lat L_lat + λ_act L_act
  double lambda_vid = 1.0;
  double lambda_lat = 1.0;
  double lambda_act = 1.0;

  int64_t tokens_per_frame() const { return grid_h * grid_w; }

  // Throws std::invalid_argument naming the first field out of range.
  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("WamConfig: " + what);
    };
    auto s = [](int64_t v) { return std::to_string(v); };
    need(video_channels >= 1, "video_channels must be at least 1, got " + s(video_channels));
    need(grid_h >= 1 && grid_w >= 1, "grid_h and grid_w must be at least 1, got " + s(grid_h) + " and " + s(grid_w));
    need(future_frames >= 1, "future_frames must be at least 1, got " + s(future_frames));
    need(video_width > 0 && video_width % 4 == 0,
         "video_width must be a positive multiple of 4 (for the 2-D position table), got " + s(video_width));
    need(action_width > 0 && action_width % 2 == 0, "action_width must be positive and even, got " + s(action_width));
    need(video_depth >= 1 && action_depth >= 1, "video_depth and action_depth must be at least 1, got " +
                                                    s(video_depth) + " and " + s(action_depth));
    need(video_heads >= 1 && action_heads >= 1 && video_head_dim >= 1 && action_head_dim >= 1,
         "heads and head dims must be at least 1");
    // The mixture-of-transformers layout (pi0 / Fast-WAM): layer i of the
    // Action DiT reads the keys/values of layer i of the Video DiT (C^t).
    need(video_depth == action_depth,
         "the Action DiT attends to the Video DiT layer by layer, so their depths must be equal; got video_depth " +
             s(video_depth) + " and action_depth " + s(action_depth));
    need(video_heads == action_heads && video_head_dim == action_head_dim,
         "the Action DiT attends to the Video DiT's anchor keys/values, so heads x head dim must match; got video " +
             s(video_heads) + " x " + s(video_head_dim) + " and action " + s(action_heads) + " x " +
             s(action_head_dim));
    need(latent_tokens >= 1 && latent_dim >= 1, "latent_tokens and latent_dim must be at least 1, got " +
                                                    s(latent_tokens) + " and " + s(latent_dim));
    need(horizon >= 1, "horizon must be at least 1, got " + s(horizon));
    need(action_dim >= 1 && proprio_dim >= 1, "action_dim and proprio_dim must be at least 1, got " + s(action_dim) +
                                                  " and " + s(proprio_dim));
    need(num_tasks >= 1, "num_tasks must be at least 1, got " + s(num_tasks));
    need(mlp_ratio >= 1, "mlp_ratio must be at least 1, got " + s(mlp_ratio));
    need(freq_dim >= 2 && freq_dim % 2 == 0, "freq_dim must be even and at least 2, got " + s(freq_dim));
    for (double l : {lambda_vid, lambda_lat, lambda_act})
      need(std::isfinite(l) && l >= 0, "the loss weights lambda_* must be finite and non-negative");
  }
  bool operator==(const WamConfig&) const = default;

  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& c, Visit&& v) {
    v("video_channels", c.video_channels);
    v("grid_h", c.grid_h);
    v("grid_w", c.grid_w);
    v("future_frames", c.future_frames);
    v("video_width", c.video_width);
    v("video_depth", c.video_depth);
    v("video_heads", c.video_heads);
    v("video_head_dim", c.video_head_dim);
    v("latent", c.latent);
    v("latent_tokens", c.latent_tokens);
    v("latent_dim", c.latent_dim);
    v("horizon", c.horizon);
    v("action_dim", c.action_dim);
    v("proprio_dim", c.proprio_dim);
    v("num_tasks", c.num_tasks);
    v("action_width", c.action_width);
    v("action_depth", c.action_depth);
    v("action_heads", c.action_heads);
    v("action_head_dim", c.action_head_dim);
    v("mlp_ratio", c.mlp_ratio);
    v("freq_dim", c.freq_dim);
    v("qk_norm", c.qk_norm);
    v("lambda_vid", c.lambda_vid);
    v("lambda_lat", c.lambda_lat);
    v("lambda_act", c.lambda_act);
  }
};

// `tiny`: CI and the README demo (widths differ on purpose: only heads and
// head dim are tied). `small`: the experiments (width 128, depth 4, 4 heads
// of 32).
inline WamConfig wam_preset(const std::string& name) {
  WamConfig c;
  if (name == "tiny") return c;
  if (name == "small") {
    c.video_width = 128;
    c.action_width = 128;
    c.video_depth = c.action_depth = 4;
    c.video_heads = c.action_heads = 4;
    c.video_head_dim = c.action_head_dim = 32;
    c.freq_dim = 128;
    return c;
  }
  throw std::invalid_argument("wam_preset: unknown preset '" + name + "'; expected tiny or small");
}

inline void to_json(nlohmann::json& j, const WamConfig& c) { j = config_json::write_fields(c); }
// Overlays the keys present in j on c (a partial JSON edits a preset); an
// unknown key, a value of the wrong type or a result failing validate() is an error.
inline void from_json(const nlohmann::json& j, WamConfig& c) {
  config_json::read_fields(j, c, "WamConfig");
  c.validate();
}

}  // namespace geolam
