#pragma once
/// @file
/// Tensor factories. Random factories draw from a strata::Generator (the
/// default one when none is given); the values depend only on the seed and the
/// generator's offset, never on the thread count.
#include <algorithm>
#include <cstring>
#include <vector>

#include "generator.hpp"
#include "kernels.hpp"
#include "parallel.hpp"
#include "tensor.hpp"

namespace strata {

/// A tensor of `shape` filled with `value`.
template <class T>
Tensor<T> full(const Shape& shape, T value) {
  Tensor<T> t(shape);
  std::fill(t.data(), t.data() + t.numel(), value);
  return t;
}
/// A tensor of `shape` filled with 0.
template <class T>
Tensor<T> zeros(const Shape& shape) {
  return full<T>(shape, T(0));
}
/// A tensor of `shape` filled with 1.
template <class T>
Tensor<T> ones(const Shape& shape) {
  return full<T>(shape, T(1));
}
/// A contiguous tensor of `shape`, uninitialized.
template <class T>
Tensor<T> empty(const Shape& shape) {
  return Tensor<T>(shape);
}
/// zeros() of the shape of `x`.
template <class T>
Tensor<T> zeros_like(const Tensor<T>& x) {
  return zeros<T>(x.shape());
}
/// ones() of the shape of `x`.
template <class T>
Tensor<T> ones_like(const Tensor<T>& x) {
  return ones<T>(x.shape());
}
/// A 0-dimensional tensor holding `value` (PyTorch's torch.tensor(value)).
template <class T>
Tensor<T> scalar(T value) {
  return full<T>(Shape{}, value);
}

/// [start, end) in steps of `step`, as in PyTorch.
template <class T>
Tensor<T> arange(double start, double end, double step = 1.0) {
  check<ValueError>(step != 0.0, "arange: step must be nonzero");
  double n = std::ceil((end - start) / step);
  int64_t count = n > 0 ? static_cast<int64_t>(n) : 0;
  Tensor<T> t(Shape{count});
  for (int64_t i = 0; i < count; ++i) t.data()[i] = convert<T>(start + static_cast<double>(i) * step);
  return t;
}
/// [0, end) in steps of 1.
template <class T>
Tensor<T> arange(double end) {
  return arange<T>(0.0, end, 1.0);
}

/// `steps` evenly spaced values from start to end inclusive.
template <class T>
Tensor<T> linspace(double start, double end, int64_t steps) {
  check<ValueError>(steps >= 0, "linspace: steps must be non-negative, got ", steps);
  Tensor<T> t(Shape{steps});
  double d = steps > 1 ? (end - start) / static_cast<double>(steps - 1) : 0.0;
  for (int64_t i = 0; i < steps; ++i)
    t.data()[i] = convert<T>(i == steps - 1 && steps > 1 ? end : start + static_cast<double>(i) * d);
  return t;
}

/// The n x m identity matrix (m defaults to n): ones on the diagonal, zeros elsewhere.
template <class T>
Tensor<T> eye(int64_t n, int64_t m = -1) {
  if (m < 0) m = n;
  Tensor<T> t = zeros<T>(Shape{n, m});
  for (int64_t i = 0; i < std::min(n, m); ++i) t.data()[i * m + i] = T(1);
  return t;
}

namespace detail {
template <class T, class F>
Tensor<T> generate(const Shape& shape, Generator& gen, F draw) {
  Tensor<T> t(shape);
  int64_t n = t.numel();
  uint64_t base = gen.reserve(static_cast<uint64_t>(n));
  T* p = t.data();
  parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) p[i] = convert<T>(draw(base, static_cast<uint64_t>(i)));
  });
  return t;
}
}  // namespace detail

/// Uniform on [0, 1).
template <class T>
Tensor<T> rand(const Shape& shape, Generator& gen = default_generator()) {
  return detail::generate<T>(shape, gen, [&gen](uint64_t b, uint64_t i) { return gen.uniform_at(b, i); });
}
/// Standard normal.
template <class T>
Tensor<T> randn(const Shape& shape, Generator& gen = default_generator()) {
  return detail::generate<T>(shape, gen, [&gen](uint64_t b, uint64_t i) { return gen.normal_at(b, i); });
}
/// Uniform integers in [low, high).
template <class T>
Tensor<T> randint(int64_t low, int64_t high, const Shape& shape, Generator& gen = default_generator()) {
  check<ValueError>(high > low, "randint: empty range [", low, ", ", high, ")");
  double span = static_cast<double>(high - low);
  return detail::generate<T>(shape, gen, [&gen, low, span](uint64_t b, uint64_t i) {
    return static_cast<double>(low + static_cast<int64_t>(gen.uniform_at(b, i) * span));
  });
}

/// Copies `values` (row-major) into a tensor of `shape` (1-D when omitted).
template <class T>
Tensor<T> from_vector(const std::vector<T>& values, Shape shape = {}) {
  if (shape.ndim() == 0 && values.size() != 1) shape = Shape{static_cast<int64_t>(values.size())};
  check<ShapeError>(shape.numel() == static_cast<int64_t>(values.size()), "from_vector: ", values.size(),
                    " values do not fill shape ", shape);
  Tensor<T> t(shape);
  std::copy(values.begin(), values.end(), t.data());
  return t;
}
/// from_vector() of a braced list: `tensor<float>({1, 2, 3, 4}, {2, 2})` is a 2 x 2 matrix.
template <class T>
Tensor<T> tensor(std::initializer_list<T> values, Shape shape = {}) {
  return from_vector(std::vector<T>(values), shape);
}

/// Copies `shape.numel()` elements from `data`.
template <class T>
Tensor<T> from_data(const T* data, const Shape& shape) {
  Tensor<T> t(shape);
  std::copy(data, data + shape.numel(), t.data());
  return t;
}

/// Wraps caller-owned memory without copying; `release` (may be empty) runs
/// when the last view is gone. The caller keeps the memory alive until then.
template <class T>
Tensor<T> from_blob(T* data, const Shape& shape, std::function<void(void*)> release = [](void*) {}) {
  auto storage = std::make_shared<Storage>(data, static_cast<std::size_t>(shape.numel()) * sizeof(T),
                                           release ? std::move(release) : [](void*) {});
  return Tensor<T>(storage, shape, contiguous_strides(shape), 0);
}

}  // namespace strata
