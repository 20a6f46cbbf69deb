#pragma once
/// @file
/// The reference attention: materialized [B,H,N,M] scores through ordinary
/// differentiable ops (matmul, add, where, softmax, matmul). It is the oracle
/// the flash kernels are tested against, supports every option, and is
/// differentiable to any order. Memory O(B·H·N·M).
#include <limits>

#include "../ops/elementwise.hpp"
#include "../ops/linalg.hpp"
#include "../ops/softmax.hpp"
#include "options.hpp"

namespace strata::detail {

// [B,1,N,M] (or [B,H,N,M] with a boolean tensor): true where every mask allows.
inline Tensor<bool> combined_mask(const MaskPlan& p) {
  const AttnDims& d = p.d;
  Tensor<bool> s(Shape{d.B, 1, d.N, d.M});
  bool* o = s.data();
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t i = 0; i < d.N; ++i)
      for (int64_t j = 0; j < d.M; ++j) o[(b * d.N + i) * d.M + j] = p.structural(b, i, j);
  if (!p.mask.defined()) return s;
  return logical_and(s, p.mask);
}

// q [B,H,N,D], k, v [B,Hkv,M,D] -> [B,H,N,D]
template <class T>
Tensor<T> attention_reference(const Tensor<T>& q, const Tensor<T>& k, const Tensor<T>& v, const AttentionOptions<T>& opt,
                              const MaskPlan& plan, double scale) {
  profiler::Scope scope("attention_reference");
  const AttnDims& d = plan.d;
  int64_t G = d.group();
  // Grouped-query attention as a broadcast batch dim: query heads h = kvh·G + g
  // share KV head kvh (repeat_interleave order), without copying k or v.
  Tensor<T> q5 = q.reshape({d.B, d.Hkv, G, d.N, d.D});
  Tensor<T> k5 = k.unsqueeze(2), v5 = v.unsqueeze(2);
  Tensor<T> s = matmul(q5, k5.transpose(-1, -2)).reshape({d.B, d.H, d.N, d.M});
  s = mul(s, scalar_tensor(static_cast<T>(scale)));
  if (opt.bias.defined()) s = add(s, opt.bias);
  if (plan.any()) s = where(combined_mask(plan), s, scalar_tensor(-std::numeric_limits<T>::infinity()));
  Tensor<T> p = softmax(s, -1).reshape({d.B, d.Hkv, G, d.N, d.M});
  return matmul(p, v5).reshape({d.B, d.H, d.N, d.D});
}

}  // namespace strata::detail
