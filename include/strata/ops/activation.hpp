#pragma once
/// @file
/// Activations. x: any -> same shape. Derivatives are written with
/// differentiable ops so activations support double backward; GELU (erf form
/// and tanh approximation) is one fused pass each way, and falls back to its
/// composite rule when the backward itself is recorded (create_graph).
#include <cmath>

#include "elementwise.hpp"
#include "vec_math.hpp"

namespace strata {

template <class T>
Tensor<T> relu(const Tensor<T>& x) {
  return detail::unary("relu", x, [](T v) { return v > T(0) ? v : T(0); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) { return mul(g, gt(xs, T(0)).template to<T>()); });
}

enum class GeluApprox { none, tanh };

namespace detail {
inline constexpr double kInvSqrt2 = 0.70710678118654752440, kInvSqrt2Pi = 0.39894228040143267794;
inline constexpr double kSqrt2OverPi = 0.79788456080286535588, kGeluTanhC = 0.044715;

// gelu(x) = x·Φ(x), Φ(x) = (1 + erf(x/√2)) / 2, on one vector of lanes.
template <class V>
inline V gelu_lanes(V x) {
  V h = x * V::set1(0.5f);
  return fmadd(h, vec::erf(x * V::set1(static_cast<float>(kInvSqrt2))), h);
}

// dy·gelu'(x) = dy·(Φ(x) + x·φ(x)), φ(x) = e^{-x²/2}/√(2π): the e^{-x²/2} is
// the one erf(x/√2) computes on the way.
template <class V>
inline V gelu_grad_lanes(V x, V dy) {
  V gauss;
  V e = vec::erf_gauss(x * V::set1(static_cast<float>(kInvSqrt2)), gauss);
  V cdf = fmadd(e, V::set1(0.5f), V::set1(0.5f));
  return dy * fmadd(x, gauss * V::set1(static_cast<float>(kInvSqrt2Pi)), cdf);
}

// gelu_tanh(x) = ½x(1 + tanh u), u = √(2/π)(x + 0.044715·x³), as x·σ(2u) =
// x / (1 + e^{-2u}): one exp, and no cancellation in 1 + tanh u where u is
// very negative.
template <class V>
inline V gelu_tanh_lanes(V x) {
  constexpr float k2 = static_cast<float>(2 * kSqrt2OverPi), k2c = static_cast<float>(2 * kSqrt2OverPi * kGeluTanhC);
  V minus_2u = x * fmadd(x * x, V::set1(-k2c), V::set1(-k2));
  return x / (V::set1(1.0f) + vec::exp(minus_2u));
}

// dy·gelu_tanh'(x) = dy·(s + x·2u'·s(1 − s)), s = σ(2u), 1 − s = s·e^{-2u}
// (no 1 − s cancellation, and s·(s·e^{-2u}) keeps s² from underflowing),
// 2u' = 2√(2/π)(1 + 3·0.044715·x²). Where e^{-2u} > e^88 (x < -9.5) the
// gradient, below 1e-34 of dy, is 0: s·e^{-2u} would be 0·∞ there.
template <class V>
inline V gelu_tanh_grad_lanes(V x, V dy) {
  constexpr float k2 = static_cast<float>(2 * kSqrt2OverPi), k2c = static_cast<float>(2 * kSqrt2OverPi * kGeluTanhC);
  const V x2 = x * x, minus_2u = x * fmadd(x2, V::set1(-k2c), V::set1(-k2)), limit = V::set1(88.0f);
  const V e = vec::exp(min(minus_2u, limit));
  const V s = V::set1(1.0f) / (V::set1(1.0f) + e);
  const V du2 = fmadd(x2, V::set1(3 * k2c), V::set1(k2));
  return select(lt(limit, minus_2u), V::set1(0.0f), dy * fmadd(x * du2, s * (s * e), s));
}

// The scalar forms, for double: the formulas as written.
template <class T>
T gelu_scalar(T v, GeluApprox approx) {
  if (approx == GeluApprox::none) return T(0.5) * v * (T(1) + std::erf(v * T(kInvSqrt2)));
  return T(0.5) * v * (T(1) + std::tanh(T(kSqrt2OverPi) * (v + T(kGeluTanhC) * v * v * v)));
}
template <class T>
T gelu_grad_scalar(T v, T dy, GeluApprox approx) {
  if (approx == GeluApprox::none) {
    T cdf = T(0.5) * (T(1) + std::erf(v * T(kInvSqrt2)));
    T pdf = std::exp(T(-0.5) * v * v) * T(kInvSqrt2Pi);
    return dy * (cdf + v * pdf);
  }
  T t = std::tanh((v + v * v * v * T(kGeluTanhC)) * T(kSqrt2OverPi));
  T du = (v * v * (T(3) * T(kGeluTanhC)) + T(1)) * T(kSqrt2OverPi);
  return dy * ((t + T(1)) * T(0.5) + v * T(0.5) * (T(1) - t * t) * du);
}

// x: any -> fresh contiguous gelu(x), one pass.
template <class T>
Tensor<T> gelu_kernel(const Tensor<T>& x_in, GeluApprox approx) {
  Tensor<T> x = x_in.is_contiguous() ? x_in : copy_contiguous(x_in);
  Tensor<T> out(x.shape());
  const T* p = x.data();
  T* q = out.data();
  int64_t n = x.numel();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    if constexpr (std::is_same_v<T, float>) {
      if (approx == GeluApprox::none)
        vec::apply<vec::NativeVecF>(p + lo, q + lo, hi - lo, [](auto v) { return gelu_lanes(v); });
      else
        vec::apply<vec::NativeVecF>(p + lo, q + lo, hi - lo, [](auto v) { return gelu_tanh_lanes(v); });
    } else {
      for (int64_t i = lo; i < hi; ++i) q[i] = gelu_scalar(p[i], approx);
    }
  });
  return out;
}

// x, dy: same shape -> fresh contiguous dy·gelu'(x), one pass.
template <class T>
Tensor<T> gelu_backward_kernel(const Tensor<T>& x_in, const Tensor<T>& dy_in, GeluApprox approx) {
  Tensor<T> x = x_in.is_contiguous() ? x_in : copy_contiguous(x_in);
  Tensor<T> dy = dy_in.is_contiguous() ? dy_in : copy_contiguous(dy_in);
  Tensor<T> out(x.shape());
  const T* px = x.data();
  const T* pg = dy.data();
  T* q = out.data();
  int64_t n = x.numel();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    if constexpr (std::is_same_v<T, float>) {
      if (approx == GeluApprox::none)
        vec::apply2<vec::NativeVecF>(px + lo, pg + lo, q + lo, hi - lo,
                                     [](auto v, auto g) { return gelu_grad_lanes(v, g); });
      else
        vec::apply2<vec::NativeVecF>(px + lo, pg + lo, q + lo, hi - lo,
                                     [](auto v, auto g) { return gelu_tanh_grad_lanes(v, g); });
    } else {
      for (int64_t i = lo; i < hi; ++i) q[i] = gelu_grad_scalar(px[i], pg[i], approx);
    }
  });
  return out;
}
}  // namespace detail

/// gelu(x) = x·Φ(x) (erf form), or the tanh approximation of Hendrycks & Gimpel.
template <class T>
Tensor<T> gelu(const Tensor<T>& x, GeluApprox approx = GeluApprox::none) {
  const char* name = approx == GeluApprox::none ? "gelu" : "gelu_tanh";
  profiler::Scope scope(name);
  return autograd::record<T>(
      name, detail::gelu_kernel(x, approx), {x},
      [sx = autograd::SavedTensor<T>(x), approx, name](const Tensor<T>& g, autograd::Needs) {
        const Tensor<T>& xs = sx.get(name);
        // Grad mode is on here only under create_graph: then the gradient
        // must be differentiable again.
        if (!is_grad_enabled()) return autograd::Grads<T>{detail::gelu_backward_kernel(xs, g, approx)};
        if (approx == GeluApprox::none) {
          Tensor<T> cdf = (erf(xs * T(detail::kInvSqrt2)) + T(1)) * T(0.5);
          Tensor<T> pdf = exp(xs * xs * T(-0.5)) * T(detail::kInvSqrt2Pi);
          return autograd::Grads<T>{g * (cdf + xs * pdf)};
        }
        const T k = T(detail::kSqrt2OverPi), c = T(detail::kGeluTanhC);
        Tensor<T> t = tanh((xs + xs * xs * xs * c) * k);
        Tensor<T> du = (xs * xs * (T(3) * c) + T(1)) * k;
        return autograd::Grads<T>{g * ((t + T(1)) * T(0.5) + xs * T(0.5) * (T(1) - t * t) * du)};
      });
}

template <class T>
Tensor<T> silu(const Tensor<T>& x) {
  return detail::unary("silu", x, [](T v) { return v / (T(1) + std::exp(-v)); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) {
                         Tensor<T> s = sigmoid(xs);
                         return g * s * (xs * (T(1) - s) + T(1));
                       });
}

/// softplus(x) = log(1 + exp(beta·x)) / beta, linear above `threshold` as in PyTorch.
template <class T>
Tensor<T> softplus(const Tensor<T>& x, Scalar<T> beta = T(1), Scalar<T> threshold = T(20)) {
  check<ValueError>(beta > T(0), "softplus: beta must be positive, got ", beta);
  return detail::unary(
      "softplus", x,
      [=](T v) { return v * beta > threshold ? v : std::log1p(std::exp(v * beta)) / beta; },
      [=](const Tensor<T>& g, const Tensor<T>& xs) {
        // Slope 1 where the forward is linear, as PyTorch's backward.
        Tensor<T> bx = xs * beta;
        return g * where(gt(bx, threshold), detail::scalar_tensor(T(1)), sigmoid(bx));
      });
}

}  // namespace strata
