#pragma once
// Training data of the state-conditioned rows (state_action_model.hpp): the
// WAM's demonstrations, split, clips and action statistics (wam_data.hpp,
// wam_clips.hpp), with the privileged state of the anchor frame
// (privileged_state.hpp) in place of its E_v tokens.
//
//   split       wam_split: the same training and held-out demos as the WAM rows
//   clips       wam_cache_clips: one per anchor frame t, the chunk of rows
//               t .. t+H−1 with hold padding and its mask
//   statistics  actions and q exactly as the WAM's (fit_wam_standardization);
//               the state per dimension over the training demos' frames
//   noise       τ ~ U[0,1] and ε_act from mix_seed(seed, step), so a batch is
//               a function of (clips, seed, step) and resume is bitwise
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/data/standardizer.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/flow_matching.hpp"
#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/state_action_model.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/world/robot_scene.hpp"

namespace geolam {

struct StateStandardization {
  Standardizer<float> state;    // [kStateDim]
  Standardizer<float> action;   // [4]
  Standardizer<float> proprio;  // [4]

  // {"state.mean", "state.std", "action.mean", ..., "proprio.std"}
  std::vector<std::pair<std::string, strata::Tensor<float>>> named_tensors() const {
    std::vector<std::pair<std::string, strata::Tensor<float>>> out;
    for (const auto& [name, s] : {std::pair<const char*, const Standardizer<float>*>{"state", &state},
                                  {"action", &action},
                                  {"proprio", &proprio}})
      for (auto& [k, t] : s->named_tensors()) out.emplace_back(std::string(name) + "." + k, t);
    return out;
  }
};

class StateClipSource {
 public:
  // states: privileged_states(cache, dataset), one per cache episode. The
  // source reads both in place: they must outlive it.
  StateClipSource(const FeatureCache& cache, const std::vector<strata::Tensor<float>>& states, const WamClipSpec& spec,
                  double holdout_fraction, uint64_t split_seed)
      : cache_(&cache), states_(&states), spec_(spec) {
    const std::string who = "StateClipSource";
    spec_.validate();
    if (states.size() != cache.episodes().size())
      throw std::runtime_error(who + ": " + std::to_string(states.size()) + " state tensors for " +
                               std::to_string(cache.episodes().size()) + " cached episodes");
    for (std::size_t e = 0; e < states.size(); ++e) {
      const CachedEpisode& c = cache.episodes()[e];
      if (!c.is_robot()) continue;
      const strata::Tensor<float>& s = states[e];
      if (!s.defined() || s.ndim() != 2 || s.size(0) != c.num_frames() || s.size(1) != kStateDim)
        throw std::runtime_error(who + ": cached robot episode " + std::to_string(e) + " needs states [" +
                                 std::to_string(c.num_frames()) + ", " + std::to_string(kStateDim) + "]");
      if (!s.is_contiguous()) throw std::runtime_error(who + ": the state tensors must be contiguous");
    }
    split_ = wam_split(cache, holdout_fraction, split_seed);
    if (split_.train.empty()) throw std::runtime_error(who + ": the feature cache holds no robot demonstrations");
    train_ = wam_cache_clips(cache, split_.train, spec_);
    held_out_ = wam_cache_clips(cache, split_.held_out, spec_);
    const WamStandardization w = fit_wam_standardization(cache, split_, spec_, "");
    stats_.action = w.action;
    stats_.proprio = w.proprio;
    std::vector<strata::Tensor<float>> rows;
    for (int64_t e : split_.train) rows.push_back(states[static_cast<std::size_t>(e)]);
    stats_.state = Standardizer<float>::fit(strata::cat(rows, 0), 1);  // per dimension [kStateDim]
  }

  const WamSplit& split() const { return split_; }
  const std::vector<WamClipIndex>& train() const { return train_; }
  const std::vector<WamClipIndex>& held_out() const { return held_out_; }
  const StateStandardization& standardization() const { return stats_; }
  const WamClipSpec& spec() const { return spec_; }

  // clips[idx[i]] for each i, standardized, with the flow noise of (seed, step).
  StateBatch<float> batch(const std::vector<WamClipIndex>& clips, const std::vector<int64_t>& idx, uint64_t seed,
                          int64_t step) const {
    if (idx.empty()) throw std::invalid_argument("StateClipSource::batch: a batch needs at least one clip");
    const auto B = static_cast<int64_t>(idx.size());
    const int64_t H = spec_.horizon;
    strata::Tensor<float> s = strata::empty<float>({B, kStateDim}), q = strata::empty<float>({B, 4});
    strata::Tensor<float> a = strata::empty<float>({B, H, 4}), mask = strata::empty<float>({B, H});
    StateBatch<float> out;
    out.task = strata::Tensor<int64_t>(strata::Shape{B});
    for (int64_t b = 0; b < B; ++b) {
      const int64_t i = idx[static_cast<std::size_t>(b)];
      if (i < 0 || i >= static_cast<int64_t>(clips.size()))
        throw std::out_of_range("StateClipSource::batch: clip " + std::to_string(i) + " of " +
                                std::to_string(clips.size()));
      const WamClipIndex& c = clips[static_cast<std::size_t>(i)];
      const CachedEpisode& ep = cache_->episodes().at(static_cast<std::size_t>(c.episode));
      const WamChunk chunk = wam_chunk(ep.actions, c.t, spec_);
      std::copy_n(chunk.actions.data(), H * 4, a.data() + b * H * 4);
      std::copy_n(chunk.mask.data(), H, mask.data() + b * H);
      std::copy_n(ep.proprio.contiguous().data() + c.t * 4, 4, q.data() + b * 4);
      std::copy_n((*states_)[static_cast<std::size_t>(c.episode)].data() + c.t * kStateDim, kStateDim,
                  s.data() + b * kStateDim);
      out.task.data()[b] = ep.task;
    }
    out.state = stats_.state.transform(s).contiguous();
    out.q = stats_.proprio.transform(q).contiguous();
    out.x_act = stats_.action.transform(a).contiguous();
    out.action_mask = mask;
    strata::Generator gen(mix_seed(seed, static_cast<uint64_t>(step)));
    out.tau = strata::rand<float>(strata::Shape{B}, gen);
    const strata::Tensor<float> eps = strata::randn<float>(out.x_act.shape(), gen);
    out.x_tau = flow_interpolate(out.x_act, eps, out.tau);
    out.u_act = flow_target(out.x_act, eps);
    return out;
  }

 private:
  const FeatureCache* cache_;
  const std::vector<strata::Tensor<float>>* states_;
  WamClipSpec spec_;
  WamSplit split_;
  std::vector<WamClipIndex> train_, held_out_;
  StateStandardization stats_;
};

}  // namespace geolam
