#pragma once
// The world-action model: the Video DiT and the Action DiT (Figure "wam").
//
// Training (forward): one joint pass of the Video DiT over [V_0 ; V_{+,s}]
// gives û_vid and, in the same graph, C^t; the Action DiT reads that C^t and
// predicts û_lat and û_act at the shared τ. wam_loss() (wam_loss.hpp) turns
// the three into L_wam.
//
// Inference (sample): "The Video DiT performs one fixed-clean-time anchor
// pass to populate C^t. [...] Starting from Gaussian latent-action and action
// variables, we reuse this cache while integrating the coupled flow from τ = 1
// to τ = 0." The two modalities are integrated as one state with
// euler_integrate (flow_matching.hpp: N steps, dt = −1/N, as openpi). The
// result is still standardized; inverting the action standardization is the
// caller's (it owns the statistics). The future stream is never run.
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "action_dit.hpp"
#include "flow_matching.hpp"
#include "video_dit.hpp"
#include "wam_config.hpp"

namespace geolam {

template <class T>
struct WamInputs {
  strata::Tensor<T> v0;        // [B, Nv, Cv]    standardized E_v tokens of I^t (clean)
  strata::Tensor<T> v_plus_s;  // [B, T, Nv, Cv] (1 − s)·V_+ + s·ε_v
  strata::Tensor<T> s;         // [B]            video flow time
  strata::Tensor<T> x_lat;     // [B, L, 32]     (1 − τ)·Z* + τ·ε_lat (undefined for the baseline)
  strata::Tensor<T> x_act;     // [B, H, 4]      (1 − τ)·A + τ·ε_act
  strata::Tensor<T> tau;       // [B]            action flow time, shared by both modalities
  strata::Tensor<int64_t> task;  // [B]          ℓ
  strata::Tensor<T> q;         // [B, 4]         standardized proprioception
};

template <class T>
struct WamPrediction {
  strata::Tensor<T> u_vid, u_lat, u_act;  // [B, T, Nv, Cv], [B, L, 32] (or undefined), [B, H, 4]
  AnchorContext<T> context;               // C^t of the joint pass
};

template <class T>
struct WamSample {
  strata::Tensor<T> latent;   // [B, L, 32] at τ = 0, standardized: the online transition estimate (undefined for the baseline)
  strata::Tensor<T> actions;  // [B, H, 4] at τ = 0, standardized
};

template <class T = float>
class WorldActionModel : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<VideoDiT<T>> video;
  std::shared_ptr<ActionDiT<T>> action;

  WorldActionModel(const WamConfig& cfg, strata::Generator& gen) : cfg_(cfg) {
    cfg_.validate();
    video = this->register_module("video_dit", std::make_shared<VideoDiT<T>>(cfg_, gen));
    action = this->register_module("action_dit", std::make_shared<ActionDiT<T>>(cfg_, gen));
  }

  // The joint training forward -> û_vid, û_lat, û_act and the C^t they share.
  WamPrediction<T> forward(const WamInputs<T>& in) const {
    VideoPrediction<T> v = video->forward(in.v0, in.v_plus_s, in.s, in.task);
    ActionPrediction<T> a = action->forward(v.context, in.x_lat, in.x_act, in.tau, in.task, in.q);
    return {v.u_vid, a.u_lat, a.u_act, std::move(v.context)};
  }

  // Cached inference. v0: [B, Nv, Cv], task: [B], q: [B, 4]; eps_lat
  // [B, L, 32] (ignored for the baseline) and eps_act [B, H, 4] are the τ = 1
  // states -> the τ = 0 states after `steps` Euler steps. recompute_anchor
  // re-runs the anchor pass at every step instead of once (the latency
  // comparison of wam_latency.hpp; the result is the same).
  WamSample<T> sample(const Tensor& v0, const strata::Tensor<int64_t>& task, const Tensor& q, const Tensor& eps_lat,
                      const Tensor& eps_act, int64_t steps, bool recompute_anchor = false) const {
    strata::NoGradGuard no_grad;
    if (!recompute_anchor) return sample(video->anchor(v0, task), task, q, eps_lat, eps_act, steps);  // one pass per replan
    return integrate(task, q, eps_lat, eps_act, steps, [&]() { return video->anchor(v0, task); });
  }

  // The same from a C^t computed elsewhere (video->anchor()): the held-out
  // evaluation pairs a sample with another sample's C^t (wam_eval.hpp) to
  // measure how much the actions depend on the visual context. ctx holds one
  // LayerKV [B, heads, Nv, head_dim] per Video-DiT layer.
  WamSample<T> sample(const AnchorContext<T>& ctx, const strata::Tensor<int64_t>& task, const Tensor& q,
                      const Tensor& eps_lat, const Tensor& eps_act, int64_t steps) const {
    strata::NoGradGuard no_grad;
    if (static_cast<int64_t>(ctx.layers.size()) != cfg_.video_depth)
      throw std::invalid_argument("WorldActionModel::sample: the anchor context has " +
                                  std::to_string(ctx.layers.size()) + " layers, the model " +
                                  std::to_string(cfg_.video_depth));
    return integrate(task, q, eps_lat, eps_act, steps, [&]() -> const AnchorContext<T>& { return ctx; });
  }

  // As above with the τ = 1 noise drawn from gen (latent first, then actions).
  WamSample<T> sample(const Tensor& v0, const strata::Tensor<int64_t>& task, const Tensor& q, strata::Generator& gen,
                      int64_t steps = 10) const {
    const int64_t B = v0.defined() && v0.ndim() >= 1 ? v0.size(0) : 0;
    Tensor eps_lat = cfg_.latent ? strata::randn<T>(strata::Shape{B, cfg_.latent_tokens, cfg_.latent_dim}, gen) : Tensor{};
    Tensor eps_act = strata::randn<T>(strata::Shape{B, cfg_.horizon, cfg_.action_dim}, gen);
    return sample(v0, task, q, eps_lat, eps_act, steps);
  }

  const WamConfig& config() const { return cfg_; }

 private:
  // The coupled Euler integration of both modalities; context() gives the
  // C^t of each step (the same cache, or a fresh anchor pass).
  template <class Context>
  WamSample<T> integrate(const strata::Tensor<int64_t>& task, const Tensor& q, const Tensor& eps_lat,
                         const Tensor& eps_act, int64_t steps, Context&& context) const {
    const int64_t B = eps_act.defined() && eps_act.ndim() == 3 ? eps_act.size(0) : 0;
    const int64_t L = cfg_.latent_tokens, H = cfg_.horizon;
    const int64_t nl = cfg_.latent ? L * cfg_.latent_dim : 0, na = H * cfg_.action_dim;
    wam_detail::require_shape(eps_act, strata::Shape{B, H, cfg_.action_dim}, "WorldActionModel::sample",
                              "the initial action noise");
    if (cfg_.latent)
      wam_detail::require_shape(eps_lat, strata::Shape{B, L, cfg_.latent_dim}, "WorldActionModel::sample",
                                "the initial latent noise");
    // One state [B, nl + na]: the latent and action variables share τ.
    Tensor x1 = eps_act.reshape({B, na});
    if (cfg_.latent) x1 = strata::cat(std::vector<Tensor>{eps_lat.reshape({B, nl}), x1}, 1);
    Tensor x0 = euler_integrate(x1.contiguous(), steps, [&](const Tensor& x, double tau) {
      const auto& c = context();
      Tensor xl = cfg_.latent ? x.slice(1, 0, nl).reshape({B, L, cfg_.latent_dim}) : Tensor{};
      Tensor xa = x.slice(1, nl, nl + na).reshape({B, H, cfg_.action_dim});
      ActionPrediction<T> u = action->forward(c, xl, xa, strata::full<T>(strata::Shape{B}, static_cast<T>(tau)), task, q);
      Tensor v = u.u_act.reshape({B, na});
      if (cfg_.latent) v = strata::cat(std::vector<Tensor>{u.u_lat.reshape({B, nl}), v}, 1);
      return v;
    });
    WamSample<T> out;
    out.actions = x0.slice(1, nl, nl + na).reshape({B, H, cfg_.action_dim}).contiguous();
    if (cfg_.latent) out.latent = x0.slice(1, 0, nl).reshape({B, L, cfg_.latent_dim}).contiguous();
    return out;
  }

  WamConfig cfg_;
};

// Tests only: gives every zero-initialized adaLN modulation and output head
// (the "Zero" of adaLN-Zero) values ~ N(0, std²). A fresh model's blocks are
// identities and its heads output 0, which would make invariance and routing
// tests pass vacuously.
template <class T>
void randomize_zero_init(strata::nn::Module<T>& m, strata::Generator& gen, double std = 0.1) {
  strata::NoGradGuard no_grad;
  for (auto& [name, p] : m.named_parameters()) {
    const bool modulation = name.find("adaLN_modulation.") != std::string::npos;
    const bool head = name.find("head.linear.") != std::string::npos || name.find("final_layer.linear.") != std::string::npos;
    if (modulation || head) strata::nn::init::normal_(p, gen, 0.0, std);
  }
}

}  // namespace geolam
