#pragma once
/// @file
/// layer_norm and rms_norm over the trailing `normalized_shape` dims. As in
/// PyTorch, the variance is the biased one (divided by N, not N - 1).
///
/// Each is one fused pass per row forward (saving the row's mean and 1/std)
/// and one backward pass over the rows that yields dx and, through per-chunk
/// partial sums combined in chunk order, dweight and dbias (chunks depend on
/// the shape only, so the result is bitwise the same for any thread count).
/// When the backward itself is recorded (create_graph), the gradients come
/// from the same formulas written with differentiable ops instead, so double
/// backward keeps working.
#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

#include "../core/parallel.hpp"
#include "tensor_ops.hpp"
#include "elementwise.hpp"
#include "reduce.hpp"

namespace strata {

namespace detail {
// The trailing axes that `normalized_shape` names, after checking x ends in it.
template <class T>
std::vector<int64_t> normalized_axes(const Tensor<T>& x, const Shape& normalized_shape, const char* op) {
  int k = normalized_shape.ndim(), lead = x.ndim() - k;
  bool ok = k >= 1 && lead >= 0;
  for (int i = 0; ok && i < k; ++i) ok = x.shape()[lead + i] == normalized_shape[i];
  check<ShapeError>(ok, op, ": input of shape ", x.shape(), " does not end in normalized_shape ", normalized_shape);
  std::vector<int64_t> axes;
  for (int i = 0; i < k; ++i) axes.push_back(lead + i);
  return axes;
}

template <class T>
void check_affine(const Tensor<T>& p, const Shape& normalized_shape, const char* op, const char* what) {
  if (p.defined())
    check<ShapeError>(p.shape() == normalized_shape, op, ": ", what, " of shape ", p.shape(),
                      " does not match normalized_shape ", normalized_shape);
}

template <class T>
inline constexpr bool kFusedNorm = std::is_same_v<T, float> || std::is_same_v<T, double>;

template <class T>
Tensor<T> contiguous_data(const Tensor<T>& t) {
  return !t.defined() || t.is_contiguous() ? t : copy_contiguous(t);
}

// Σ term(i) for i < n in 16 interleaved partial sums, combined pairwise: the
// loop vectorizes without reassociation, and the order depends on n only.
template <class T, class F>
inline T lane_sum(int64_t n, F term) {
  constexpr int kLanes = 16;
  T acc[kLanes] = {};
  int64_t i = 0;
  for (; i + kLanes <= n; i += kLanes)
    for (int j = 0; j < kLanes; ++j) acc[j] += term(i + j);
  for (int j = 0; i < n; ++i, ++j) acc[j] += term(i);
  for (int w = kLanes / 2; w >= 1; w /= 2)
    for (int j = 0; j < w; ++j) acc[j] += acc[j + w];
  return acc[0];
}

// Rows of n features: the unit of work of the fused norms.
struct NormRows {
  int64_t rows, n;
  // Rows per chunk of the parameter-gradient sums: about 8192 elements.
  int64_t chunk_rows() const { return std::max<int64_t>(1, 8192 / std::max<int64_t>(n, 1)); }
  int64_t chunks() const { return (rows + chunk_rows() - 1) / chunk_rows(); }
  int64_t row_grain() const { return std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(n, 1)); }
};

// y = (x - mean)·rstd [·w] [+ b] per row; saves mean and rstd (Rms: no
// mean, rstd = 1/sqrt(mean(x²) + eps)).
template <bool Rms, class T>
void norm_forward_rows(NormRows s, const T* x, const T* w, const T* b, T eps, T* y, T* mu, T* rstd) {
  parallel_for(s.rows, s.row_grain(), [&](int64_t lo, int64_t hi) {
    for (int64_t r = lo; r < hi; ++r) {
      const T* xr = x + r * s.n;
      T* yr = y + r * s.n;
      T m = 0;
      if constexpr (!Rms) m = lane_sum<T>(s.n, [&](int64_t i) { return xr[i]; }) / static_cast<T>(s.n);
      T v = lane_sum<T>(s.n, [&](int64_t i) { return (xr[i] - m) * (xr[i] - m); }) / static_cast<T>(s.n);
      T rs = T(1) / std::sqrt(v + eps);
      if constexpr (!Rms) mu[r] = m;
      rstd[r] = rs;
      if (w && b)
        for (int64_t i = 0; i < s.n; ++i) yr[i] = (xr[i] - m) * rs * w[i] + b[i];
      else if (w)
        for (int64_t i = 0; i < s.n; ++i) yr[i] = (xr[i] - m) * rs * w[i];
      else if (b)
        for (int64_t i = 0; i < s.n; ++i) yr[i] = (xr[i] - m) * rs + b[i];
      else
        for (int64_t i = 0; i < s.n; ++i) yr[i] = (xr[i] - m) * rs;
    }
  });
}

// dx of one row: with xhat = (x - mu)·rstd and dxhat = dy·w (dy without weight),
//   dx = rstd·(dxhat - mean(dxhat) - xhat·mean(dxhat·xhat))   (Rms: no mean(dxhat) term).
template <bool Rms, bool HasW, class T>
inline void norm_dx_row(int64_t n, const T* g, const T* xr, const T* w, T mu, T rs, T* d) {
  auto dxhat = [&](int64_t i) {
    if constexpr (HasW) return g[i] * w[i];
    else return g[i];
  };
  const T inv_n = T(1) / static_cast<T>(n);
  T a = Rms ? T(0) : lane_sum<T>(n, dxhat) * inv_n;
  T b = lane_sum<T>(n, [&](int64_t i) { return dxhat(i) * ((xr[i] - mu) * rs); }) * inv_n;
  for (int64_t i = 0; i < n; ++i) d[i] = rs * (dxhat(i) - a - (xr[i] - mu) * rs * b);
}

// dx (as norm_dx_row), dw = Σ_rows dy·xhat and db = Σ_rows dy; each of dx,
// dw, db may be null (not needed). Partial sums per chunk are in double.
template <bool Rms, class T>
void norm_backward_rows(NormRows s, const T* dy, const T* x, const T* mu, const T* rstd, const T* w, T* dx, T* dw,
                        T* db) {
  const int64_t n = s.n, per = s.chunk_rows(), chunks = s.chunks();
  std::vector<double> pw(dw ? static_cast<std::size_t>(chunks * n) : 0), pb(db ? static_cast<std::size_t>(chunks * n) : 0);
  int64_t grain = std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(per * n, 1));
  parallel_for(chunks, grain, [&](int64_t clo, int64_t chi) {
    for (int64_t c = clo; c < chi; ++c) {
      double* cw = dw ? pw.data() + c * n : nullptr;
      double* cb = db ? pb.data() + c * n : nullptr;
      for (int64_t r = c * per; r < std::min(s.rows, (c + 1) * per); ++r) {
        const T* g = dy + r * n;
        const T* xr = x + r * n;
        const T m = Rms ? T(0) : mu[r], rs = rstd[r];
        if (dx && w) norm_dx_row<Rms, true>(n, g, xr, w, m, rs, dx + r * n);
        else if (dx) norm_dx_row<Rms, false>(n, g, xr, w, m, rs, dx + r * n);
        if (cw)
          for (int64_t i = 0; i < n; ++i) cw[i] += static_cast<double>(g[i] * ((xr[i] - m) * rs));
        if (cb)
          for (int64_t i = 0; i < n; ++i) cb[i] += static_cast<double>(g[i]);
      }
    }
  });
  auto combine = [&](const std::vector<double>& part, T* out) {
    for (int64_t i = 0; i < n; ++i) {
      double acc = 0;
      for (int64_t c = 0; c < chunks; ++c) acc += part[static_cast<std::size_t>(c * n + i)];
      out[i] = static_cast<T>(acc);
    }
  };
  if (dw) combine(pw, dw);
  if (db) combine(pb, db);
}

// The same gradients from differentiable ops, for create_graph.
template <class T>
Grads<T> norm_backward_composite(bool rms, const Tensor<T>& g, const Tensor<T>& x, const Tensor<T>& w,
                                 const Tensor<T>& b, const std::vector<int64_t>& axes, double eps, Needs need) {
  Tensor<T> c = rms ? x : sub(x, mean(x, axes, true));
  Tensor<T> rstd = rsqrt(add(mean(mul(c, c), axes, true), scalar_tensor(static_cast<T>(eps))));
  Tensor<T> xhat = mul(c, rstd);
  Tensor<T> dxhat = w.defined() ? mul(g, w) : g;
  Grads<T> out(3);
  if (need[0]) {
    Tensor<T> inner = sub(dxhat, mul(xhat, mean(mul(dxhat, xhat), axes, true)));
    if (!rms) inner = sub(inner, mean(dxhat, axes, true));
    out[0] = mul(rstd, inner);
  }
  if (need[1] && w.defined()) out[1] = sum_to(mul(g, xhat), w.shape());
  if (need[2] && b.defined()) out[2] = sum_to(g, b.shape());
  return out;
}

// Forward of either norm with the backward recorded beside it.
template <bool Rms, class T>
Tensor<T> fused_norm(const char* name, const Tensor<T>& x_in, const Shape& normalized_shape,
                     const std::vector<int64_t>& axes, const Tensor<T>& weight, const Tensor<T>& bias, double eps) {
  NormRows s{0, normalized_shape.numel()};
  s.rows = s.n > 0 ? x_in.numel() / s.n : 0;
  Tensor<T> x = contiguous_data(x_in), w = contiguous_data(weight), b = contiguous_data(bias);
  Tensor<T> y(x.shape()), mu(Shape{s.rows}), rstd(Shape{s.rows});
  norm_forward_rows<Rms>(s, x.data(), w.defined() ? w.data() : nullptr, b.defined() ? b.data() : nullptr,
                         static_cast<T>(eps), y.data(), mu.data(), rstd.data());
  return autograd::record<T>(
      name, y, {x_in, weight, bias},
      [sx = SavedTensor<T>(x_in), sw = SavedTensor<T>(weight), sb = SavedTensor<T>(bias), mu, rstd, s, axes, eps,
       name](const Tensor<T>& g, Needs need) {
        const Tensor<T>& xs = sx.get(name);
        const Tensor<T>& ws = sw.get(name);
        const Tensor<T>& bs = sb.get(name);
        // Grad mode is on here only under create_graph.
        if (is_grad_enabled()) return norm_backward_composite(Rms, g, xs, ws, bs, axes, eps, need);
        Tensor<T> gc = contiguous_data(g), xc = contiguous_data(xs), wc = contiguous_data(ws);
        Grads<T> out(3);
        if (need[0]) out[0] = Tensor<T>(xs.shape());
        if (need[1] && ws.defined()) out[1] = Tensor<T>(ws.shape());
        if (need[2] && bs.defined()) out[2] = Tensor<T>(bs.shape());
        auto ptr = [](const Tensor<T>& t) { return t.defined() ? t.data() : nullptr; };
        norm_backward_rows<Rms>(s, gc.data(), xc.data(), mu.data(), rstd.data(), ptr(wc), ptr(out[0]), ptr(out[1]),
                                ptr(out[2]));
        return out;
      });
}
}  // namespace detail

/// x: [..., *normalized_shape], weight, bias: normalized_shape or undefined -> x.shape
template <class T>
Tensor<T> layer_norm(const Tensor<T>& x, const Shape& normalized_shape, const Tensor<T>& weight = Tensor<T>(),
                     const Tensor<T>& bias = Tensor<T>(), double eps = 1e-5) {
  profiler::Scope scope("layer_norm");
  auto axes = detail::normalized_axes(x, normalized_shape, "layer_norm");
  detail::check_affine(weight, normalized_shape, "layer_norm", "weight");
  detail::check_affine(bias, normalized_shape, "layer_norm", "bias");
  check<ValueError>(eps >= 0, "layer_norm: eps must be non-negative, got ", eps);
  if constexpr (detail::kFusedNorm<T>) {
    return detail::fused_norm<false>("layer_norm", x, normalized_shape, axes, weight, bias, eps);
  } else {
    Tensor<T> c = sub(x, mean(x, axes, true));
    Tensor<T> v = mean(mul(c, c), axes, true);
    Tensor<T> y = mul(c, rsqrt(add(v, detail::scalar_tensor(static_cast<T>(eps)))));
    if (weight.defined()) y = mul(y, weight);
    if (bias.defined()) y = add(y, bias);
    return y;
  }
}

/// x: [..., *normalized_shape], weight: normalized_shape or undefined -> x.shape
/// x / sqrt(mean(x², trailing dims) + eps) · weight
template <class T>
Tensor<T> rms_norm(const Tensor<T>& x, const Shape& normalized_shape, const Tensor<T>& weight = Tensor<T>(),
                   double eps = 1e-6) {
  profiler::Scope scope("rms_norm");
  auto axes = detail::normalized_axes(x, normalized_shape, "rms_norm");
  detail::check_affine(weight, normalized_shape, "rms_norm", "weight");
  check<ValueError>(eps >= 0, "rms_norm: eps must be non-negative, got ", eps);
  if constexpr (detail::kFusedNorm<T>) {
    return detail::fused_norm<true>("rms_norm", x, normalized_shape, axes, weight, Tensor<T>(), eps);
  } else {
    Tensor<T> ms = mean(mul(x, x), axes, true);
    Tensor<T> y = mul(x, rsqrt(add(ms, detail::scalar_tensor(static_cast<T>(eps)))));
    return weight.defined() ? mul(y, weight) : y;
  }
}

}  // namespace strata
