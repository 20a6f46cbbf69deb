#pragma once
// nn::TransformerBlock, pre-norm (GPT-2 / ViT):
//   x = x + attn(norm1(x));  x = x + mlp(norm2(x))
// Names: "norm1", "attn" (see attention.hpp), "norm2", "mlp" (see mlp.hpp).
#include <memory>
#include <optional>

#include "attention.hpp"
#include "mlp.hpp"
#include "norm.hpp"

namespace strata::nn {

struct TransformerConfig {
  int64_t dim = 0;
  int64_t num_heads = 1;
  int64_t num_kv_heads = 0;  // 0 means num_heads
  int64_t mlp_hidden = 0;    // 0 means 4·dim
  MLPActivation mlp = MLPActivation::gelu;
  NormKind norm = NormKind::layer_norm;
  double norm_eps = 1e-5;
  std::optional<NormKind> qk_norm{};
  bool bias = true;  // of every Linear
};

template <class T = float>
class TransformerBlock : public Module<T> {
 public:
  std::shared_ptr<Norm<T>> norm1, norm2;
  std::shared_ptr<MultiHeadAttention<T>> attn;
  std::shared_ptr<MLP<T>> mlp;

  TransformerBlock(const TransformerConfig& cfg, Generator& gen) {
    check<ValueError>(cfg.dim > 0, "TransformerBlock: dim must be positive, got ", cfg.dim);
    AttentionConfig ac;
    ac.dim = cfg.dim;
    ac.num_heads = cfg.num_heads;
    ac.num_kv_heads = cfg.num_kv_heads;
    ac.qkv_bias = ac.proj_bias = cfg.bias;
    ac.qk_norm = cfg.qk_norm;
    norm1 = this->register_module("norm1", std::make_shared<Norm<T>>(cfg.norm, cfg.dim, cfg.norm_eps));
    attn = this->register_module("attn", std::make_shared<MultiHeadAttention<T>>(ac, gen));
    norm2 = this->register_module("norm2", std::make_shared<Norm<T>>(cfg.norm, cfg.dim, cfg.norm_eps));
    mlp = this->register_module("mlp", std::make_shared<MLP<T>>(cfg.dim, cfg.mlp_hidden > 0 ? cfg.mlp_hidden : 4 * cfg.dim,
                                                                gen, cfg.mlp, cfg.dim, cfg.bias));
  }
  // x: [B, N, dim] -> [B, N, dim]; opt, cache and layer go to the attention.
  Tensor<T> forward(const Tensor<T>& x, const AttentionOptions<T>& opt = {}, KVCache<T>* cache = nullptr,
                    int64_t layer = 0) const {
    Tensor<T> h = add(x, attn->forward(norm1->forward(x), opt, cache, layer));
    return add(h, mlp->forward(norm2->forward(h)));
  }
  Tensor<T> operator()(const Tensor<T>& x, const AttentionOptions<T>& opt = {}, KVCache<T>* cache = nullptr,
                       int64_t layer = 0) const {
    return forward(x, opt, cache, layer);
  }
};

}  // namespace strata::nn
