#pragma once
/// @file
/// Inverted dropout: in training, each element is zeroed with probability p
/// and the survivors are scaled by 1/(1-p), so evaluation needs no rescaling.
/// Element i of the mask is a pure function of the generator's seed and
/// counter, so the mask is the same for any thread count.
#include <cstdint>

#include "../autograd/node.hpp"
#include "../core/generator.hpp"
#include "../core/parallel.hpp"
#include "tensor_ops.hpp"
#include "elementwise.hpp"

namespace strata {

/// x: any -> same shape. Identity when !training or p == 0.
template <class T>
Tensor<T> dropout(const Tensor<T>& x, double p, bool training, Generator& gen = default_generator()) {
  profiler::Scope scope("dropout");
  check<ValueError>(p >= 0.0 && p < 1.0, "dropout: probability must be in [0, 1), got ", p);
  if (!training || p == 0.0) return x;
  const T scale = static_cast<T>(1.0 / (1.0 - p));
  int64_t n = x.numel();
  uint64_t base = gen.reserve(static_cast<uint64_t>(n));
  // mask[i] is 0 or 1/(1-p), in x's row-major logical order.
  Tensor<T> mask(x.shape());
  T* m = mask.data();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) m[i] = gen.uniform_at(base, static_cast<uint64_t>(i)) < p ? T(0) : scale;
  });
  Tensor<T> out = detail::zip<T>(x, mask, [](T a, T b) { return static_cast<T>(a * b); }, "dropout");
  return autograd::record<T>("dropout", out, {x},
                             [mask](const Tensor<T>& g, autograd::Needs) { return autograd::Grads<T>{mul(g, mask)}; });
}

}  // namespace strata
