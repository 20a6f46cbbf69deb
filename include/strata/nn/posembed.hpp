#pragma once
/// @file
/// Fixed sinusoidal embeddings and the diffusion timestep embedding.
///
/// Positional tables follow MAE / DiT (first half sin, second half cos, with
/// frequencies 1 / 10000^(2i / dim)); the 2-D table encodes the column in its
/// first dim/2 channels and the row in the last dim/2, for tokens in
/// row-major (row outer) order. They are plain tensors: register them as
/// buffers, or add them to activations directly.
///
/// The timestep features follow DiT's TimestepEmbedder (also Fast-WAM's):
/// first half cos, second half sin, frequencies exp(-ln(max_period)·i / half),
/// a zero column when dim is odd.
#include <cmath>
#include <memory>
#include <vector>

#include "../ops/activation.hpp"
#include "init.hpp"
#include "linear.hpp"

namespace strata::nn {

/// positions: N values -> [N, dim] (dim even)
template <class T = float>
Tensor<T> sincos_1d(int64_t dim, const std::vector<double>& positions) {
  check<ValueError>(dim > 0 && dim % 2 == 0, "sincos_1d: dim must be positive and even, got ", dim);
  int64_t half = dim / 2, n = static_cast<int64_t>(positions.size());
  std::vector<T> v(static_cast<std::size_t>(n * dim));
  for (int64_t p = 0; p < n; ++p)
    for (int64_t i = 0; i < half; ++i) {
      double a = positions[static_cast<std::size_t>(p)] *
                 std::pow(10000.0, -static_cast<double>(i) / static_cast<double>(half));
      v[static_cast<std::size_t>(p * dim + i)] = static_cast<T>(std::sin(a));
      v[static_cast<std::size_t>(p * dim + half + i)] = static_cast<T>(std::cos(a));
    }
  return from_vector<T>(v, {n, dim});
}

/// positions 0 .. n-1 -> [n, dim]
template <class T = float>
Tensor<T> sincos_1d(int64_t dim, int64_t n) {
  check<ValueError>(n >= 0, "sincos_1d: length must be non-negative, got ", n);
  std::vector<double> pos(static_cast<std::size_t>(n));
  for (int64_t i = 0; i < n; ++i) pos[static_cast<std::size_t>(i)] = static_cast<double>(i);
  return sincos_1d<T>(dim, pos);
}

/// a grid of h rows and w columns -> [h·w, dim] (dim divisible by 4); token r·w + c
/// is [sincos_1d(dim/2, c) | sincos_1d(dim/2, r)].
template <class T = float>
Tensor<T> sincos_2d(int64_t dim, int64_t h, int64_t w) {
  check<ValueError>(dim > 0 && dim % 4 == 0, "sincos_2d: dim must be a positive multiple of 4, got ", dim);
  check<ValueError>(h >= 0 && w >= 0, "sincos_2d: grid sizes must be non-negative, got ", h, "x", w);
  Tensor<T> col = sincos_1d<T>(dim / 2, w), row = sincos_1d<T>(dim / 2, h);
  int64_t half = dim / 2;
  std::vector<T> v(static_cast<std::size_t>(h * w * dim));
  const T* cp = col.data();
  const T* rp = row.data();
  for (int64_t r = 0; r < h; ++r)
    for (int64_t c = 0; c < w; ++c) {
      T* o = v.data() + (r * w + c) * dim;
      for (int64_t i = 0; i < half; ++i) {
        o[i] = cp[c * half + i];
        o[half + i] = rp[r * half + i];
      }
    }
  return from_vector<T>(v, {h * w, dim});
}

/// t: [B] (any real timesteps) -> [B, dim]; [cos(t·f_i) | sin(t·f_i)].
/// A fixed feature map: no gradient flows back to t.
template <class T = float>
Tensor<T> timestep_frequencies(const Tensor<T>& t, int64_t dim, double max_period = 10000.0) {
  check<ShapeError>(t.ndim() == 1, "timestep_frequencies: expected t as [B], got ", t.shape());
  check<ValueError>(dim > 0 && max_period > 0, "timestep_frequencies: dim and max_period must be positive, got ", dim,
                    " and ", max_period);
  std::vector<T> tv = t.to_vector();
  int64_t b = t.size(0), half = dim / 2;
  std::vector<T> v(static_cast<std::size_t>(b * dim), T(0));
  for (int64_t n = 0; n < b; ++n)
    for (int64_t i = 0; i < half; ++i) {
      double f = std::exp(-std::log(max_period) * static_cast<double>(i) / static_cast<double>(half));
      double a = static_cast<double>(tv[static_cast<std::size_t>(n)]) * f;
      v[static_cast<std::size_t>(n * dim + i)] = static_cast<T>(std::cos(a));
      v[static_cast<std::size_t>(n * dim + half + i)] = static_cast<T>(std::sin(a));
    }
  return from_vector<T>(v, {b, dim});
}

/// nn::TimestepEmbedding: timestep_frequencies(t, freq_dim) -> Linear -> SiLU -> Linear.
/// Names as DiT's TimestepEmbedder: "mlp.0", "mlp.2" (an nn.Sequential with
/// the SiLU at index 1); weights ~ N(0, 0.02²), biases zero, as DiT initializes them.
template <class T = float>
class TimestepEmbedding : public Module<T> {
 public:
  std::shared_ptr<Linear<T>> fc1, fc2;  // "mlp.0", "mlp.2"

  TimestepEmbedding(int64_t dim, Generator& gen, int64_t freq_dim = 256, double max_period = 10000.0)
      : freq_dim_(freq_dim), max_period_(max_period) {
    check<ValueError>(dim > 0 && freq_dim > 0, "TimestepEmbedding: dim and freq_dim must be positive, got ", dim,
                      " and ", freq_dim);
    auto seq = this->register_module("mlp", std::make_shared<Module<T>>());
    fc1 = seq->register_module("0", std::make_shared<Linear<T>>(freq_dim, dim, gen));
    fc2 = seq->register_module("2", std::make_shared<Linear<T>>(dim, dim, gen));
    for (auto* l : {fc1.get(), fc2.get()}) {
      init::normal_(l->weight, gen, 0.0, 0.02);
      init::zeros_(l->bias);
    }
  }
  /// t: [B] -> [B, dim]
  Tensor<T> forward(const Tensor<T>& t) const {
    return fc2->forward(silu(fc1->forward(timestep_frequencies(t, freq_dim_, max_period_))));
  }
  Tensor<T> operator()(const Tensor<T>& t) const { return forward(t); }

 private:
  int64_t freq_dim_;
  double max_period_;
};

}  // namespace strata::nn
