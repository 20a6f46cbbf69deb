#pragma once
/// @file
/// softmax and log_softmax along one axis, stable (the row max is subtracted).
/// The forward is one fused kernel; the backward rules recompute softmax from
/// the saved input, so they are differentiable again.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/parallel.hpp"
#include "tensor_ops.hpp"
#include "elementwise.hpp"
#include "reduce.hpp"

namespace strata {

namespace detail {

// x viewed as [outer, n, inner] with the axis in the middle. When inner > 1
// a task handles a strip of up to kStrip neighbouring rows at once, so the
// inner loops run over contiguous memory.
template <class T, bool Log>
Tensor<T> softmax_kernel(const Tensor<T>& x_in, int axis) {
  Tensor<T> x = x_in.is_contiguous() ? x_in : copy_contiguous(x_in);
  Tensor<T> out(x.shape());
  int64_t outer = 1, n = 1, inner = 1;
  for (int d = 0; d < x.ndim(); ++d) {
    if (d < axis) outer *= x.shape()[d];
    else if (d == axis) n = x.shape()[d];
    else inner *= x.shape()[d];
  }
  if (out.numel() == 0) return out;
  const T* src = x.data();
  T* dst = out.data();
  constexpr int64_t kStrip = 64;
  int64_t strips = (inner + kStrip - 1) / kStrip;
  int64_t tasks = outer * strips;
  int64_t per_task = n * std::min(inner, kStrip);
  int64_t grain = std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(per_task, 1));
  parallel_for(tasks, grain, [&](int64_t lo, int64_t hi) {
    std::array<T, kStrip> mx;
    std::array<double, kStrip> sm;
    for (int64_t t = lo; t < hi; ++t) {
      int64_t o = t / strips, i0 = (t % strips) * kStrip, w = std::min(kStrip, inner - i0);
      const T* p = src + o * n * inner + i0;
      T* q = dst + o * n * inner + i0;
      for (int64_t i = 0; i < w; ++i) {
        mx[static_cast<std::size_t>(i)] = -std::numeric_limits<T>::infinity();
        sm[static_cast<std::size_t>(i)] = 0;
      }
      for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < w; ++i) {
          T v = p[j * inner + i];
          T& m = mx[static_cast<std::size_t>(i)];
          m = (v > m || v != v) ? v : m;
        }
      // A row that is all -inf would give -inf - -inf = NaN; PyTorch gives NaN too.
      for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < w; ++i) {
          T e = std::exp(p[j * inner + i] - mx[static_cast<std::size_t>(i)]);
          sm[static_cast<std::size_t>(i)] += static_cast<double>(e);
          if constexpr (!Log) q[j * inner + i] = e;
        }
      for (int64_t i = 0; i < w; ++i) {
        if constexpr (Log) sm[static_cast<std::size_t>(i)] = std::log(sm[static_cast<std::size_t>(i)]);
        else sm[static_cast<std::size_t>(i)] = 1.0 / sm[static_cast<std::size_t>(i)];
      }
      for (int64_t j = 0; j < n; ++j)
        for (int64_t i = 0; i < w; ++i) {
          if constexpr (Log)
            q[j * inner + i] = static_cast<T>(p[j * inner + i] - mx[static_cast<std::size_t>(i)] -
                                              static_cast<T>(sm[static_cast<std::size_t>(i)]));
          else
            q[j * inner + i] = static_cast<T>(q[j * inner + i] * static_cast<T>(sm[static_cast<std::size_t>(i)]));
        }
    }
  });
  return out;
}

}  // namespace detail

/// x: any, axis -> same shape; exp(x) / sum(exp(x), axis)
template <class T>
Tensor<T> softmax(const Tensor<T>& x, int64_t axis) {
  profiler::Scope scope("softmax");
  int a = wrap_axis(axis, x.ndim(), "softmax");
  Tensor<T> out = detail::softmax_kernel<T, false>(x, a);
  return autograd::record<T>("softmax", out, {x}, [sx = autograd::SavedTensor<T>(x), a](const Tensor<T>& g, autograd::Needs) {
    const Tensor<T>& xs = sx.get("softmax");
    Tensor<T> y = softmax(xs, a);
    return autograd::Grads<T>{mul(y, sub(g, sum(mul(g, y), a, true)))};
  });
}

/// x: any, axis -> same shape; x - logsumexp(x, axis)
template <class T>
Tensor<T> log_softmax(const Tensor<T>& x, int64_t axis) {
  profiler::Scope scope("log_softmax");
  int a = wrap_axis(axis, x.ndim(), "log_softmax");
  Tensor<T> out = detail::softmax_kernel<T, true>(x, a);
  return autograd::record<T>("log_softmax", out, {x},
                             [sx = autograd::SavedTensor<T>(x), a](const Tensor<T>& g, autograd::Needs) {
                               const Tensor<T>& xs = sx.get("log_softmax");
                               return autograd::Grads<T>{sub(g, mul(softmax(xs, a), sum(g, a, true)))};
                             });
}

}  // namespace strata
