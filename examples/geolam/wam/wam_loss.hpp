#pragma once
// The world-action model's objective (paper, "Coupled Transition–Control Flow"):
//   L_wam = λ_vid·L_vid + λ_lat·L_lat + λ_act·L_act,
//   L_m = Σ_valid ‖û_m − u_m‖² / #valid elements        ("over valid tokens")
// "Padded steps are masked": action steps past the end of a demonstration
// (hold padding, WamChunk::mask = 0) count neither in the sum nor in the
// count. The padded steps still enter the model as inputs (wam_clips.hpp),
// so only their targets and predictions are left out here.
//
// Gradient routing follows from the graph, not from detaching: û_vid depends
// on the Video DiT only, so L_vid updates only it; û_lat and û_act read C^t,
// so L_lat and L_act update both DiTs ("All three losses update the Video
// DiT, with the latter two propagating through C^t").
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "wam_config.hpp"

namespace geolam {

template <class T>
struct WamTargets {
  strata::Tensor<T> u_vid;        // [B, T, Nv, Cv]  ε_v − V_+
  strata::Tensor<T> u_lat;        // [B, L, 32]      ε_lat − x^lat (undefined for the baseline)
  strata::Tensor<T> u_act;        // [B, H, 4]       ε_act − x^act
  strata::Tensor<T> action_mask;  // [B, H]          1 = recorded step, 0 = padding
  // The clean standardized data the velocities were made from, what sampling
  // (τ = 1 -> 0) should reach. wam_loss does not read them; evaluation does,
  // so it need not recover x = x_τ − τ·u (exact only up to rounding).
  strata::Tensor<T> x_lat;        // [B, L, 32]      x^lat = standardized Z* (undefined for the baseline)
  strata::Tensor<T> x_act;        // [B, H, 4]       x^act = standardized action chunk, padded rows included
};

template <class T>
struct WamLosses {
  strata::Tensor<T> total, vid, lat, act;  // scalars; lat undefined for the baseline
};

// pred, target: [B, ...]; mask (optional): [B, K] over the first dims after
// the batch (> 0 = valid), broadcast over the rest -> Σ_valid (pred − target)² / #valid elements
template <class T>
strata::Tensor<T> masked_mse(const strata::Tensor<T>& pred, const strata::Tensor<T>& target,
                             const strata::Tensor<T>& mask = {}) {
  if (!pred.defined() || !target.defined() || pred.shape() != target.shape())
    throw std::invalid_argument("masked_mse: prediction " + (pred.defined() ? pred.shape().str() : std::string("?")) +
                                " and target " + (target.defined() ? target.shape().str() : std::string("?")) +
                                " must have one shape");
  const strata::Tensor<T> d = strata::sub(pred, target);
  if (!mask.defined()) return strata::mean(strata::mul(d, d));
  if (mask.ndim() != 2 || pred.ndim() < 2 || mask.size(0) != pred.size(0) || mask.size(1) != pred.size(1))
    throw std::invalid_argument("masked_mse: expected the mask as [" + std::to_string(pred.size(0)) + ", " +
                                std::to_string(pred.ndim() >= 2 ? pred.size(1) : 0) + "] for a prediction of shape " +
                                pred.shape().str() + ", got " + mask.shape().str());
  std::vector<int64_t> shape{mask.size(0), mask.size(1)};
  for (int64_t i = 2; i < pred.ndim(); ++i) shape.push_back(1);
  const double per_entry = static_cast<double>(pred.numel() / (pred.size(0) * pred.size(1)));
  const strata::Tensor<T> mc = mask.contiguous();
  double valid = 0;
  for (int64_t i = 0; i < mc.numel(); ++i) valid += mc.data()[i] > T(0) ? 1.0 : 0.0;
  // The difference is selected before squaring (where(), not a product), so
  // a padded step's target, even a non-finite one, reaches neither the loss
  // nor, as 0·inf, the gradient.
  const strata::Tensor<T> kept = strata::where(strata::gt(mc.reshape(shape), T(0)), d, strata::zeros_like(d));
  const strata::Tensor<T> total = strata::sum(strata::mul(kept, kept));
  if (valid <= 0) return strata::mul(total, strata::scalar<T>(T(0)));  // nothing valid: zero, in the graph
  return strata::div(total, strata::scalar<T>(static_cast<T>(valid * per_entry)));
}

// L_wam = λ_vid·L_vid + λ_lat·L_lat + λ_act·L_act with the config's weights. pred_* as the model returns them.
template <class T>
WamLosses<T> wam_loss(const WamConfig& cfg, const strata::Tensor<T>& u_vid_hat, const strata::Tensor<T>& u_lat_hat,
                      const strata::Tensor<T>& u_act_hat, const WamTargets<T>& target) {
  WamLosses<T> l;
  l.vid = masked_mse(u_vid_hat, target.u_vid);
  l.act = masked_mse(u_act_hat, target.u_act, target.action_mask);
  l.total = strata::add(strata::mul(l.vid, strata::scalar<T>(static_cast<T>(cfg.lambda_vid))),
                        strata::mul(l.act, strata::scalar<T>(static_cast<T>(cfg.lambda_act))));
  if (cfg.latent) {
    l.lat = masked_mse(u_lat_hat, target.u_lat);
    l.total = strata::add(l.total, strata::mul(l.lat, strata::scalar<T>(static_cast<T>(cfg.lambda_lat))));
  }
  return l;
}

}  // namespace geolam
