#pragma once
/// @file
/// Elementwise kernels: map (one input) and zip (two inputs, broadcast) into a
/// fresh contiguous tensor, parallel over fixed chunks. Every elementwise op
/// in ops/ is one of these plus its backward rule.
#include <array>
#include <cstdint>

#include "iterate.hpp"
#include "parallel.hpp"
#include "tensor.hpp"

namespace strata::detail {

// out[i] = f(a[i]) for R = result element type.
template <class R, class A, class F>
Tensor<R> map(const Tensor<A>& a, F f) {
  Tensor<R> out(a.shape());
  R* o = out.data();
  int64_t n = a.numel();
  if (a.is_contiguous()) {
    const A* p = a.data();
    parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) o[i] = f(p[i]);
    });
    return out;
  }
  Strides os = out.strides();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for_each_run<2>(a.shape(), {os, a.strides()}, lo, hi, [&](auto off, auto inner, int64_t len) {
      const A* p = a.data() + off[1];
      R* q = o + off[0];
      if (inner[1] == 1) {  // a contiguous run (permuted or sliced outer dims): let it vectorize
        for (int64_t i = 0; i < len; ++i) q[i] = f(p[i]);
      } else {
        for (int64_t i = 0; i < len; ++i) q[i] = f(p[i * inner[1]]);
      }
    });
  });
  return out;
}

// out = f(a, b) with NumPy broadcasting; `op` names the caller in errors.
template <class R, class A, class B, class F>
Tensor<R> zip(const Tensor<A>& a, const Tensor<B>& b, F f, const char* op) {
  Shape shape = a.shape() == b.shape() ? a.shape() : broadcast_shapes(a.shape(), b.shape(), op);
  Tensor<R> out(shape);
  R* o = out.data();
  int64_t n = out.numel();
  const A* pa = a.data();
  const B* pb = b.data();
  if (a.shape() == shape && b.shape() == shape && a.is_contiguous() && b.is_contiguous()) {
    parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) o[i] = f(pa[i], pb[i]);
    });
    return out;
  }
  std::array<Strides, 3> st{out.strides(), broadcast_strides(a.shape(), a.strides(), shape),
                            broadcast_strides(b.shape(), b.strides(), shape)};
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for_each_run<3>(shape, st, lo, hi, [&](auto off, auto inner, int64_t len) {
      const A* x = pa + off[1];
      const B* y = pb + off[2];
      R* q = o + off[0];
      if (inner[1] == 1 && inner[2] == 1) {
        for (int64_t i = 0; i < len; ++i) q[i] = f(x[i], y[i]);
      } else if (inner[1] == 1 && inner[2] == 0) {
        const B yv = *y;
        for (int64_t i = 0; i < len; ++i) q[i] = f(x[i], yv);
      } else if (inner[1] == 0 && inner[2] == 1) {
        const A xv = *x;
        for (int64_t i = 0; i < len; ++i) q[i] = f(xv, y[i]);
      } else {
        for (int64_t i = 0; i < len; ++i) q[i] = f(x[i * inner[1]], y[i * inner[2]]);
      }
    });
  });
  return out;
}

// out = f(a, b, c) with broadcasting (where, clamp with tensor bounds, ...).
template <class R, class A, class B, class C, class F>
Tensor<R> zip3(const Tensor<A>& a, const Tensor<B>& b, const Tensor<C>& c, F f, const char* op) {
  Shape shape = broadcast_shapes(broadcast_shapes(a.shape(), b.shape(), op), c.shape(), op);
  Tensor<R> out(shape);
  R* o = out.data();
  int64_t n = out.numel();
  std::array<Strides, 4> st{out.strides(), broadcast_strides(a.shape(), a.strides(), shape),
                            broadcast_strides(b.shape(), b.strides(), shape),
                            broadcast_strides(c.shape(), c.strides(), shape)};
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for_each_run<4>(shape, st, lo, hi, [&](auto off, auto inner, int64_t len) {
      for (int64_t i = 0; i < len; ++i)
        o[off[0] + i] =
            f(a.data()[off[1] + i * inner[1]], b.data()[off[2] + i * inner[2]], c.data()[off[3] + i * inner[3]]);
    });
  });
  return out;
}

// Writes f(dst[i], src[i]) into dst in place, src broadcast to dst's shape.
template <class T, class F>
void update(const Tensor<T>& dst, const Tensor<T>& src, F f, const char* op) {
  Shape b = broadcast_shapes(dst.shape(), src.shape(), op);
  check<ShapeError>(b == dst.shape(), op, ": cannot broadcast ", src.shape(), " into the destination of shape ",
                    dst.shape());
  T* d = dst.data();
  const T* s = src.data();
  int64_t n = dst.numel();
  std::array<Strides, 2> st{dst.strides(), broadcast_strides(src.shape(), src.strides(), dst.shape())};
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for_each_run<2>(dst.shape(), st, lo, hi, [&](auto off, auto inner, int64_t len) {
      T* x = d + off[0];
      const T* y = s + off[1];
      if (inner[0] == 1 && inner[1] == 1) {
        for (int64_t i = 0; i < len; ++i) x[i] = f(x[i], y[i]);
      } else {
        for (int64_t i = 0; i < len; ++i) x[i * inner[0]] = f(x[i * inner[0]], y[i * inner[1]]);
      }
    });
  });
}

}  // namespace strata::detail
