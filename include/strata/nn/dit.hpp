#pragma once
// nn::DiTBlock with adaLN-Zero (Peebles & Xie, "Scalable Diffusion Models with
// Transformers", 2023). From the conditioning c, a zero-initialized Linear
// after SiLU gives six vectors (shift, scale, gate for attention, then for
// the MLP), and
//   x = x + gate_msa · attn(norm1(x)·(1 + scale_msa) + shift_msa)
//   x = x + gate_mlp · mlp (norm2(x)·(1 + scale_mlp) + shift_mlp)
// with non-affine LayerNorms (eps 1e-6). Zero modulation makes every gate 0,
// so the block starts as the identity.
//
// c may be per sample, [B, d_c], or per group of tokens, [B, G, d_c] with G
// dividing N: group g conditions the N/G contiguous tokens g·N/G ... (G = N is
// per-token conditioning, G = frames is per-frame conditioning of a video).
//
// forward_kv is the same block in a mixture of transformers (pi0, Fast-WAM):
// it hands back the attention's own keys and values after QK-norm, and can
// read another stream's keys and values of the same layer before its own
// (MultiHeadAttention::forward_kv). head_dim is then free of dim, since two
// streams of different widths share heads × head_dim.
//
// Names match the reference implementation: "norm1", "attn.qkv", "attn.proj",
// "norm2", "mlp.fc1", "mlp.fc2", "adaLN_modulation.1" (index 1 because the
// reference's nn.Sequential holds the SiLU at 0).
#include <memory>
#include <optional>

#include "attention.hpp"
#include "mlp.hpp"
#include "norm.hpp"

namespace strata::nn {

struct DiTConfig {
  int64_t dim = 0;
  int64_t num_heads = 1;
  int64_t num_kv_heads = 0;  // 0 means num_heads
  int64_t cond_dim = 0;      // width of c; 0 means dim
  int64_t head_dim = 0;      // 0 means dim / num_heads
  double mlp_ratio = 4.0;
  MLPActivation mlp = MLPActivation::gelu_tanh;  // as DiT
  std::optional<NormKind> qk_norm{};
};

template <class T = float>
class DiTBlock : public Module<T> {
 public:
  std::shared_ptr<LayerNorm<T>> norm1, norm2;
  std::shared_ptr<MultiHeadAttention<T>> attn;
  std::shared_ptr<MLP<T>> mlp;
  std::shared_ptr<Linear<T>> modulation;  // registered as "adaLN_modulation.1"

  DiTBlock(const DiTConfig& cfg, Generator& gen) : dim_(cfg.dim) {
    check<ValueError>(cfg.dim > 0 && cfg.mlp_ratio > 0, "DiTBlock: dim and mlp_ratio must be positive, got dim=",
                      cfg.dim, ", mlp_ratio=", cfg.mlp_ratio);
    cond_dim_ = cfg.cond_dim > 0 ? cfg.cond_dim : cfg.dim;
    AttentionConfig ac;
    ac.dim = cfg.dim;
    ac.num_heads = cfg.num_heads;
    ac.num_kv_heads = cfg.num_kv_heads;
    ac.qk_norm = cfg.qk_norm;
    ac.head_dim = cfg.head_dim;
    norm1 = this->register_module("norm1", std::make_shared<LayerNorm<T>>(cfg.dim, 1e-6, false));
    attn = this->register_module("attn", std::make_shared<MultiHeadAttention<T>>(ac, gen));
    norm2 = this->register_module("norm2", std::make_shared<LayerNorm<T>>(cfg.dim, 1e-6, false));
    auto hidden = static_cast<int64_t>(static_cast<double>(cfg.dim) * cfg.mlp_ratio);
    mlp = this->register_module("mlp", std::make_shared<MLP<T>>(cfg.dim, hidden, gen, cfg.mlp));
    auto seq = this->register_module("adaLN_modulation", std::make_shared<Module<T>>());
    modulation = seq->register_module("1", std::make_shared<Linear<T>>(cond_dim_, 6 * cfg.dim, gen));
    // DiT's initialization: xavier-uniform Linears with zero biases, then the
    // modulation to zero (the "Zero" of adaLN-Zero).
    attn->reset_xavier(gen);
    mlp->reset_xavier(gen);
    modulation->reset_zeros();
  }

  // x: [B, N, dim], c: [B, cond_dim] or [B, G, cond_dim] (G divides N) -> [B, N, dim]
  Tensor<T> forward(const Tensor<T>& x, const Tensor<T>& c, const AttentionOptions<T>& opt = {}) const {
    return forward_kv(x, c, nullptr, opt).x;
  }

  struct Joint {
    Tensor<T> x;           // [B, N, dim]
    AttentionKV<T> own;    // this block's keys/values of x's tokens, [B, Hkv, N, Dh]
  };
  // As forward, with prefix (optional) keys/values [B, Hkv, P, Dh] read
  // before x's own (opt's masks address P + N keys) -> {x', x's keys/values}
  Joint forward_kv(const Tensor<T>& x, const Tensor<T>& c, const AttentionKV<T>* prefix = nullptr,
                   const AttentionOptions<T>& opt = {}) const {
    check<ShapeError>(x.ndim() == 3 && x.size(2) == dim_, "DiTBlock: expected x as [B, N, ", dim_, "], got ",
                      x.shape());
    check<ShapeError>((c.ndim() == 2 || c.ndim() == 3) && c.size(0) == x.size(0) && c.size(-1) == cond_dim_,
                      "DiTBlock: expected c as [", x.size(0), ", ", cond_dim_, "] or [", x.size(0), ", G, ",
                      cond_dim_, "], got ", c.shape());
    int64_t B = x.size(0), N = x.size(1), G = c.ndim() == 3 ? c.size(1) : 1;
    check<ShapeError>(G > 0 && N % G == 0, "DiTBlock: c has ", G, " token groups, which does not divide the ", N,
                      " tokens of x ", x.shape());
    // [B, G, 1, 6·dim]: broadcasts over the N/G tokens of each group.
    Tensor<T> m = modulation->forward(silu(c)).reshape({B, G, 1, 6 * dim_});
    auto p = chunk(m, 6, -1);  // shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp
    std::vector<int64_t> grouped{B, G, N / G, dim_}, flat{B, N, dim_};
    auto modulate = [&](const Tensor<T>& h, const Tensor<T>& shift, const Tensor<T>& scale) {
      return add(mul(h.reshape(grouped), add(scale, detail::scalar_tensor(T(1)))), shift).reshape(flat);
    };
    auto gated = [&](const Tensor<T>& h, const Tensor<T>& gate) { return mul(h.reshape(grouped), gate).reshape(flat); };
    AttendedKV<T> a = attn->forward_kv(modulate(norm1->forward(x), p[0], p[1]), prefix, opt);
    Tensor<T> h = add(x, gated(a.out, p[2]));
    return {add(h, gated(mlp->forward(modulate(norm2->forward(h), p[3], p[4])), p[5])), std::move(a.own)};
  }
  Tensor<T> operator()(const Tensor<T>& x, const Tensor<T>& c, const AttentionOptions<T>& opt = {}) const {
    return forward(x, c, opt);
  }

 private:
  int64_t dim_, cond_dim_;
};

}  // namespace strata::nn
