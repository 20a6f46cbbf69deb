#pragma once
// scaled_dot_product_attention: validates the shapes and masks once, then
// runs the reference or the flash implementation.
//
// AttentionImpl::automatic picks flash: it supports every option (causal,
// key padding, group and boolean masks, additive bias, GQA, any head size D)
// in O(N) extra memory (the full [B,H,N,M] dS only when a bias needs a
// gradient). Choose reference explicitly for double backward: flash's
// backward is a raw kernel, so create_graph through it raises.
#include "../core/profiler.hpp"
#include "flash.hpp"
#include "options.hpp"
#include "reference.hpp"

namespace strata {

// q [B,H,N,D], k, v [B,Hkv,M,D] with H % Hkv == 0 (query head h reads KV head
// h / (H/Hkv), as repeat_interleave) -> [B,H,N,D]
// softmax(scale·q·kᵀ + bias, masked) · v. Causal is aligned bottom-right
// (query i reads key j iff j <= i + M - N; PyTorch aligns top-left). A query
// row that may read no key is a ValueError.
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

}  // namespace strata
