#pragma once
/// @file
/// nn::AttentionPooling: Q learned queries cross-attend to a set of tokens and
/// return Q summary vectors. Each query is its own parameter row, so slot i is
/// position-aware by construction (it always asks the same question), as in
/// Perceiver / Set Transformer pooling (PMA).
/// @verbatim
///   out = attn(query, norm(tokens))
/// @endverbatim
/// Names: "query" [Q, dim] (truncated normal, std 0.02), "norm" (LayerNorm
/// over the token width, unless norm_tokens is false), "attn" (a cross
/// MultiHeadAttention: "attn.q", "attn.kv", "attn.proj").
#include <memory>

#include "attention.hpp"
#include "norm.hpp"

namespace strata::nn {

struct AttentionPoolingConfig {
  int64_t num_queries = 1;  // Q
  int64_t dim = 0;          // width of the queries and the output
  int64_t num_heads = 1;
  int64_t kv_dim = 0;  // width of the tokens; 0 means dim
  bool norm_tokens = true;
};

template <class T = float>
class AttentionPooling : public Module<T> {
 public:
  Tensor<T> query;
  std::shared_ptr<LayerNorm<T>> norm;  // null without norm_tokens
  std::shared_ptr<MultiHeadAttention<T>> attn;

  AttentionPooling(const AttentionPoolingConfig& cfg, Generator& gen) {
    check<ValueError>(cfg.num_queries > 0 && cfg.dim > 0, "AttentionPooling: num_queries and dim must be positive, got ",
                      cfg.num_queries, " and ", cfg.dim);
    int64_t kv_dim = cfg.kv_dim > 0 ? cfg.kv_dim : cfg.dim;
    query = this->register_parameter("query", init::trunc_normal<T>({cfg.num_queries, cfg.dim}, gen, 0.0, 0.02));
    if (cfg.norm_tokens) norm = this->register_module("norm", std::make_shared<LayerNorm<T>>(kv_dim));
    AttentionConfig ac;
    ac.dim = cfg.dim;
    ac.num_heads = cfg.num_heads;
    ac.cross = true;
    ac.kv_dim = kv_dim;
    attn = this->register_module("attn", std::make_shared<MultiHeadAttention<T>>(ac, gen));
  }
  /// tokens: [B, M, kv_dim] -> [B, Q, dim]; opt masks keys (e.g. key_lengths for padded sets).
  Tensor<T> forward(const Tensor<T>& tokens, const AttentionOptions<T>& opt = {}) const {
    check<ShapeError>(tokens.ndim() == 3, "AttentionPooling: expected tokens as [B, M, kv_dim], got ", tokens.shape());
    Tensor<T> q = query.unsqueeze(0).expand({tokens.size(0), query.size(0), query.size(1)});
    return attn->forward(q, norm ? norm->forward(tokens) : tokens, opt);
  }
  Tensor<T> operator()(const Tensor<T>& tokens, const AttentionOptions<T>& opt = {}) const { return forward(tokens, opt); }
};

}  // namespace strata::nn
