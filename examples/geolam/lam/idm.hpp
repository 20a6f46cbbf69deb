#pragma once
// The inverse dynamics model up to the bottleneck (section "3D Latent
// Representation"):
//   M^{t→t+k} = T_idm(φ_m(S^{t+k} − S^t))       transition features [B, N, D]
//   CA(Q_a + P_a, M^{t→t+k})                     the 4 action tokens  [B, A, D]
// (Eq. latent_representation without B_det, which is bottleneck.hpp).
// It reads the state difference only — never the endpoints — so whatever
// state the two endpoints share has no way in. The difference also drops
// most of the position the GFM added to every token, so the 2-D sincos
// table is added again after φ_m. φ_m ends in a LayerNorm: state differences
// are small (most of a scene does not change between endpoints), and without
// it the unit-scale position table drowns them, so that at initialization
// every clip gets nearly the same Z (measured: held-out L_pixel with a
// shuffled clip's Z within 1e-7 of the clip's own).
// Names: "phi" (Linear D→D), "phi_norm" (LayerNorm), "blocks.K" (nn::TransformerBlock), "norm",
// "queries" [A, D] (Q_a, learned), "attn" (cross MultiHeadAttention:
// "attn.q", "attn.kv", "attn.proj"). P_a is the fixed 1-D sincos table over
// the A slots, so each query is position-aware twice: its own learned row
// and its slot index.
#include <memory>
#include <strata/strata.hpp>

#include "../gfm/geometric_model.hpp"
#include "lam_config.hpp"
#include "positions.hpp"

namespace geolam {

template <class T = float>
class InverseDynamics : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<strata::nn::Linear<T>> phi;
  std::shared_ptr<strata::nn::LayerNorm<T>> phi_norm;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::TransformerBlock<T>, T>> blocks;
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;
  Tensor queries;  // Q_a [A, D]
  std::shared_ptr<strata::nn::MultiHeadAttention<T>> attn;

  // grid: the state tokens form a grid×grid row-major grid.
  InverseDynamics(const LamConfig& cfg, int64_t grid, strata::Generator& gen)
      : positions_(grid_positions<T>(cfg.width, grid, grid)),
        slot_positions_(strata::nn::sincos_1d<T>(cfg.width, cfg.num_actions)) {
    namespace nn = strata::nn;
    const int64_t d = cfg.width;
    phi = this->register_module("phi", std::make_shared<nn::Linear<T>>(d, d, gen));
    phi_norm = this->register_module("phi_norm", std::make_shared<nn::LayerNorm<T>>(d));
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::TransformerBlock<T>, T>>());
    nn::TransformerConfig tc = gfm_block_config(d, cfg.num_heads, cfg.mlp_ratio);
    for (int64_t k = 0; k < cfg.idm_blocks; ++k) blocks->push_back(std::make_shared<nn::TransformerBlock<T>>(tc, gen));
    norm = this->register_module("norm", std::make_shared<nn::LayerNorm<T>>(d));
    queries = this->register_parameter("queries", nn::init::trunc_normal<T>({cfg.num_actions, d}, gen, 0.0, 0.02));
    nn::AttentionConfig ac;
    ac.dim = d;
    ac.num_heads = cfg.num_heads;
    ac.cross = true;
    attn = this->register_module("attn", std::make_shared<nn::MultiHeadAttention<T>>(ac, gen));
  }

  // delta = S^{t+k} − S^t: [B, N, D] -> M^{t→t+k} [B, N, D]
  Tensor transition(const Tensor& delta) const {
    Tensor x = strata::add(phi_norm->forward(phi->forward(delta)), positions_);
    for (const auto& b : *blocks) x = b->forward(x);
    return norm->forward(x);
  }

  // m: [B, N, D] -> action tokens [B, A, D]; CA(Q_a + P_a, M) of Z^t = B_det(CA(Q_a + P_a, M))
  Tensor aggregate(const Tensor& m) const {
    Tensor q = strata::add(queries, slot_positions_);
    return attn->forward(q.unsqueeze(0).expand({m.size(0), q.size(0), q.size(1)}), m);
  }

  // delta: [B, N, D] -> [B, A, D]
  Tensor forward(const Tensor& delta) const { return aggregate(transition(delta)); }

 private:
  Tensor positions_;       // [1, N, D]
  Tensor slot_positions_;  // P_a [A, D]
};

}  // namespace geolam
