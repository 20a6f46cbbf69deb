#pragma once
// Training data of the world-action model, read from the feature cache only
// (feature_cache.hpp): the split into training and held-out robot episodes,
// the standardization fitted on the training split, and batches of noised
// inputs with their flow-matching targets.
//
//   split         by episode (clips of one demo never straddle it), seeded
//   statistics    training-set: per channel for V, per element for Z* (L×32), per
//                 dimension for actions and q; padded action steps excluded.
//                 V's statistics come from the prior's frames (split.prior),
//                 so the video prior and every WAM row see one scale
//   clips         wam_clips.hpp: anchor t, future t+5, t+10, latent end t+k,
//                 H action rows with hold padding and its mask
//   noise         V_{+,s} = (1 − s)·V_+ + s·ε_v and x_τ^m = (1 − τ)·x^m + τ·ε_m, flow_matching.hpp:
//                 s ~ U[0,1] for the video, independent of τ ~ U[0,1], which the
//                 latent and the action tokens share; one ε per modality.
//                 Drawn from mix_seed(seed, step) so a batch is a pure
//                 function of (clips, seed, step) and resume is bitwise.
//
// Clip k of a batch takes the cache's row t of Z*[lam] as its latent target:
// the cache defines that row as E_la(I^t, I^{min(t+k, last)}), the frame
// WamClipIndex::latent_end names, so the cache's k must be the spec's.
#include <algorithm>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/data/standardizer.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/wam/wam_loss.hpp"
#include "geolam/wam/world_action_model.hpp"
#include "geolam/world/robot_scene.hpp"

namespace geolam {

// Which robot episodes (indices into FeatureCache::episodes()) train and
// which are held out; action-free episodes (human, video) are all in `prior`.
struct WamSplit {
  std::vector<int64_t> train, held_out;  // robot episodes
  std::vector<int64_t> prior;            // action-free episodes + the robot training episodes (frames only)
};
WamSplit wam_split(const FeatureCache& cache, double holdout_fraction, uint64_t split_seed);

// Throws std::runtime_error (prefixed by `where`) unless the cache's E_v
// tokens fit the Video DiT of `model` (grid_h x grid_w tokens of
// video_channels each) and the spec has model.future_frames future frames.
// The WAM's data and the video prior both check this.
void check_video_fit(const FeatureCache& cache, const WamConfig& model, const WamClipSpec& spec,
                     const std::string& where);

// Every clip of the given episodes, one per anchor frame (wam_clip_index).
std::vector<WamClipIndex> wam_cache_clips(const FeatureCache& cache, const std::vector<int64_t>& episodes,
                                          const WamClipSpec& spec);

// The video part of clips[idx[i]], standardized with `video`:
struct WamVideoClips {
  strata::Tensor<float> v0;      // [B, Nv, Cv]     V_0: frame t
  strata::Tensor<float> v_plus;  // [B, T, Nv, Cv]  V_+: the future frames
  strata::Tensor<int64_t> task;  // [B]             ℓ: the robot episode's task, 0 for action-free video
};
WamVideoClips gather_wam_video(const FeatureCache& cache, const std::vector<WamClipIndex>& clips,
                               const std::vector<int64_t>& idx, const Standardizer<float>& video);

// Per channel over every frame of the `episodes` (the video prior and the WAM share it).
Standardizer<float> fit_video_standardizer(const FeatureCache& cache, const std::vector<int64_t>& episodes);

// The four statistics, saved with the model and inverted exactly at inference.
struct WamStandardization {
  Standardizer<float> video;    // [Cv]
  Standardizer<float> latent;   // [L, 32]; not fitted for the no-latent baseline
  Standardizer<float> action;   // [4]
  Standardizer<float> proprio;  // [4]

  // {"video.mean", "video.std", "latent.mean", ..., "proprio.std"} (latent.* only when fitted)
  std::vector<std::pair<std::string, strata::Tensor<float>>> named_tensors() const;
  // The inverse; `where` prefixes errors. A missing or malformed stream throws.
  static WamStandardization from_tensors(const std::map<std::string, strata::Tensor<float>>& tensors,
                                         bool latent, const std::string& where);
};

// video: fit_video_standardizer(cache, split.prior); the rest fitted on the training episodes' clips. lam: the cache's LAM name whose Z*
// is the latent target, empty for the baseline (no latent statistics).
WamStandardization fit_wam_standardization(const FeatureCache& cache, const WamSplit& split, const WamClipSpec& spec,
                                           const std::string& lam);

// One batch: the model's inputs at the drawn (s, τ), the targets of L_wam and
// the clean standardized x^act, x^lat (targets.x_act, targets.x_lat) they came from.
struct WamBatch {
  WamInputs<float> inputs;
  WamTargets<float> targets;
  strata::Tensor<float> v_plus;  // [B, T, Nv, Cv] the clean standardized future (for decoded estimates)
};

struct WamDataOptions {
  WamClipSpec spec;          // k, H, future offsets
  std::string lam;           // the cache's LAM name; empty: the baseline (no latent tokens)
  double holdout_fraction = 0.1;
  uint64_t split_seed = 0;
};

class WamClipSource {
 public:
  // Checks that the cache fits the model (Nv, Cv, L, 32, k, H, T, tasks) and
  // that `lam` is in the cache; throws std::runtime_error saying what differs.
  // The source reads `cache` in place: the cache must outlive it.
  WamClipSource(const FeatureCache& cache, const WamConfig& model, const WamDataOptions& options);

  const WamSplit& split() const { return split_; }
  const std::vector<WamClipIndex>& train() const { return train_; }
  const std::vector<WamClipIndex>& held_out() const { return held_out_; }
  const WamStandardization& standardization() const { return stats_; }
  const WamDataOptions& options() const { return options_; }
  const WamConfig& model() const { return model_; }
  const FeatureCache& cache() const { return *cache_; }

  // clips[idx[i]] for each i, standardized, noised with the draw of (seed, step).
  WamBatch batch(const std::vector<WamClipIndex>& clips, const std::vector<int64_t>& idx, uint64_t seed,
                 int64_t step) const;

 private:
  const FeatureCache* cache_;
  WamConfig model_;
  WamDataOptions options_;
  WamSplit split_;
  std::vector<WamClipIndex> train_, held_out_;
  WamStandardization stats_;
};

// ---------------------------------------------------------------- inline definitions

namespace wam_data_detail {

inline std::string str(int64_t v) { return std::to_string(v); }

// A uniform draw per (seed, episode), independent of the other episodes (the
// LAM's split rule, lam_data.hpp: a held-out set that does not move when
// episodes are added elsewhere).
inline double split_key(uint64_t seed, int64_t episode) {
  return strata::Generator(seed).uniform_at(0, static_cast<uint64_t>(episode));
}

inline const CachedEpisode& episode_at(const FeatureCache& cache, int64_t e, const char* who) {
  const auto n = static_cast<int64_t>(cache.episodes().size());
  if (e < 0 || e >= n)
    throw std::out_of_range(std::string(who) + ": episode " + str(e) + " outside the cache's [0, " + str(n) + ")");
  return cache.episodes()[static_cast<std::size_t>(e)];
}

inline std::string names(const std::vector<std::string>& v) {
  if (v.empty()) return "none";
  std::string out;
  for (const auto& n : v) out += (out.empty() ? "'" : ", '") + n + "'";
  return out;
}

inline void require_lam(const FeatureCache& cache, const std::string& lam, const char* who) {
  if (!cache.has_lam(lam))
    throw std::runtime_error(std::string(who) + ": the feature cache has no latent actions of LAM '" + lam +
                             "' (it holds " + names(cache.lam_names()) +
                             "); rebuild the cache with that encoder or name one it holds");
}

// Row r of x [N, ...] into out + i·row (row = numel / N).
inline void copy_row(const strata::Tensor<float>& x, int64_t r, float* out) {
  const int64_t row = x.numel() / x.size(0);
  std::copy_n(x.data() + r * row, row, out);
}

// The validated clip list entries of idx.
inline std::vector<const WamClipIndex*> pick(const std::vector<WamClipIndex>& clips, const std::vector<int64_t>& idx,
                                             const char* who) {
  if (idx.empty()) throw std::invalid_argument(std::string(who) + ": a batch needs at least one clip");
  std::vector<const WamClipIndex*> out;
  out.reserve(idx.size());
  for (int64_t i : idx) {
    if (i < 0 || i >= static_cast<int64_t>(clips.size()))
      throw std::out_of_range(std::string(who) + ": clip " + str(i) + " of " + str(static_cast<int64_t>(clips.size())));
    out.push_back(&clips[static_cast<std::size_t>(i)]);
  }
  return out;
}

}  // namespace wam_data_detail

inline WamSplit wam_split(const FeatureCache& cache, double holdout_fraction, uint64_t split_seed) {
  if (!(holdout_fraction >= 0 && holdout_fraction < 1))
    throw std::invalid_argument("wam_split: holdout_fraction must be in [0, 1), got " +
                                std::to_string(holdout_fraction));
  std::vector<std::pair<double, int64_t>> robot;
  WamSplit s;
  for (int64_t e = 0; e < static_cast<int64_t>(cache.episodes().size()); ++e) {
    if (cache.episodes()[static_cast<std::size_t>(e)].is_robot())
      robot.emplace_back(wam_data_detail::split_key(split_seed, e), e);
    else
      s.prior.push_back(e);
  }
  std::sort(robot.begin(), robot.end());
  const auto n = static_cast<int64_t>(robot.size());
  int64_t held = static_cast<int64_t>(std::llround(holdout_fraction * static_cast<double>(n)));
  if (holdout_fraction > 0 && n >= 2) held = std::max<int64_t>(held, 1);
  held = std::max<int64_t>(0, std::min(held, n - 1));  // keep at least one training episode
  for (int64_t i = 0; i < n; ++i) (i < held ? s.held_out : s.train).push_back(robot[static_cast<std::size_t>(i)].second);
  std::sort(s.train.begin(), s.train.end());
  std::sort(s.held_out.begin(), s.held_out.end());
  // The prior sees the training demos' frames (not their actions), never a held-out demo's.
  s.prior.insert(s.prior.end(), s.train.begin(), s.train.end());
  std::sort(s.prior.begin(), s.prior.end());
  return s;
}

inline void check_video_fit(const FeatureCache& cache, const WamConfig& model, const WamClipSpec& spec,
                            const std::string& where) {
  using wam_data_detail::str;
  const FeatureCacheInfo& in = cache.info();
  if (in.grid_h != model.grid_h || in.grid_w != model.grid_w)
    throw std::runtime_error(where + ": the feature cache's E_v grid is " + str(in.grid_h) + "x" + str(in.grid_w) +
                             " tokens per frame, the WamConfig's grid_h x grid_w is " + str(model.grid_h) + "x" +
                             str(model.grid_w) + "; set the config's grid to the cache's");
  if (in.channels != model.video_channels)
    throw std::runtime_error(where + ": the feature cache's E_v tokens have " + str(in.channels) +
                             " channels, the WamConfig's video_channels is " + str(model.video_channels));
  spec.validate();
  const auto t = static_cast<int64_t>(spec.future_offsets.size());
  if (t != model.future_frames)
    throw std::runtime_error(where + ": the clip spec has " + str(t) + " future frames (offsets), the WamConfig's " +
                             "future_frames is " + str(model.future_frames));
}

inline std::vector<WamClipIndex> wam_cache_clips(const FeatureCache& cache, const std::vector<int64_t>& episodes,
                                                 const WamClipSpec& spec) {
  std::vector<WamClipIndex> out;
  for (int64_t e : episodes) {
    const CachedEpisode& ep = wam_data_detail::episode_at(cache, e, "wam_cache_clips");
    std::vector<WamClipIndex> c = wam_clips(ep.num_frames(), e, spec);
    out.insert(out.end(), c.begin(), c.end());
  }
  return out;
}

inline WamVideoClips gather_wam_video(const FeatureCache& cache, const std::vector<WamClipIndex>& clips,
                                      const std::vector<int64_t>& idx, const Standardizer<float>& video) {
  const std::vector<const WamClipIndex*> picked = wam_data_detail::pick(clips, idx, "gather_wam_video");
  const auto B = static_cast<int64_t>(picked.size());
  const int64_t Nv = cache.info().grid_h * cache.info().grid_w, Cv = cache.info().channels;
  const auto T = static_cast<int64_t>(picked[0]->future.size());
  WamVideoClips out;
  strata::Tensor<float> v0 = strata::empty<float>({B, Nv, Cv}), vp = strata::empty<float>({B, T, Nv, Cv});
  out.task = strata::Tensor<int64_t>(strata::Shape{B});
  for (int64_t b = 0; b < B; ++b) {
    const WamClipIndex& c = *picked[static_cast<std::size_t>(b)];
    const CachedEpisode& ep = wam_data_detail::episode_at(cache, c.episode, "gather_wam_video");
    if (static_cast<int64_t>(c.future.size()) != T)
      throw std::invalid_argument("gather_wam_video: clips of one batch must have one number of future frames");
    const strata::Tensor<float> v = ep.video.contiguous();  // [frames, Nv, Cv]
    wam_data_detail::copy_row(v, c.t, v0.data() + b * Nv * Cv);
    for (int64_t f = 0; f < T; ++f)
      wam_data_detail::copy_row(v, c.future[static_cast<std::size_t>(f)], vp.data() + (b * T + f) * Nv * Cv);
    // Action-free video has no task (the prior leaves the embedder untrained, video_prior.hpp).
    out.task.data()[b] = ep.is_robot() ? ep.task : 0;
  }
  out.v0 = video.transform(v0).contiguous();
  out.v_plus = video.transform(vp).contiguous();
  return out;
}

inline Standardizer<float> fit_video_standardizer(const FeatureCache& cache, const std::vector<int64_t>& episodes) {
  std::vector<strata::Tensor<float>> frames;
  for (int64_t e : episodes) {
    const CachedEpisode& ep = wam_data_detail::episode_at(cache, e, "fit_video_standardizer");
    if (ep.num_frames() > 0) frames.push_back(ep.video);
  }
  if (frames.empty())
    throw std::runtime_error("fit_video_standardizer: no frames to fit the video statistics on (" +
                             std::to_string(episodes.size()) + " episodes given)");
  return Standardizer<float>::fit(strata::cat(frames, 0), 1);  // [frames, Nv, Cv] -> per channel [Cv]
}

inline std::vector<std::pair<std::string, strata::Tensor<float>>> WamStandardization::named_tensors() const {
  std::vector<std::pair<std::string, strata::Tensor<float>>> out;
  auto add = [&out](const std::string& name, const Standardizer<float>& s) {
    for (auto& [k, t] : s.named_tensors()) out.emplace_back(name + "." + k, t);
  };
  add("video", video);
  if (latent.fitted()) add("latent", latent);
  add("action", action);
  add("proprio", proprio);
  return out;
}

inline WamStandardization WamStandardization::from_tensors(const std::map<std::string, strata::Tensor<float>>& tensors,
                                                           bool latent, const std::string& where) {
  // Each stream's statistics have the rank of its feature dims (standardizer.hpp).
  auto read = [&](const std::string& name, int64_t rank) {
    auto get = [&](const std::string& key) -> const strata::Tensor<float>& {
      auto it = tensors.find(name + "." + key);
      if (it == tensors.end())
        throw std::runtime_error(where + ": missing standardization tensor '" + name + "." + key +
                                 "' (the " + name + " statistics were not saved with this model)");
      if (!it->second.defined() || it->second.ndim() != rank)
        throw std::runtime_error(where + ": standardization tensor '" + name + "." + key + "' must have " +
                                 std::to_string(rank) + " dimension(s), got " +
                                 (it->second.defined() ? it->second.shape().str() : std::string("undefined")));
      return it->second;
    };
    try {
      return Standardizer<float>::from_tensors(get("mean"), get("std"), where + ": " + name);
    } catch (const std::invalid_argument& e) {
      throw std::runtime_error(e.what());
    }
  };
  WamStandardization s;
  s.video = read("video", 1);
  if (latent) {
    s.latent = read("latent", 2);
  } else if (tensors.count("latent.mean") || tensors.count("latent.std")) {
    throw std::runtime_error(where + ": latent statistics present for a model without latent tokens (the "
                             "baseline); were these saved with a latent-action model?");
  }
  s.action = read("action", 1);
  s.proprio = read("proprio", 1);
  return s;
}

inline WamStandardization fit_wam_standardization(const FeatureCache& cache, const WamSplit& split,
                                                  const WamClipSpec& spec, const std::string& lam) {
  using wam_data_detail::str;
  spec.validate();
  if (split.train.empty())
    throw std::runtime_error("fit_wam_standardization: no training episodes to fit the statistics on");
  if (!lam.empty()) {
    wam_data_detail::require_lam(cache, lam, "fit_wam_standardization");
    if (cache.info().k != spec.k)
      throw std::runtime_error("fit_wam_standardization: the cache's Z* has stride k = " + str(cache.info().k) +
                               ", the clip spec's k is " + str(spec.k));
  }
  WamStandardization s;
  s.video = fit_video_standardizer(cache, split.prior);
  // One row per training clip, as the batches see them (so a frame counts
  // once per clip it anchors, and an action row once per chunk it is in).
  const std::vector<WamClipIndex> clips = wam_cache_clips(cache, split.train, spec);
  const auto N = static_cast<int64_t>(clips.size());
  const int64_t H = spec.horizon;
  strata::Tensor<float> actions = strata::empty<float>({N, H, 4}), mask = strata::empty<float>({N * H});
  strata::Tensor<float> q = strata::empty<float>({N, 4});
  strata::Tensor<float> z;
  if (!lam.empty()) z = strata::empty<float>({N, cache.info().latent_tokens, cache.info().latent_dim});
  for (int64_t n = 0; n < N; ++n) {
    const WamClipIndex& c = clips[static_cast<std::size_t>(n)];
    const CachedEpisode& ep = cache.episodes()[static_cast<std::size_t>(c.episode)];
    const WamChunk chunk = wam_chunk(ep.actions, c.t, spec);
    std::copy_n(chunk.actions.data(), H * 4, actions.data() + n * H * 4);
    std::copy_n(chunk.mask.data(), H, mask.data() + n * H);
    wam_data_detail::copy_row(ep.proprio.contiguous(), c.t, q.data() + n * 4);
    if (z.defined()) wam_data_detail::copy_row(ep.latents.at(lam).contiguous(), c.t, z.data() + n * z.numel() / N);
  }
  // Padded steps are masked out of the loss (they remain inputs) -- and out of
  // the statistics: hold padding is not a recorded action.
  s.action = Standardizer<float>::fit(actions, 1, mask);  // per dimension [4]
  s.proprio = Standardizer<float>::fit(q, 1);             // per dimension [4]
  if (z.defined()) s.latent = Standardizer<float>::fit(z, 2);  // per element [L, 32]
  return s;
}

inline WamClipSource::WamClipSource(const FeatureCache& cache, const WamConfig& model, const WamDataOptions& options)
    : cache_(&cache), model_(model), options_(options) {
  using wam_data_detail::str;
  const std::string who = "WamClipSource";
  model_.validate();
  check_video_fit(cache, model_, options_.spec, who);
  const FeatureCacheInfo& in = cache.info();
  if (options_.spec.k != in.k)
    throw std::runtime_error(who + ": the feature cache's Z* has stride k = " + str(in.k) + ", the clip spec's k is " +
                             str(options_.spec.k) + "; use the cache's k or rebuild the cache");
  if (options_.spec.horizon != model_.horizon)
    throw std::runtime_error(who + ": the clip spec's horizon H is " + str(options_.spec.horizon) +
                             ", the WamConfig's horizon is " + str(model_.horizon));
  if (model_.action_dim != 4 || model_.proprio_dim != 4)
    throw std::runtime_error(who + ": the cache's actions and proprioception have 4 dimensions, the WamConfig's "
                             "action_dim and proprio_dim are " + str(model_.action_dim) + " and " +
                             str(model_.proprio_dim));
  const bool latent = !options_.lam.empty();
  if (latent != model_.latent)
    throw std::runtime_error(who + (latent ? ": LAM '" + options_.lam + "' was named for the latent target, but the "
                                             "WamConfig has latent = false (the baseline); name no LAM for it"
                                           : std::string(": the WamConfig has latent tokens (latent = true) but no "
                                                         "LAM was named for their target Z*")));
  if (latent) {
    wam_data_detail::require_lam(cache, options_.lam, "WamClipSource");
    if (in.latent_tokens != model_.latent_tokens || in.latent_dim != model_.latent_dim)
      throw std::runtime_error(who + ": the feature cache's Z* is " + str(in.latent_tokens) + " tokens x " +
                               str(in.latent_dim) + ", the WamConfig's latent_tokens x latent_dim is " +
                               str(model_.latent_tokens) + " x " + str(model_.latent_dim));
  }
  int64_t robot = 0;
  for (int64_t e = 0; e < static_cast<int64_t>(cache.episodes().size()); ++e) {
    const CachedEpisode& ep = cache.episodes()[static_cast<std::size_t>(e)];
    if (!ep.is_robot()) continue;
    ++robot;
    const std::string at = who + ": cached robot episode " + str(e) + " (dataset episode " + str(ep.index) + ")";
    if (ep.task < 0 || ep.task >= model_.num_tasks)
      throw std::runtime_error(at + " has task " + str(ep.task) + ", outside the WamConfig's num_tasks = " +
                               str(model_.num_tasks));
    if (!ep.actions.defined() || !ep.proprio.defined() || ep.actions.ndim() != 2 || ep.actions.size(0) < 1 ||
        ep.actions.size(0) != ep.num_frames())
      throw std::runtime_error(at + " has no action row per frame");
    if (latent && !ep.latents.count(options_.lam))
      throw std::runtime_error(at + " has no Z* of LAM '" + options_.lam + "'");
  }
  if (robot == 0)
    throw std::runtime_error(who + ": the feature cache holds no robot demonstrations (" +
                             str(static_cast<int64_t>(cache.episodes().size())) +
                             " action-free episodes); the world-action model trains on demos with actions");
  split_ = wam_split(cache, options_.holdout_fraction, options_.split_seed);
  train_ = wam_cache_clips(cache, split_.train, options_.spec);
  held_out_ = wam_cache_clips(cache, split_.held_out, options_.spec);
  stats_ = fit_wam_standardization(cache, split_, options_.spec, options_.lam);
}

inline WamBatch WamClipSource::batch(const std::vector<WamClipIndex>& clips, const std::vector<int64_t>& idx,
                                     uint64_t seed, int64_t step) const {
  const std::vector<const WamClipIndex*> picked = wam_data_detail::pick(clips, idx, "WamClipSource::batch");
  const auto B = static_cast<int64_t>(picked.size());
  const int64_t H = options_.spec.horizon, L = model_.latent_tokens, D = model_.latent_dim;
  const bool latent = model_.latent;
  // Clean, standardized data.
  WamVideoClips video = gather_wam_video(*cache_, clips, idx, stats_.video);
  strata::Tensor<float> a = strata::empty<float>({B, H, 4}), mask = strata::empty<float>({B, H});
  strata::Tensor<float> q = strata::empty<float>({B, 4});
  strata::Tensor<float> z = latent ? strata::empty<float>({B, L, D}) : strata::Tensor<float>{};
  for (int64_t b = 0; b < B; ++b) {
    const WamClipIndex& c = *picked[static_cast<std::size_t>(b)];
    const CachedEpisode& ep = wam_data_detail::episode_at(*cache_, c.episode, "WamClipSource::batch");
    if (!ep.is_robot())
      throw std::invalid_argument("WamClipSource::batch: clip " + std::to_string(b) + " is from an action-free "
                                  "episode; WAM batches come from robot demonstrations (train() or held_out())");
    const WamChunk chunk = wam_chunk(ep.actions, c.t, options_.spec);
    std::copy_n(chunk.actions.data(), H * 4, a.data() + b * H * 4);
    std::copy_n(chunk.mask.data(), H, mask.data() + b * H);
    wam_data_detail::copy_row(ep.proprio.contiguous(), c.t, q.data() + b * 4);
    if (latent) wam_data_detail::copy_row(ep.latents.at(options_.lam).contiguous(), c.t, z.data() + b * L * D);
  }
  const strata::Tensor<float> x_act = stats_.action.transform(a);  // padded rows too: they are inputs
  const strata::Tensor<float> x_lat = latent ? stats_.latent.transform(z) : strata::Tensor<float>{};

  // The draw of (seed, step): s and τ independent (the paper: s ~ U[0,1] for
  // the video, one shared τ for the Action DiT), one ε per modality. ε_act
  // is drawn before ε_lat so that the baseline (no ε_lat) sees the very same
  // s, τ, ε_v and ε_act as the latent rows: a paired comparison.
  strata::Generator gen(mix_seed(seed, static_cast<uint64_t>(step)));
  const strata::Tensor<float> s = strata::rand<float>(strata::Shape{B}, gen);
  const strata::Tensor<float> tau = strata::rand<float>(strata::Shape{B}, gen);
  const strata::Tensor<float> eps_v = strata::randn<float>(video.v_plus.shape(), gen);
  const strata::Tensor<float> eps_act = strata::randn<float>(x_act.shape(), gen);
  const strata::Tensor<float> eps_lat = latent ? strata::randn<float>(x_lat.shape(), gen) : strata::Tensor<float>{};

  WamBatch out;
  // Video flow matching: V_{+,s} = (1 − s)·V_+ + s·ε_v, u_vid = ε_v − V_+; V_0 clean.
  out.inputs.v0 = video.v0;
  out.inputs.v_plus_s = flow_interpolate(video.v_plus, eps_v, s);
  out.inputs.s = s;
  out.targets.u_vid = flow_target(video.v_plus, eps_v);
  // Coupled flow: x_τ^m = (1 − τ)·x^m + τ·ε_m, u_m = ε_m − x^m, one τ for both m.
  out.inputs.x_act = flow_interpolate(x_act, eps_act, tau);
  out.targets.u_act = flow_target(x_act, eps_act);
  out.targets.x_act = x_act;
  if (latent) {
    out.inputs.x_lat = flow_interpolate(x_lat, eps_lat, tau);
    out.targets.u_lat = flow_target(x_lat, eps_lat);
    out.targets.x_lat = x_lat;
  }
  out.inputs.tau = tau;
  out.inputs.task = video.task;
  out.inputs.q = stats_.proprio.transform(q);
  out.targets.action_mask = mask;
  out.v_plus = video.v_plus;
  return out;
}

}  // namespace geolam
