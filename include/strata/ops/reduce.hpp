#pragma once
/// @file
/// Reductions over any set of axes: mean, var, max, min, logsumexp, and (no
/// gradient) argmax and median, on the kernels of ops/sum.hpp (with sum and
/// sum_to). The summation order is fixed by the shape alone, so results are
/// bitwise the same for any thread count.
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/tensor.hpp"
#include "elementwise.hpp"
#include "shape.hpp"
#include "sum.hpp"

namespace strata {

template <class T>
Tensor<T> mean(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false) {
  profiler::Scope scope("mean");
  auto mask = axes.mask(x.ndim(), "mean");
  int64_t n = 1;
  for (int d = 0; d < x.ndim(); ++d)
    if (mask[static_cast<std::size_t>(d)]) n *= x.shape()[d];
  check<ValueError>(n > 0, "mean: cannot average over an empty set of elements (shape ", x.shape(), ")");
  return mul(sum(x, axes, keepdim), detail::scalar_tensor(static_cast<T>(1.0 / static_cast<double>(n))));
}

/// Variance with Bessel's correction by default (correction = 1), as in PyTorch.
template <class T>
Tensor<T> var(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false, int64_t correction = 1) {
  profiler::Scope scope("var");
  auto mask = axes.mask(x.ndim(), "var");
  int64_t n = 1;
  for (int d = 0; d < x.ndim(); ++d)
    if (mask[static_cast<std::size_t>(d)]) n *= x.shape()[d];
  check<ValueError>(n - correction > 0, "var: ", n, " elements are too few for correction ", correction);
  Tensor<T> c = sub(x, mean(x, axes, true));
  return mul(sum(mul(c, c), axes, keepdim), detail::scalar_tensor(static_cast<T>(1.0 / static_cast<double>(n - correction))));
}

namespace detail {
template <class T, bool Max>
Tensor<T> extreme(const Tensor<T>& x, const Axes& axes, bool keepdim, const char* name) {
  profiler::Scope scope(name);
  check<ShapeError>(x.numel() > 0, name, ": cannot reduce an empty tensor of shape ", x.shape());
  auto mask = axes.mask(x.ndim(), name);
  Tensor<T> out = reduce(x, mask, keepdim, ExtremeReducer<T, Max>{});
  Shape kept = plan_reduce(x, mask, true).kept_shape;
  // The gradient goes to the extreme elements, split evenly between ties.
  return autograd::record<T>(name, out, {x},
                             [sx = autograd::SavedTensor<T>(x), so = autograd::SavedTensor<T>(out.detach()), kept,
                              mask, name](const Tensor<T>& g, autograd::Needs) {
                               const Tensor<T>& xs = sx.get(name);
                               const Tensor<T>& outs = so.get(name);  // read by the backward: in-place writes are caught
                               Tensor<T> hit = eq(xs, unreduce(outs, kept, xs.shape())).template to<T>();
                               Tensor<T> count = reduce(hit, mask, true, SumReducer<T>{});
                               return autograd::Grads<T>{mul(unreduce(g, kept, xs.shape()), div(hit, count))};
                             });
}
}  // namespace detail

template <class T>
Tensor<T> max(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false) {
  return detail::extreme<T, true>(x, axes, keepdim, "max");
}
template <class T>
Tensor<T> min(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false) {
  return detail::extreme<T, false>(x, axes, keepdim, "min");
}

/// log(sum(exp(x))) over axes, stable: the max is subtracted first. The max is
/// a constant of the identity lse(x) = m + log(sum(exp(x - m))), so it is
/// detached and the gradient stays exact.
template <class T>
Tensor<T> logsumexp(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false) {
  profiler::Scope scope("logsumexp");
  Tensor<T> m;
  {
    NoGradGuard ng;
    m = max(x, axes, true);
    m = where(isfinite(m), m, detail::scalar_tensor(T(0)));
  }
  Tensor<T> r = add(log(sum(exp(sub(x, m)), axes, true)), m);
  if (keepdim) return r;
  auto mask = axes.mask(x.ndim(), "logsumexp");
  std::vector<int64_t> s;
  for (int d = 0; d < x.ndim(); ++d)
    if (!mask[static_cast<std::size_t>(d)]) s.push_back(x.shape()[d]);
  return r.reshape(s);
}

template <class T>
Tensor<bool> isfinite(const Tensor<T>& x) {
  return detail::map<bool>(x, [](T v) { return static_cast<bool>(std::isfinite(static_cast<double>(v))); });
}

namespace detail {
// Rows of x along `axis` (the axis moved last, contiguous) and the shape of a
// result with one value per row.
template <class T>
std::pair<Tensor<T>, Shape> rows_along(const Tensor<T>& x, int axis, bool keepdim) {
  NoGradGuard ng;
  std::vector<int64_t> perm;
  Shape out_shape;
  for (int d = 0; d < x.ndim(); ++d) {
    if (d != axis) perm.push_back(d);
    if (d != axis || keepdim) out_shape.push_back(d == axis ? 1 : x.shape()[d]);
  }
  perm.push_back(axis);
  return {x.permute(perm).contiguous(), out_shape};
}
}  // namespace detail

namespace detail {
// out[r] = f(row r of x along axis, n, scratch) for every other position; no gradient.
template <class R, class T, class F>
Tensor<R> reduce_rows(const Tensor<T>& x, int64_t axis, bool keepdim, const char* op, F f) {
  int a = wrap_axis(axis, x.ndim(), op);
  check<ShapeError>(x.ndim() > 0 && x.shape()[a] > 0, op, ": cannot reduce an empty axis of shape ", x.shape());
  auto rows_shape = rows_along(x, a, keepdim);  // no structured binding: clang 14 cannot capture one
  const Tensor<T>& rows = rows_shape.first;
  int64_t n = x.shape()[a];
  Tensor<R> out(rows_shape.second);
  parallel_for(out.numel(), std::max<int64_t>(1, kParallelThreshold / n), [&](int64_t lo, int64_t hi) {
    std::vector<T> scratch;
    for (int64_t r = lo; r < hi; ++r) out.data()[r] = f(rows.data() + r * n, n, scratch);
  });
  return out;
}
}  // namespace detail

/// Index of the largest value along axis (the first one on ties, NaN wins); no gradient.
template <class T>
Tensor<int64_t> argmax(const Tensor<T>& x, int64_t axis, bool keepdim = false) {
  return detail::reduce_rows<int64_t>(x, axis, keepdim, "argmax", [](const T* q, int64_t n, std::vector<T>&) {
    int64_t best = 0;
    for (int64_t j = 1; j < n; ++j)
      if (q[j] > q[best] || (q[j] != q[j] && q[best] == q[best])) best = j;
    return best;
  });
}

/// Median along axis; for an even count the lower of the two middle values,
/// as PyTorch does. No gradient.
template <class T>
Tensor<T> median(const Tensor<T>& x, int64_t axis, bool keepdim = false) {
  return detail::reduce_rows<T>(x, axis, keepdim, "median", [](const T* q, int64_t n, std::vector<T>& buf) {
    buf.assign(q, q + n);
    auto mid = buf.begin() + (n - 1) / 2;
    std::nth_element(buf.begin(), mid, buf.end());
    return *mid;
  });
}

// x reduced (summed) to `shape`, which x's shape broadcasts from: the
// gradient of a broadcast.
}  // namespace strata
