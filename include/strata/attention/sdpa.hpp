#pragma once
/// @file
/// scaled_dot_product_attention: validates the shapes and masks once, then
/// runs the reference or the flash implementation.
///
/// AttentionImpl::automatic picks flash: it supports every option (causal,
/// key padding, group and boolean masks, additive bias, GQA, any head size D)
/// in O(N) extra memory (the full [B,H,N,M] dS only when a bias needs a
/// gradient). Choose reference explicitly for double backward: flash's
/// backward is a raw kernel, so create_graph through it raises. Flash reads
/// q, k, v in place whatever their strides, as long as each row of D
/// features is dense (the [B,H,N,D] transposes of [B,N,H,D] projections are);
/// other layouts are copied first.
#include "../core/profiler.hpp"
#include "../ops/join.hpp"
#include "flash.hpp"
#include "options.hpp"
#include "reference.hpp"

namespace strata {

/// q [B,H,N,D], k, v [B,Hkv,M,D] with H % Hkv == 0 (query head h reads KV head
/// h / (H/Hkv), as repeat_interleave) -> [B,H,N,D]
/// softmax(scale·q·kᵀ + bias, masked) · v. Causal is aligned bottom-right
/// (query i reads key j iff j <= i + M - N; PyTorch aligns top-left). A query
/// row that may read no key is a ValueError.
template <class T>
Tensor<T> scaled_dot_product_attention(const Tensor<T>& q, const Tensor<T>& k, const Tensor<T>& v,
                                       const AttentionOptions<T>& opt = {}, AttentionStats* stats = nullptr) {
  static_assert(is_differentiable_v<T>, "scaled_dot_product_attention: needs float or double tensors");
  profiler::Scope scope("scaled_dot_product_attention");
  detail::AttnDims d = detail::attention_dims(q, k, v);
  detail::MaskPlan plan = detail::make_mask_plan(d, opt);
  double scale = detail::attention_scale(d, opt);
  AttentionImpl impl = opt.impl == AttentionImpl::automatic ? AttentionImpl::flash : opt.impl;
  if (impl == AttentionImpl::reference) {
    if (stats) *stats = AttentionStats{AttentionImpl::reference, 0, 0};
    return detail::attention_reference(q, k, v, opt, plan, scale);
  }
  return detail::attn::attention_flash(q, k, v, opt, plan, scale, stats);
}

/// Self-attention on a packed projection, FlashAttention's "qkv-packed" form:
/// qkv [B, N, (H + 2·Hkv)·D] holds the H query heads, then the Hkv key heads,
/// then the Hkv value heads, each head's D features together (a fused
/// [dim -> (H + 2·Hkv)·D] projection's output) -> [B, N, H·D], the heads side
/// by side (the output projection's input). The same as splitting qkv into
/// [B,H,N,D] / [B,Hkv,N,D] heads, scaled_dot_product_attention and merging the
/// heads, and the same options (M = N), but flash reads the heads in place
/// and its backward writes one gradient for qkv: no copy, no split gradients.
template <class T>
Tensor<T> scaled_dot_product_attention_packed(const Tensor<T>& qkv, int64_t num_heads, int64_t num_kv_heads,
                                              const AttentionOptions<T>& opt = {}, AttentionStats* stats = nullptr) {
  static_assert(is_differentiable_v<T>, "scaled_dot_product_attention_packed: needs float or double tensors");
  profiler::Scope scope("scaled_dot_product_attention");
  const int64_t heads = num_heads + 2 * num_kv_heads;
  check<ShapeError>(qkv.defined() && qkv.ndim() == 3, "scaled_dot_product_attention_packed: expected qkv as [B, N, ",
                    "(H + 2·Hkv)·D], got ", qkv.defined() ? qkv.shape() : Shape{});
  check<ValueError>(num_heads > 0 && num_kv_heads > 0 && num_heads % num_kv_heads == 0,
                    "scaled_dot_product_attention_packed: num_heads (", num_heads,
                    ") must be a positive multiple of num_kv_heads (", num_kv_heads, ")");
  check<ShapeError>(qkv.size(2) % heads == 0, "scaled_dot_product_attention_packed: the last axis of qkv ",
                    qkv.shape(), " is not (H + 2·Hkv)·D for H = ", num_heads, ", Hkv = ", num_kv_heads);
  const int64_t B = qkv.size(0), N = qkv.size(1), D = qkv.size(2) / heads;
  // [B, N, h·D] -> [B, h, N, D] views
  auto split_heads = [&](const Tensor<T>& t, int64_t h) { return t.reshape({B, N, h, D}).transpose(1, 2); };
  AttentionImpl impl = opt.impl == AttentionImpl::automatic ? AttentionImpl::flash : opt.impl;
  const detail::AttnDims d{B, num_heads, num_kv_heads, N, N, D};
  detail::MaskPlan plan = detail::make_mask_plan(d, opt);
  double scale = detail::attention_scale(d, opt);
  if (impl == AttentionImpl::reference) {
    if (stats) *stats = AttentionStats{AttentionImpl::reference, 0, 0};
    auto p = split(qkv, std::vector<int64_t>{num_heads * D, num_kv_heads * D, num_kv_heads * D}, -1);
    Tensor<T> o = detail::attention_reference(split_heads(p[0], num_heads), split_heads(p[1], num_kv_heads),
                                              split_heads(p[2], num_kv_heads), opt, plan, scale);
    return o.transpose(1, 2).reshape({B, N, num_heads * D});
  }
  return detail::attn::attention_flash_packed(qkv, opt, plan, scale, stats);
}

}  // namespace strata
