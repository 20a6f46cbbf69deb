#pragma once
// Activations. x: any -> same shape. Derivatives are written with
// differentiable ops so activations support double backward.
#include <cmath>

#include "elementwise.hpp"

namespace strata {

template <class T>
Tensor<T> relu(const Tensor<T>& x) {
  return detail::unary("relu", x, [](T v) { return v > T(0) ? v : T(0); },
                       [](const Tensor<T>& g, const Tensor<T>& x) { return mul(g, gt(x, T(0)).template to<T>()); });
}

enum class GeluApprox { none, tanh };

// gelu(x) = x·Φ(x) (erf form), or the tanh approximation of Hendrycks & Gimpel.
template <class T>
Tensor<T> gelu(const Tensor<T>& x, GeluApprox approx = GeluApprox::none) {
  constexpr T kInvSqrt2 = T(0.70710678118654752440), kInvSqrt2Pi = T(0.39894228040143267794);
  constexpr T kSqrt2OverPi = T(0.79788456080286535588), kC = T(0.044715);
  if (approx == GeluApprox::none)
    return detail::unary(
        "gelu", x, [=](T v) { return T(0.5) * v * (T(1) + std::erf(v * kInvSqrt2)); },
        [=](const Tensor<T>& g, const Tensor<T>& x) {
          Tensor<T> cdf = (erf(x * kInvSqrt2) + T(1)) * T(0.5);
          Tensor<T> pdf = exp(x * x * T(-0.5)) * kInvSqrt2Pi;
          return g * (cdf + x * pdf);
        });
  return detail::unary(
      "gelu_tanh", x,
      [=](T v) { return T(0.5) * v * (T(1) + std::tanh(kSqrt2OverPi * (v + kC * v * v * v))); },
      [=](const Tensor<T>& g, const Tensor<T>& x) {
        Tensor<T> t = tanh((x + x * x * x * kC) * kSqrt2OverPi);
        Tensor<T> du = (x * x * (T(3) * kC) + T(1)) * kSqrt2OverPi;
        return g * ((t + T(1)) * T(0.5) + x * T(0.5) * (T(1) - t * t) * du);
      });
}

template <class T>
Tensor<T> silu(const Tensor<T>& x) {
  return detail::unary("silu", x, [](T v) { return v / (T(1) + std::exp(-v)); },
                       [](const Tensor<T>& g, const Tensor<T>& x) {
                         Tensor<T> s = sigmoid(x);
                         return g * s * (x * (T(1) - s) + T(1));
                       });
}

// softplus(x) = log(1 + exp(beta·x)) / beta, linear above `threshold` as in PyTorch.
template <class T>
Tensor<T> softplus(const Tensor<T>& x, Scalar<T> beta = T(1), Scalar<T> threshold = T(20)) {
  check<ValueError>(beta > T(0), "softplus: beta must be positive, got ", beta);
  return detail::unary(
      "softplus", x,
      [=](T v) { return v * beta > threshold ? v : std::log1p(std::exp(v * beta)) / beta; },
      [=](const Tensor<T>& g, const Tensor<T>& x) {
        // Slope 1 where the forward is linear, as PyTorch's backward.
        Tensor<T> bx = x * beta;
        return g * where(gt(bx, threshold), detail::scalar_tensor(T(1)), sigmoid(bx));
      });
}

}  // namespace strata
