#pragma once
// Held-out evaluation of a world-action model, from the feature cache alone
// (open-loop action MSE is less noisy than closed-loop success; a trained
// model should beat a mean predictor and itself with C^t shuffled across
// samples, or it has not learned to read the visual context):
//
//   action_mse                    open loop: from the clip's anchor, ℓ and q,
//                                 N Euler steps of the coupled flow (the
//                                 deployed sampler, world_action_model.hpp)
//                                 from fixed Gaussian noise; squared error of
//                                 the τ = 0 action state against the
//                                 demonstrated chunk, standardized units,
//                                 valid (recorded) steps only
//   action_mse_shuffled_context   the same noise, ℓ and q, but each sample reads
//                                 another sample's C^t (a derangement within
//                                 the evaluated chunk): how much the chunk
//                                 depends on the visual context
//   mean_predictor_mse            predicting the training mean, i.e. 0 after
//                                 standardization: the MSE of the zero chunk
//   vid, lat, act                 the flow-matching losses L_vid, L_lat, L_act
//                                 of the paper's L_wam on the held-out clips
//                                 at one fixed (s, τ, ε) draw (step 0 of
//                                 `seed`), so successive evaluations compare
//
// Everything is a function of (model, clips, max_clips, euler_steps, seed).
#include <algorithm>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_loss.hpp"
#include "geolam/wam/world_action_model.hpp"

namespace geolam {

struct WamEval {
  double action_mse = std::numeric_limits<double>::quiet_NaN();
  double action_mse_shuffled_context = action_mse;
  double mean_predictor_mse = action_mse;
  double vid = action_mse, lat = action_mse, act = action_mse;  // lat NaN for the baseline
  int64_t clips = 0;                                            // clips evaluated (0: nothing held out)
};

namespace wam_eval_detail {

inline constexpr int64_t kChunk = 64;  // clips per forward pass (bounds the memory of the small preset)

// ctx with sample b reading the C^t of sample perm[b].
template <class T>
AnchorContext<T> permute_context(const AnchorContext<T>& ctx, const std::vector<int64_t>& perm) {
  const strata::Tensor<int64_t> index =
      strata::from_vector<int64_t>(perm, strata::Shape{static_cast<int64_t>(perm.size())});
  AnchorContext<T> out;
  for (const LayerKV<T>& l : ctx.layers)
    out.layers.push_back({strata::index_select(l.keys, 0, index).contiguous(),
                          strata::index_select(l.values, 0, index).contiguous()});
  return out;
}

// A derangement of [0, n) for n >= 2 (a seeded order, each position reading
// the next one in it), the identity for n < 2.
inline std::vector<int64_t> derangement(int64_t n, uint64_t seed, int64_t stream) {
  std::vector<int64_t> p(static_cast<std::size_t>(n));
  for (int64_t i = 0; i < n; ++i) p[static_cast<std::size_t>(i)] = i;
  if (n < 2) return p;
  const std::vector<int64_t> order =
      strata::train::Sampler(n, {.batch_size = 1, .shuffle = true, .seed = seed}).permutation(stream);
  for (int64_t j = 0; j < n; ++j)
    p[static_cast<std::size_t>(order[static_cast<std::size_t>(j)])] = order[static_cast<std::size_t>((j + 1) % n)];
  return p;
}

// Σ over valid steps of (a − b)² (b undefined: of a²), and the count of valid elements.
inline void masked_sq_sum(const strata::Tensor<float>& a, const strata::Tensor<float>& b,
                          const strata::Tensor<float>& mask, double& sum, double& count) {
  const strata::Tensor<float> x = a.contiguous(), m = mask.contiguous();
  const strata::Tensor<float> y = b.defined() ? b.contiguous() : strata::Tensor<float>{};
  const int64_t rows = m.numel(), per = x.numel() / std::max<int64_t>(rows, 1);
  for (int64_t r = 0; r < rows; ++r) {
    if (!(m.data()[r] > 0.0f)) continue;
    for (int64_t j = 0; j < per; ++j) {
      const double d = static_cast<double>(x.data()[r * per + j]) - (y.defined() ? y.data()[r * per + j] : 0.0);
      sum += d * d;
    }
    count += static_cast<double>(per);
  }
}

}  // namespace wam_eval_detail

// Evaluates `model` on at most max_clips of `clips` (a seeded subset when
// there are more, in a seeded order) of `data`, e.g. data.held_out(). euler_steps: the
// sampler's N; seed: the subset, the flow draw, the sampling noise and the
// context shuffle. Builds no graph; the model's weights are used as they are
// (the trainer swaps the EMA weights in first).
inline WamEval evaluate_wam(const WorldActionModel<float>& model, const WamClipSource& data,
                            const std::vector<WamClipIndex>& clips, int64_t max_clips, int64_t euler_steps,
                            uint64_t seed) {
  namespace detail = wam_eval_detail;
  using strata::Tensor;
  if (max_clips < 0) throw std::invalid_argument("evaluate_wam: max_clips must be >= 0, got " + std::to_string(max_clips));
  if (euler_steps < 1)
    throw std::invalid_argument("evaluate_wam: euler_steps must be >= 1, got " + std::to_string(euler_steps));
  WamEval out;
  const int64_t n = static_cast<int64_t>(clips.size());
  if (n == 0 || max_clips == 0) return out;
  // A seeded order even when every clip is taken: the context shuffle pairs
  // samples of one chunk, and neighbouring clips of one demo look alike.
  std::vector<int64_t> idx = strata::train::Sampler(n, {.batch_size = 1, .shuffle = true, .seed = seed}).permutation(0);
  idx.resize(static_cast<std::size_t>(std::min(n, max_clips)));
  const WamConfig& cfg = model.config();
  strata::NoGradGuard no_grad;
  strata::Generator noise(seed);
  double own = 0, shuffled = 0, zero = 0, valid = 0;  // sums of squares over valid action elements
  double vid = 0, lat = 0, act = 0, samples = 0, act_steps = 0;
  const int64_t chunks = (static_cast<int64_t>(idx.size()) + detail::kChunk - 1) / detail::kChunk;
  for (int64_t c = 0; c < chunks; ++c) {
    const auto lo = static_cast<std::ptrdiff_t>(c * detail::kChunk);
    const auto hi = static_cast<std::ptrdiff_t>(std::min<int64_t>((c + 1) * detail::kChunk, idx.size()));
    const std::vector<int64_t> part(idx.begin() + lo, idx.begin() + hi);
    const int64_t B = static_cast<int64_t>(part.size());
    const WamBatch b = data.batch(clips, part, seed, 0);
    const WamInputs<float>& in = b.inputs;

    // Flow losses at the fixed draw; L_vid and L_lat have equal element counts
    // per sample, L_act is weighted by its valid steps.
    const WamPrediction<float> p = model.forward(in);
    const WamLosses<float> l = wam_loss(cfg, p.u_vid, p.u_lat, p.u_act, b.targets);
    double steps_here = 0;
    const Tensor<float> m = b.targets.action_mask.contiguous();
    for (int64_t i = 0; i < m.numel(); ++i) steps_here += m.data()[i] > 0.0f ? 1.0 : 0.0;
    vid += static_cast<double>(l.vid.item()) * static_cast<double>(B);
    if (cfg.latent) lat += static_cast<double>(l.lat.item()) * static_cast<double>(B);
    act += static_cast<double>(l.act.item()) * steps_here;
    samples += static_cast<double>(B);
    act_steps += steps_here;

    // The clean standardized chunk [B, H, 4] the sampler should reach.
    const Tensor<float>& x_act = b.targets.x_act;
    const Tensor<float> eps_lat =
        cfg.latent ? strata::randn<float>(strata::Shape{B, cfg.latent_tokens, cfg.latent_dim}, noise) : Tensor<float>{};
    const Tensor<float> eps_act = strata::randn<float>(strata::Shape{B, cfg.horizon, cfg.action_dim}, noise);
    const AnchorContext<float> ctx = model.video->anchor(in.v0, in.task);
    const WamSample<float> s_own = model.sample(ctx, in.task, in.q, eps_lat, eps_act, euler_steps);
    const WamSample<float> s_shuf = model.sample(detail::permute_context(ctx, detail::derangement(B, seed, c)), in.task,
                                                 in.q, eps_lat, eps_act, euler_steps);
    double count = 0;
    detail::masked_sq_sum(s_own.actions, x_act, m, own, count);
    valid += count;
    count = 0;
    detail::masked_sq_sum(s_shuf.actions, x_act, m, shuffled, count);
    count = 0;
    detail::masked_sq_sum(x_act, Tensor<float>{}, m, zero, count);
  }
  out.clips = static_cast<int64_t>(idx.size());
  if (valid > 0) {
    out.action_mse = own / valid;
    out.action_mse_shuffled_context = shuffled / valid;
    out.mean_predictor_mse = zero / valid;
  }
  out.vid = vid / samples;
  if (cfg.latent) out.lat = lat / samples;
  if (act_steps > 0) out.act = act / act_steps;
  return out;
}

}  // namespace geolam
