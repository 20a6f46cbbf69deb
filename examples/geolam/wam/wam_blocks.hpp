#pragma once
// The pieces both streams of the world-action model share besides
// nn::DiTBlock (whose forward_kv gives the mixture-of-transformers layout
// what it needs: a layer's own keys and values after QK-norm, the Video DiT's
// anchor part of which is C^t, and a prefix of the other stream's keys and
// values, which Action-DiT layer i reads from Video-DiT layer i, as in pi0 / Fast-WAM).
// Positions are added to the tokens before the first block, so these keys
// already carry the positional encoding.
//
// AdaLNHead: DiT's FinalLayer, a non-affine LayerNorm modulated by c (shift,
// scale) and a Linear, both zero-initialized, so a fresh model predicts zero
// velocity. c is per sample, [B, d_c], or per group of tokens, [B, G, d_c]
// with G dividing N (group g conditions tokens g·N/G .. (g+1)·N/G − 1), as in
// nn::DiTBlock: the Video DiT modulates per (sample, frame).
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

namespace geolam {

// Flow times τ, s ∈ [0, 1] enter the timestep embeddings as 1000·τ: the
// sinusoidal features (periods up to 10⁴) were designed for DiT's t ∈ [0, 1000),
// and flow-matching DiTs (SD3, Wan) scale their [0, 1] time the same way.
inline constexpr double kTimeEmbeddingScale = 1000.0;

// One attention layer's keys and values, [B, heads, M, head_dim] each.
template <class T>
using LayerKV = strata::nn::AttentionKV<T>;

// The blocks of both streams: nn::DiTBlock with head_dim free of the width
// (the streams share heads × head_dim, not width), RMSNorm QK-norm when
// qk_norm (as Fast-WAM's Wan backbone), conditioning of the stream's width.
inline strata::nn::DiTConfig wam_block_config(int64_t width, int64_t heads, int64_t head_dim, int64_t mlp_ratio,
                                              bool qk_norm) {
  strata::nn::DiTConfig c;
  c.dim = width;
  c.num_heads = heads;
  c.head_dim = head_dim;
  c.cond_dim = width;
  c.mlp_ratio = static_cast<double>(mlp_ratio);
  c.mlp = strata::nn::MLPActivation::gelu_tanh;
  if (qk_norm) c.qk_norm = strata::nn::NormKind::rms_norm;
  return c;
}

namespace wam_detail {

// c: [B, d] or [B, G, d] -> [B, G, d]; G must divide the N tokens of x.
template <class T>
strata::Tensor<T> as_groups(const strata::Tensor<T>& c, int64_t batch, int64_t tokens, int64_t cond_dim,
                            const char* who) {
  const bool ok = (c.ndim() == 2 || c.ndim() == 3) && c.size(0) == batch && c.size(-1) == cond_dim;
  if (!ok)
    throw std::invalid_argument(std::string(who) + ": expected the conditioning as [" + std::to_string(batch) + ", " +
                                std::to_string(cond_dim) + "] or [" + std::to_string(batch) + ", G, " +
                                std::to_string(cond_dim) + "], got " + c.shape().str());
  strata::Tensor<T> g = c.ndim() == 2 ? c.reshape({batch, 1, cond_dim}) : c;
  if (tokens % g.size(1) != 0)
    throw std::invalid_argument(std::string(who) + ": " + std::to_string(g.size(1)) +
                                " conditioning groups do not divide " + std::to_string(tokens) + " tokens");
  return g;
}

// h: [B, N, D] with params [B, G, 1, D] -> h·(1 + scale) + shift, per group
template <class T>
strata::Tensor<T> modulate(const strata::Tensor<T>& h, const strata::Tensor<T>& shift, const strata::Tensor<T>& scale) {
  const int64_t B = h.size(0), N = h.size(1), D = h.size(2), G = shift.size(1);
  strata::Tensor<T> g = h.reshape({B, G, N / G, D});
  return strata::add(strata::mul(g, strata::add(scale, strata::scalar<T>(T(1)))), shift).reshape({B, N, D});
}

}  // namespace wam_detail

// DiT's FinalLayer. Names: "adaLN_modulation.1" (cond -> 2·dim), "linear" (dim -> out).
template <class T = float>
class AdaLNHead : public strata::nn::Module<T> {
 public:
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;
  std::shared_ptr<strata::nn::Linear<T>> modulation, linear;

  AdaLNHead(int64_t dim, int64_t cond_dim, int64_t out, strata::Generator& gen) : dim_(dim), cond_dim_(cond_dim) {
    namespace nn = strata::nn;
    norm = this->register_module("norm_final", std::make_shared<nn::LayerNorm<T>>(dim, 1e-6, false));
    auto seq = this->register_module("adaLN_modulation", std::make_shared<nn::Module<T>>());
    modulation = seq->register_module("1", std::make_shared<nn::Linear<T>>(cond_dim, 2 * dim, gen));
    linear = this->register_module("linear", std::make_shared<nn::Linear<T>>(dim, out, gen));
    modulation->reset_zeros();
    linear->reset_zeros();
  }
  // x: [B, N, dim], c: [B, cond] or [B, G, cond] -> [B, N, out]
  strata::Tensor<T> forward(const strata::Tensor<T>& x, const strata::Tensor<T>& c) const {
    const int64_t B = x.size(0);
    const strata::Tensor<T> cg = wam_detail::as_groups(c, B, x.size(1), cond_dim_, "AdaLNHead");
    auto p = strata::chunk(modulation->forward(strata::silu(cg)).reshape({B, cg.size(1), 1, 2 * dim_}), 2, -1);
    return linear->forward(wam_detail::modulate(norm->forward(x), p[0], p[1]));
  }

 private:
  int64_t dim_, cond_dim_;
};

}  // namespace geolam
