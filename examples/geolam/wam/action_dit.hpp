#pragma once
// The Action DiT (paper, "Coupled Transition–Control Flow"): two token sets
// jointly denoised with one τ per sample.
//
//   latent tokens  "A learned projection embeds the noisy latent tokens":
//                  Linear(latent_dim -> width) of x^lat_τ [B, 4, 32] plus a
//                  learned position per spatial query ("latent_pos")
//   action tokens  "the action encoder embeds the noisy action chunk": an MLP
//                  of x^act_τ [B, H, 4] plus a learned position per step
//                  ("action_pos", initialized to 1-D sincos). Separate tables:
//                  "Modality-specific positional embeddings distinguish the
//                  spatial transition queries from the temporal action tokens."
//   conditioning   c = t_emb(τ) + emb(ℓ) + MLP(q) through adaLN-Zero for both
//                  sets (DiT's conditioning; the paper: "conditions both sets on τ, C^t,
//                  ℓ^t, and q^t", C^t entering through attention)
//   attention      mixture of transformers as pi0 / Fast-WAM: layer i has its
//                  own Q/K/V and attends to [C^t_i ; latent ; action] with
//                  "Latent tokens read only visual and latent tokens, whereas
//                  action tokens can additionally read the action stream."
//   heads          "Separate heads predict the latent and action velocities":
//                  û_lat [B, 4, 32], û_act [B, H, 4] (DiT final layers).
//
// With cfg.latent = false (the Fast-WAM-style baseline) the latent tokens,
// their projection, positions and head do not exist; action tokens read
// [C^t_i ; action].
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "video_dit.hpp"
#include "wam_blocks.hpp"
#include "wam_config.hpp"

namespace geolam {

template <class T>
struct ActionPrediction {
  strata::Tensor<T> u_lat;  // [B, L, latent_dim]; undefined without latent tokens
  strata::Tensor<T> u_act;  // [B, H, action_dim]
};

template <class T = float>
class ActionDiT : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<strata::nn::Linear<T>> latent_proj;  // null without latent tokens
  Tensor latent_pos;                                    // [1, L, width]; undefined without latent tokens
  std::shared_ptr<strata::nn::MLP<T>> action_encoder;
  Tensor action_pos;  // [1, H, width]
  std::shared_ptr<strata::nn::TimestepEmbedding<T>> t_embedder;
  std::shared_ptr<strata::nn::Embedding<T>> task_embedder;
  std::shared_ptr<strata::nn::MLP<T>> proprio_embedder;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::DiTBlock<T>, T>> blocks;
  std::shared_ptr<AdaLNHead<T>> latent_head;  // null without latent tokens
  std::shared_ptr<AdaLNHead<T>> action_head;

  ActionDiT(const WamConfig& cfg, strata::Generator& gen) : cfg_(checked(cfg)) {
    namespace nn = strata::nn;
    const int64_t D = cfg.action_width;
    if (cfg.latent) {
      latent_proj = this->register_module("latent_proj", std::make_shared<nn::Linear<T>>(cfg.latent_dim, D, gen));
      latent_proj->reset_xavier(gen);
      latent_pos = this->register_parameter("latent_pos", strata::randn<T>({1, cfg.latent_tokens, D}, gen) * T(0.02));
    }
    action_encoder = this->register_module(
        "action_encoder", std::make_shared<nn::MLP<T>>(cfg.action_dim, D, gen, nn::MLPActivation::gelu_tanh, D));
    action_encoder->reset_xavier(gen);
    action_pos = this->register_parameter("action_pos", nn::sincos_1d<T>(D, cfg.horizon).reshape({1, cfg.horizon, D}));
    t_embedder = this->register_module("t_embedder", std::make_shared<nn::TimestepEmbedding<T>>(D, gen, cfg.freq_dim));
    task_embedder = this->register_module("task_embedder", std::make_shared<nn::Embedding<T>>(cfg.num_tasks, D, gen));
    nn::init::normal_(task_embedder->weight, gen, 0.0, 0.02);
    proprio_embedder = this->register_module(
        "proprio_embedder", std::make_shared<nn::MLP<T>>(cfg.proprio_dim, D, gen, nn::MLPActivation::gelu_tanh, D));
    proprio_embedder->reset_xavier(gen);
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::DiTBlock<T>, T>>());
    const nn::DiTConfig bc = wam_block_config(D, cfg.action_heads, cfg.action_head_dim, cfg.mlp_ratio, cfg.qk_norm);
    for (int64_t i = 0; i < cfg.action_depth; ++i) blocks->push_back(std::make_shared<nn::DiTBlock<T>>(bc, gen));
    if (cfg.latent)
      latent_head = this->register_module("latent_head", std::make_shared<AdaLNHead<T>>(D, D, cfg.latent_dim, gen));
    action_head = this->register_module("action_head", std::make_shared<AdaLNHead<T>>(D, D, cfg.action_dim, gen));
  }

  // ctx: C^t (one LayerKV [B, heads, Nv, head_dim] per layer);
  // x_lat: [B, L, latent_dim] (ignored, may be undefined, without latent tokens);
  // x_act: [B, H, action_dim]; tau: [B]; task: [B]; q: [B, proprio_dim]
  // -> û_lat [B, L, latent_dim], û_act [B, H, action_dim]
  ActionPrediction<T> forward(const AnchorContext<T>& ctx, const Tensor& x_lat, const Tensor& x_act, const Tensor& tau,
                              const strata::Tensor<int64_t>& task, const Tensor& q) const {
    const char* who = "ActionDiT";
    const int64_t B = x_act.defined() && x_act.ndim() >= 1 ? x_act.size(0) : 0;
    const int64_t L = cfg_.latent_tokens, H = cfg_.horizon, Nv = cfg_.tokens_per_frame();
    wam_detail::require_shape(x_act, strata::Shape{B, H, cfg_.action_dim}, who, "the noisy action chunk x^act_tau");
    if (cfg_.latent)
      wam_detail::require_shape(x_lat, strata::Shape{B, L, cfg_.latent_dim}, who, "the noisy latent action x^lat_tau");
    wam_detail::require_shape(tau, strata::Shape{B}, who, "the action flow time tau");
    wam_detail::require_shape(q, strata::Shape{B, cfg_.proprio_dim}, who, "the proprioception q");
    wam_detail::require_tasks(task, B, cfg_.num_tasks, who);
    if (static_cast<int64_t>(ctx.layers.size()) != cfg_.action_depth)
      throw std::invalid_argument(std::string(who) + ": the visual context C^t has " +
                                  std::to_string(ctx.layers.size()) + " layers for an Action DiT of depth " +
                                  std::to_string(cfg_.action_depth));
    for (const auto& kv : ctx.layers)
      wam_detail::require_shape(kv.keys, strata::Shape{B, cfg_.action_heads, Nv, cfg_.action_head_dim}, who,
                                "each layer's anchor keys in C^t");

    // c = t_emb(τ) + emb(ℓ) + MLP(q), one vector per sample for both sets.
    const Tensor tc = tau.contiguous();
    std::vector<T> scaled(static_cast<std::size_t>(B));
    for (int64_t b = 0; b < B; ++b) scaled[static_cast<std::size_t>(b)] = static_cast<T>(kTimeEmbeddingScale * tc.data()[b]);
    Tensor c = strata::add(strata::add(t_embedder->forward(strata::from_vector<T>(scaled, strata::Shape{B})),
                                       task_embedder->forward(task)),
                           proprio_embedder->forward(q));

    Tensor act = strata::add(action_encoder->forward(x_act), action_pos);
    Tensor x = act;
    strata::AttentionOptions<T> opt;
    if (cfg_.latent) {
      Tensor lat = strata::add(latent_proj->forward(x_lat), latent_pos);
      x = strata::cat(std::vector<Tensor>{lat, act}, 1);
      // Keys [C^t ; latent ; action]; latent rows may not read the action stream.
      strata::GroupMask g;
      g.query_group_sizes = {L, H};
      g.key_group_sizes = {Nv, L, H};
      g.allowed = strata::Tensor<bool>(strata::Shape{2, 3});
      g.allowed.set({0, 0}, true);
      g.allowed.set({0, 1}, true);
      g.allowed.set({0, 2}, false);  // "prevents direct access to demonstrated actions"
      g.allowed.set({1, 0}, true);
      g.allowed.set({1, 1}, true);
      g.allowed.set({1, 2}, true);
      opt.group = g;
    }
    for (std::size_t i = 0; i < blocks->size(); ++i) x = (*blocks)[i]->forward_kv(x, c, &ctx.layers[i], opt).x;

    ActionPrediction<T> out;
    const int64_t off = cfg_.latent ? L : 0;
    out.u_act = action_head->forward(x.slice(1, off, off + H), c);
    if (cfg_.latent) out.u_lat = latent_head->forward(x.slice(1, 0, L), c);
    return out;
  }

  const WamConfig& config() const { return cfg_; }

 private:
  static const WamConfig& checked(const WamConfig& c) {
    c.validate();
    return c;
  }

  WamConfig cfg_;
};

}  // namespace geolam
