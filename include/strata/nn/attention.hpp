#pragma once
// nn::MultiHeadAttention over strata::scaled_dot_product_attention, with
// grouped-query attention (num_kv_heads), optional QK-norm, and a KV cache
// for incremental decoding. Self-attention without QK-norm or a cache goes
// through scaled_dot_product_attention_packed on the fused qkv projection:
// no head split, no head merge, one gradient for the projection.
//
// Parameter names follow timm's Attention (as used by ViT and DiT), so those
// checkpoints map one to one:
//   self-attention:  "qkv"  [(H + 2·Hkv)·Dh, dim], output features ordered
//                            q heads | k heads | v heads (timm's (3, H, Dh)
//                            layout when Hkv = H)
//   cross-attention: "q"    [H·Dh, dim]  and  "kv" [2·Hkv·Dh, kv_dim], k heads | v heads
//   both:            "proj" [out_dim, H·Dh]; with QK-norm "q_norm", "k_norm"
//                    (a LayerNorm or RMSNorm over the head dim Dh, shared by the heads)
// Query head h reads KV head h / (H / Hkv) (the kernel's repeat_interleave
// convention).
#include <memory>
#include <optional>

#include "../attention/kv_cache.hpp"
#include "../attention/sdpa.hpp"
#include "../ops/join.hpp"
#include "linear.hpp"
#include "norm.hpp"

namespace strata::nn {

// One attention layer's keys and values, [B, Hkv, M, Dh] each.
template <class T>
struct AttentionKV {
  Tensor<T> keys, values;
};

// forward_kv's result: the attention output and this call's own keys/values.
template <class T>
struct AttendedKV {
  Tensor<T> out;
  AttentionKV<T> own;
};

struct AttentionConfig {
  int64_t dim = 0;           // width of the queries' input
  int64_t num_heads = 1;     // H
  int64_t num_kv_heads = 0;  // Hkv; 0 means H. Must divide H (1 is multi-query attention)
  int64_t head_dim = 0;      // Dh; 0 means dim / H
  bool cross = false;        // separate "q" and "kv" projections, keys/values from a context
  int64_t kv_dim = 0;        // width of the context (cross-attention); 0 means dim
  int64_t out_dim = 0;       // width of the output; 0 means dim
  bool qkv_bias = true;
  bool proj_bias = true;
  std::optional<NormKind> qk_norm{};  // none by default
  double qk_norm_eps = 1e-6;
};

template <class T = float>
class MultiHeadAttention : public Module<T> {
 public:
  std::shared_ptr<Linear<T>> qkv, q, kv, proj;  // qkv (self) or q + kv (cross)
  std::shared_ptr<Norm<T>> q_norm, k_norm;      // null without QK-norm

  MultiHeadAttention(const AttentionConfig& cfg, Generator& gen) : cfg_(resolve(cfg)) {
    const auto& c = cfg_;
    int64_t qd = c.num_heads * c.head_dim, kvd = c.num_kv_heads * c.head_dim;
    if (c.cross) {
      q = this->register_module("q", std::make_shared<Linear<T>>(c.dim, qd, gen, c.qkv_bias));
      kv = this->register_module("kv", std::make_shared<Linear<T>>(c.kv_dim, 2 * kvd, gen, c.qkv_bias));
    } else {
      qkv = this->register_module("qkv", std::make_shared<Linear<T>>(c.dim, qd + 2 * kvd, gen, c.qkv_bias));
    }
    if (c.qk_norm) {
      q_norm = this->register_module("q_norm", std::make_shared<Norm<T>>(*c.qk_norm, c.head_dim, c.qk_norm_eps));
      k_norm = this->register_module("k_norm", std::make_shared<Norm<T>>(*c.qk_norm, c.head_dim, c.qk_norm_eps));
    }
    proj = this->register_module("proj", std::make_shared<Linear<T>>(qd, c.out_dim, gen, c.proj_bias));
  }

  // Self-attention. x: [B, N, dim] -> [B, N, out_dim].
  // With a cache, this call's keys/values are appended to layer `layer` and
  // the queries attend to everything cached so far; causal masking is then
  // aligned bottom-right, so a decode step of N new tokens sees the whole
  // prefix plus its own earlier tokens. Masks and key lengths in `opt` refer
  // to the full cached length. The cache stores values, not graphs (it is
  // for inference): no gradient reaches the projections through cached keys.
  Tensor<T> forward(const Tensor<T>& x, const AttentionOptions<T>& opt = {}, KVCache<T>* cache = nullptr,
                    int64_t layer = 0) const {
    check_input(x, cfg_.dim, "input");
    if (cfg_.cross) return forward(x, x, opt, cache, layer);
    const auto& c = cfg_;
    Tensor<T> packed = qkv->forward(x);
    // Nothing acts on single heads: attention reads them in the projection.
    if (!q_norm && cache == nullptr)
      return proj->forward(scaled_dot_product_attention_packed(packed, c.num_heads, c.num_kv_heads, opt));
    auto parts = split(packed, std::vector<int64_t>{c.num_heads * c.head_dim, c.num_kv_heads * c.head_dim,
                                                    c.num_kv_heads * c.head_dim},
                       -1);
    return attend(x, heads(parts[0], c.num_heads), heads(parts[1], c.num_kv_heads), heads(parts[2], c.num_kv_heads),
                  opt, cache, layer);
  }

  // Cross-attention (a module built with cross = true). x: [B, N, dim],
  // context: [B, M, kv_dim] -> [B, N, out_dim]. With a cache that already
  // holds layer `layer`, its keys/values are reused and `context` is not read
  // (it may be undefined); otherwise the context's keys/values are stored.
  Tensor<T> forward(const Tensor<T>& x, const Tensor<T>& context, const AttentionOptions<T>& opt = {},
                    KVCache<T>* cache = nullptr, int64_t layer = 0) const {
    check<ValueError>(cfg_.cross, "MultiHeadAttention: this module was built for self-attention (fused qkv); build "
                                  "it with cross = true to attend to a context");
    check_input(x, cfg_.dim, "input");
    Tensor<T> qh = heads(q->forward(x), cfg_.num_heads);
    if (cache != nullptr && cache->length(layer) > 0) {
      if (q_norm) qh = q_norm->forward(qh);
      return output(x, cache->attend(layer, qh, opt));
    }
    check_input(context, cfg_.kv_dim, "context");
    check<ShapeError>(context.size(0) == x.size(0), "MultiHeadAttention: context of shape ", context.shape(),
                      " has a different batch size than the input of shape ", x.shape());
    auto parts = chunk(kv->forward(context), 2, -1);
    return attend(x, qh, heads(parts[0], cfg_.num_kv_heads), heads(parts[1], cfg_.num_kv_heads), opt, cache, layer);
  }

  Tensor<T> operator()(const Tensor<T>& x, const AttentionOptions<T>& opt = {}, KVCache<T>* cache = nullptr,
                       int64_t layer = 0) const {
    return forward(x, opt, cache, layer);
  }

  // Self-attention that hands back its own keys and values exactly as the
  // kernel reads them (after QK-norm) and, given a prefix, reads those keys
  // and values before its own: the layer-wise joint attention of a mixture
  // of transformers (pi0, Fast-WAM), where layer i of one stream attends to
  // layer i of another. Unlike a KVCache the prefix stays in the graph, so
  // gradient flows back into the stream that made it. Masks and key lengths
  // in opt address the P + N keys.
  // x: [B, N, dim], prefix: keys/values [B, Hkv, P, Dh]
  //   -> {out [B, N, out_dim], own keys/values [B, Hkv, N, Dh]}
  AttendedKV<T> forward_kv(const Tensor<T>& x, const AttentionKV<T>* prefix = nullptr,
                           const AttentionOptions<T>& opt = {}) const {
    check<ValueError>(!cfg_.cross, "MultiHeadAttention::forward_kv: self-attention only (this module has cross = true)");
    check_input(x, cfg_.dim, "input");
    const auto& c = cfg_;
    auto parts = split(qkv->forward(x), std::vector<int64_t>{c.num_heads * c.head_dim, c.num_kv_heads * c.head_dim,
                                                             c.num_kv_heads * c.head_dim},
                       -1);
    Tensor<T> qh = heads(parts[0], c.num_heads), kh = heads(parts[1], c.num_kv_heads);
    const Tensor<T> vh = heads(parts[2], c.num_kv_heads);
    if (q_norm) {
      qh = q_norm->forward(qh);
      kh = k_norm->forward(kh);
    }
    Tensor<T> keys = kh, values = vh;
    if (prefix != nullptr) {
      auto fits = [&](const Tensor<T>& t) {
        return t.defined() && t.ndim() == 4 && t.size(0) == x.size(0) && t.size(1) == c.num_kv_heads &&
               t.size(3) == c.head_dim;
      };
      check<ShapeError>(fits(prefix->keys) && fits(prefix->values) && prefix->keys.shape() == prefix->values.shape(),
                        "MultiHeadAttention::forward_kv: expected prefix keys and values as [", x.size(0), ", ",
                        c.num_kv_heads, ", P, ", c.head_dim, "], got ",
                        prefix->keys.defined() ? prefix->keys.shape() : Shape{}, " and ",
                        prefix->values.defined() ? prefix->values.shape() : Shape{});
      keys = cat(std::vector<Tensor<T>>{prefix->keys, kh}, 2);
      values = cat(std::vector<Tensor<T>>{prefix->values, vh}, 2);
    }
    return {output(x, scaled_dot_product_attention(qh, keys, values, opt)), {kh, vh}};
  }

  const AttentionConfig& config() const { return cfg_; }

  // Every projection: xavier-uniform weights, zero biases (DiT's init).
  void reset_xavier(Generator& gen) {
    for (auto* l : {qkv.get(), q.get(), kv.get(), proj.get()})
      if (l) l->reset_xavier(gen);
  }

 private:
  static AttentionConfig resolve(AttentionConfig c) {
    check<ValueError>(c.dim > 0 && c.num_heads > 0, "MultiHeadAttention: dim and num_heads must be positive, got dim=",
                      c.dim, ", num_heads=", c.num_heads);
    if (c.num_kv_heads == 0) c.num_kv_heads = c.num_heads;
    check<ValueError>(c.num_kv_heads > 0 && c.num_heads % c.num_kv_heads == 0, "MultiHeadAttention: num_kv_heads (",
                      c.num_kv_heads, ") must be positive and divide num_heads (", c.num_heads, ")");
    if (c.head_dim == 0) {
      check<ValueError>(c.dim % c.num_heads == 0, "MultiHeadAttention: dim (", c.dim,
                        ") is not divisible by num_heads (", c.num_heads, "); set head_dim");
      c.head_dim = c.dim / c.num_heads;
    }
    check<ValueError>(c.head_dim > 0 && c.kv_dim >= 0 && c.out_dim >= 0,
                      "MultiHeadAttention: head_dim must be positive and kv_dim, out_dim non-negative");
    if (c.kv_dim == 0) c.kv_dim = c.dim;
    if (c.out_dim == 0) c.out_dim = c.dim;
    return c;
  }

  static void check_input(const Tensor<T>& x, int64_t width, const char* what) {
    check<ShapeError>(x.defined() && x.ndim() == 3 && x.size(2) == width, "MultiHeadAttention: expected the ", what,
                      " as [B, N, ", width, "], got ", x.defined() ? x.shape() : Shape{});
  }

  // [B, N, h·Dh] -> [B, h, N, Dh]
  Tensor<T> heads(const Tensor<T>& t, int64_t h) const {
    return t.reshape({t.size(0), t.size(1), h, cfg_.head_dim}).transpose(1, 2);
  }

  Tensor<T> attend(const Tensor<T>& x, Tensor<T> qh, Tensor<T> kh, const Tensor<T>& vh,
                   const AttentionOptions<T>& opt, KVCache<T>* cache, int64_t layer) const {
    if (q_norm) {
      qh = q_norm->forward(qh);
      kh = k_norm->forward(kh);
    }
    if (cache == nullptr) return output(x, scaled_dot_product_attention(qh, kh, vh, opt));
    cache->append(layer, kh, vh);
    return output(x, cache->attend(layer, qh, opt));
  }

  // o: [B, H, N, Dh] -> proj([B, N, H·Dh])
  Tensor<T> output(const Tensor<T>& x, const Tensor<T>& o) const {
    return proj->forward(o.transpose(1, 2).reshape({x.size(0), x.size(1), cfg_.num_heads * cfg_.head_dim}));
  }

  AttentionConfig cfg_;
};

}  // namespace strata::nn
