#pragma once
/// @file
/// Activations. x: any -> same shape. Derivatives are written with
/// differentiable ops so activations support double backward; GELU (erf form)
/// is one fused pass each way, and falls back to its composite rule when the
/// backward itself is recorded (create_graph).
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

// x: any -> fresh contiguous gelu(x), one pass.
template <class T>
Tensor<T> gelu_kernel(const Tensor<T>& x_in) {
  Tensor<T> x = x_in.is_contiguous() ? x_in : copy_contiguous(x_in);
  Tensor<T> out(x.shape());
  const T* p = x.data();
  T* q = out.data();
  int64_t n = x.numel();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    if constexpr (std::is_same_v<T, float>) {
      vec::apply<vec::NativeVecF>(p + lo, q + lo, hi - lo, [](auto v) { return gelu_lanes(v); });
    } else {
      for (int64_t i = lo; i < hi; ++i) q[i] = T(0.5) * p[i] * (T(1) + std::erf(p[i] * T(kInvSqrt2)));
    }
  });
  return out;
}

// x, dy: same shape -> fresh contiguous dy·gelu'(x), one pass.
template <class T>
Tensor<T> gelu_backward_kernel(const Tensor<T>& x_in, const Tensor<T>& dy_in) {
  Tensor<T> x = x_in.is_contiguous() ? x_in : copy_contiguous(x_in);
  Tensor<T> dy = dy_in.is_contiguous() ? dy_in : copy_contiguous(dy_in);
  Tensor<T> out(x.shape());
  const T* px = x.data();
  const T* pg = dy.data();
  T* q = out.data();
  int64_t n = x.numel();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    if constexpr (std::is_same_v<T, float>) {
      vec::apply2<vec::NativeVecF>(px + lo, pg + lo, q + lo, hi - lo, [](auto v, auto g) { return gelu_grad_lanes(v, g); });
    } else {
      for (int64_t i = lo; i < hi; ++i) {
        T cdf = T(0.5) * (T(1) + std::erf(px[i] * T(kInvSqrt2)));
        T pdf = std::exp(T(-0.5) * px[i] * px[i]) * T(kInvSqrt2Pi);
        q[i] = pg[i] * (cdf + px[i] * pdf);
      }
    }
  });
  return out;
}
}  // namespace detail

/// gelu(x) = x·Φ(x) (erf form), or the tanh approximation of Hendrycks & Gimpel.
template <class T>
Tensor<T> gelu(const Tensor<T>& x, GeluApprox approx = GeluApprox::none) {
  constexpr T kSqrt2OverPi = T(0.79788456080286535588), kC = T(0.044715);
  if (approx == GeluApprox::none) {
    profiler::Scope scope("gelu");
    return autograd::record<T>("gelu", detail::gelu_kernel(x), {x},
                               [sx = autograd::SavedTensor<T>(x)](const Tensor<T>& g, autograd::Needs) {
                                 const Tensor<T>& xs = sx.get("gelu");
                                 // Grad mode is on here only under create_graph: then
                                 // the gradient must be differentiable again.
                                 if (!is_grad_enabled()) return autograd::Grads<T>{detail::gelu_backward_kernel(xs, g)};
                                 Tensor<T> cdf = (erf(xs * T(detail::kInvSqrt2)) + T(1)) * T(0.5);
                                 Tensor<T> pdf = exp(xs * xs * T(-0.5)) * T(detail::kInvSqrt2Pi);
                                 return autograd::Grads<T>{g * (cdf + xs * pdf)};
                               });
  }
  return detail::unary(
      "gelu_tanh", x,
      [=](T v) { return T(0.5) * v * (T(1) + std::tanh(kSqrt2OverPi * (v + kC * v * v * v))); },
      [=](const Tensor<T>& g, const Tensor<T>& xs) {
        Tensor<T> t = tanh((xs + xs * xs * xs * kC) * kSqrt2OverPi);
        Tensor<T> du = (xs * xs * (T(3) * kC) + T(1)) * kSqrt2OverPi;
        return g * ((t + T(1)) * T(0.5) + xs * T(0.5) * (T(1) - t * t) * du);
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
