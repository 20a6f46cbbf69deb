#pragma once
// The deployed world-action model as a closed-loop policy, the paper's
// inference paragraph step by step:
//   "only the current observation is encoded"
//       Observation.rgb [H, W, 3] u8 -> image [1, 3, S, S] -> E_v -> V_0^t [1, Nv, Cv],
//       standardized with the training statistics (stats.video)
//   "one fixed-clean-time anchor pass to populate C^t"
//   "Starting from Gaussian latent-action and action variables, we reuse this
//    cache while integrating the coupled flow from τ = 1 to τ = 0"
//       N Euler steps, dt = −1/N (WorldActionModel::sample)
//   "The terminal action state is inverse-standardized to obtain the action chunk"
//       -> [H, 4] in real units
//   "only a short prefix is executed before replanning"
//       the harness's (world/rollout.hpp: execute a prefix, then act() again)
//
// "The future-video stream, frozen video decoder, and latent-action target
// encoder are absent": a WamPolicy is made from the WAM artifact
// (wam_artifact.hpp) and the E_v file alone, and only E_v's encoder runs. The
// terminal latent state, inverse-standardized, is kept as "an online
// transition estimate" Ẑ^t (last_latent()) for inspection; it is not a command.
//
// Reproducibility: the τ = 1 noise of replan r of a trial is drawn from
// Generator(mix_seed(seed, r)), with r counted from reset(), so a trial is a
// function of its scene and the seed, whatever trials ran before it.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>

#include <strata/strata.hpp>

#include "geolam/common/content_hash.hpp"
#include "geolam/gfm/frame_source.hpp"
#include "geolam/gfm/images.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/world/robot_scene.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam {

struct WamPolicyOptions {
  int64_t euler_steps = 10;       // N (dt = −1/N, as openpi)
  uint64_t seed = 0;              // of the τ = 1 noise
  bool recompute_anchor = false;  // re-run the anchor pass at every Euler step (latency comparison only)
};

class WamPolicy : public Policy {
 public:
  // Checks that `ev` is the E_v whose tokens the model was trained on (its
  // parameter hash equals artifact.ev_hash) and that the shapes fit.
  WamPolicy(WamArtifact artifact, std::shared_ptr<FrameAutoencoder<float>> ev, WamPolicyOptions options = {})
      : artifact_(std::move(artifact)), ev_(std::move(ev)), options_(options) {
    const std::string who = "WamPolicy: ";
    if (!artifact_.model) throw std::invalid_argument(who + "the artifact holds no model");
    if (!ev_) throw std::invalid_argument(who + "no E_v (frame autoencoder) given");
    if (options_.euler_steps < 1)
      throw std::invalid_argument(who + "euler_steps must be >= 1, got " + std::to_string(options_.euler_steps));
    const std::string ev_hash = module_fingerprint(ev_->state_dict());
    if (ev_hash != artifact_.ev_hash)
      throw std::runtime_error(who + "the E_v given has parameter hash '" + ev_hash +
                               "' but the model was trained on tokens of the E_v with hash '" + artifact_.ev_hash +
                               "'; pass the E_v file the feature cache was built with");
    const WamConfig& c = artifact_.model->config();
    const FrameAutoencoderConfig& e = ev_->config();
    if (e.grid() != c.grid_h || e.grid() != c.grid_w || e.channels != c.video_channels)
      throw std::runtime_error(who + "E_v gives " + std::to_string(e.grid()) + "x" + std::to_string(e.grid()) +
                               " tokens of " + std::to_string(e.channels) + " channels, the model reads " +
                               std::to_string(c.grid_h) + "x" + std::to_string(c.grid_w) + " of " +
                               std::to_string(c.video_channels));
    const WamStandardization& s = artifact_.stats;
    if (!s.video.fitted() || !s.action.fitted() || !s.proprio.fitted() || (c.latent && !s.latent.fitted()))
      throw std::runtime_error(who + "the artifact lacks standardization statistics (video, action, proprio" +
                               std::string(c.latent ? ", latent" : "") + ")");
    artifact_.model->eval();
    ev_->eval();
  }

  // The artifact's row name (metadata "row") or "wam".
  std::string name() const override {
    auto it = artifact_.metadata.find("row");
    return it != artifact_.metadata.end() && !it->second.empty() ? it->second : std::string("wam");
  }
  void reset() override { replans_ = 0; }

  // [H, 4] in real units (inverse-standardized): dx, dy, dz (world, metres), gripper command.
  strata::Tensor<float> act(const Observation& obs) override {
    const auto t0 = std::chrono::steady_clock::now();
    strata::NoGradGuard no_grad;
    const WamConfig& c = artifact_.model->config();
    const WamStandardization& st = artifact_.stats;
    const strata::Tensor<float> v0 = st.video.transform(ev_->encode(image(obs)));  // [1, Nv, Cv]
    if (!obs.proprio.defined() || obs.proprio.numel() != c.proprio_dim)
      throw std::invalid_argument("WamPolicy::act: expected proprioception [" + std::to_string(c.proprio_dim) +
                                  "], got " + (obs.proprio.defined() ? obs.proprio.shape().str() : std::string("none")));
    const strata::Tensor<float> q = st.proprio.transform(obs.proprio.reshape({1, c.proprio_dim}));  // [1, 4]
    if (obs.task < 0 || obs.task >= c.num_tasks)
      throw std::invalid_argument("WamPolicy::act: task " + std::to_string(obs.task) + " outside the model's [0, " +
                                  std::to_string(c.num_tasks) + ")");
    const strata::Tensor<int64_t> task = strata::from_vector<int64_t>({static_cast<int64_t>(obs.task)}, {1});
    // τ = 1 states, latent first then actions (as WorldActionModel::sample(gen) draws them).
    strata::Generator gen(mix_seed(options_.seed, static_cast<uint64_t>(replans_)));
    const strata::Tensor<float> eps_lat =
        c.latent ? strata::randn<float>({1, c.latent_tokens, c.latent_dim}, gen) : strata::Tensor<float>{};
    const strata::Tensor<float> eps_act = strata::randn<float>({1, c.horizon, c.action_dim}, gen);
    const int64_t passes = artifact_.model->video->anchor_passes();
    const WamSample<float> s =
        artifact_.model->sample(v0, task, q, eps_lat, eps_act, options_.euler_steps, options_.recompute_anchor);
    anchor_passes_ += artifact_.model->video->anchor_passes() - passes;
    if (c.latent) last_latent_ = st.latent.inverse_transform(s.latent).select(0, 0).contiguous();  // [L, 32]
    strata::Tensor<float> chunk = st.action.inverse_transform(s.actions).select(0, 0).contiguous();  // [H, 4]
    ++replans_;
    last_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return chunk;
  }

  // [L, 32]: Ẑ^t of the last act(), de-standardized; undefined for the baseline or before any act().
  const strata::Tensor<float>& last_latent() const { return last_latent_; }
  double last_ms() const { return last_ms_; }          // wall time of the last act()
  int64_t anchor_passes() const { return anchor_passes_; }  // Video-DiT anchor passes of this policy's act() calls
  int64_t replans() const { return replans_; }          // act() calls since reset()

  const WamArtifact& artifact() const { return artifact_; }
  const FrameAutoencoder<float>& encoder() const { return *ev_; }
  const WamPolicyOptions& options() const { return options_; }

 private:
  // The observation's frame as E_v reads it, [1, 3, S, S] in [0, 1]. The
  // cache's frames are of E_v's size S (render the harness's frames so);
  // a larger square frame whose side is a multiple of S is box-filtered
  // (downsample_frames, as the GFM and LAM data pipelines do).
  strata::Tensor<float> image(const Observation& obs) const {
    if (!obs.rgb.defined() || obs.rgb.ndim() != 3 || obs.rgb.size(2) != 3)
      throw std::invalid_argument("WamPolicy::act: expected a frame [H, W, 3] in the observation, got " +
                                  (obs.rgb.defined() ? obs.rgb.shape().str() : std::string("none")));
    const int64_t S = ev_->config().image_size;
    try {
      return to_images(downsample_frames(obs.rgb.unsqueeze(0), S));
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string("WamPolicy::act: E_v reads ") + std::to_string(S) + "x" +
                                  std::to_string(S) + " frames: " + e.what());
    }
  }

  WamArtifact artifact_;
  std::shared_ptr<FrameAutoencoder<float>> ev_;
  WamPolicyOptions options_;
  strata::Tensor<float> last_latent_;
  double last_ms_ = 0.0;
  int64_t anchor_passes_ = 0, replans_ = 0;
};

// A policy from the two files deployment needs: the WAM artifact and E_v.
inline std::unique_ptr<WamPolicy> load_wam_policy(const std::string& artifact_path, const std::string& ev_path,
                                                  WamPolicyOptions options = {}) {
  namespace fs = std::filesystem;
  if (!fs::is_regular_file(artifact_path))
    throw std::runtime_error("load_wam_policy: no WAM artifact at '" + artifact_path +
                             "' (train_wam writes <run>/wam.safetensors)");
  if (!fs::is_regular_file(ev_path))
    throw std::runtime_error("load_wam_policy: no E_v (frame autoencoder) file at '" + ev_path +
                             "'; pass the E_v the feature cache was built with");
  return std::make_unique<WamPolicy>(load_wam_artifact(artifact_path), load_frame_autoencoder(ev_path), options);
}

}  // namespace geolam
