#pragma once
/// @file
/// Parameter initializers. All draw from a strata::Generator, so a module
/// built from the same seed is the same module.
#include <cmath>
#include <numbers>

#include "../core/factories.hpp"
#include "../ops/elementwise.hpp"

namespace strata::nn::init {

/// fan_in, fan_out of a weight [out, in, *receptive field].
inline std::pair<double, double> fans(const Shape& s) {
  check<ShapeError>(s.ndim() >= 2, "init: fan in/out needs a weight of at least 2 dimensions, got ", s);
  double receptive = 1;
  for (int d = 2; d < s.ndim(); ++d) receptive *= static_cast<double>(s[d]);
  return {static_cast<double>(s[1]) * receptive, static_cast<double>(s[0]) * receptive};
}

template <class T>
Tensor<T> uniform(const Shape& s, double lo, double hi, Generator& gen) {
  NoGradGuard ng;
  return rand<T>(s, gen) * static_cast<T>(hi - lo) + static_cast<T>(lo);
}

/// Glorot & Bengio (2010): U(-a, a), a = gain * sqrt(6 / (fan_in + fan_out)).
template <class T>
Tensor<T> xavier_uniform(const Shape& s, Generator& gen, double gain = 1.0) {
  auto [in, out] = fans(s);
  double a = gain * std::sqrt(6.0 / (in + out));
  return uniform<T>(s, -a, a, gen);
}

/// PyTorch's default for Linear weights and biases: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
template <class T>
Tensor<T> lecun_uniform(const Shape& s, double fan_in, Generator& gen) {
  double a = fan_in > 0 ? 1.0 / std::sqrt(fan_in) : 0.0;
  return uniform<T>(s, -a, a, gen);
}

/// Normal(mean, std) truncated to [lo, hi] (absolute bounds, as PyTorch's
/// trunc_normal_), by inverse-CDF sampling so no draw is rejected.
template <class T>
Tensor<T> trunc_normal(const Shape& s, Generator& gen, double mean = 0.0, double std = 1.0, double lo = -2.0,
                       double hi = 2.0) {
  check<ValueError>(std > 0 && lo < hi, "trunc_normal: needs std > 0 and lo < hi");
  auto cdf = [](double x) { return 0.5 * (1.0 + std::erf(x / std::sqrt(2.0))); };
  double a = cdf((lo - mean) / std), b = cdf((hi - mean) / std);
  Tensor<T> u = rand<T>(s, gen);
  return detail::map<T>(u, [=](T v) {
    double p = a + (b - a) * static_cast<double>(v);
    p = std::min(std::max(p, 1e-12), 1.0 - 1e-12);
    // inverse normal CDF by Newton steps on erf from a rough start
    double x = 0;
    for (int it = 0; it < 60; ++it) {
      double f = 0.5 * (1.0 + std::erf(x / std::sqrt(2.0))) - p;
      double d = std::exp(-0.5 * x * x) / std::sqrt(2.0 * std::numbers::pi);
      double step = f / std::max(d, 1e-300);
      x -= std::max(-1.0, std::min(1.0, step));
      if (std::fabs(step) < 1e-12) break;
    }
    return static_cast<T>(std::min(hi, std::max(lo, mean + std * x)));
  });
}

// ---- in-place forms (PyTorch's trailing-underscore initializers), for
// re-initializing a registered parameter through its handle: the module's
// registry shares the storage, so the new values are what it holds.

/// Overwrites p's values with v (same shape), outside autograd.
template <class T>
void assign_(Tensor<T> p, const Tensor<T>& v) {
  check<ShapeError>(p.shape() == v.shape(), "init: cannot assign values of shape ", v.shape(),
                    " to a parameter of shape ", p.shape());
  NoGradGuard ng;
  p.copy_(v);
}

template <class T>
void zeros_(Tensor<T> p) {
  assign_(p, zeros<T>(p.shape()));
}

template <class T>
void xavier_uniform_(Tensor<T> p, Generator& gen, double gain = 1.0) {
  assign_(p, xavier_uniform<T>(p.shape(), gen, gain));
}

template <class T>
void trunc_normal_(Tensor<T> p, Generator& gen, double mean = 0.0, double std = 1.0, double lo = -2.0,
                   double hi = 2.0) {
  assign_(p, trunc_normal<T>(p.shape(), gen, mean, std, lo, hi));
}

template <class T>
void normal_(Tensor<T> p, Generator& gen, double mean = 0.0, double std = 1.0) {
  NoGradGuard ng;
  assign_(p, randn<T>(p.shape(), gen) * static_cast<T>(std) + static_cast<T>(mean));
}

}  // namespace strata::nn::init
