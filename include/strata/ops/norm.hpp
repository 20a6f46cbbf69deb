#pragma once
// layer_norm and rms_norm over the trailing `normalized_shape` dims, composed
// from differentiable ops (so double backward comes for free). As in
// PyTorch, the variance is the biased one (divided by N, not N - 1).
#include <vector>

#include "../core/tensor.hpp"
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
}  // namespace detail

// x: [..., *normalized_shape], weight, bias: normalized_shape or undefined -> x.shape
template <class T>
Tensor<T> layer_norm(const Tensor<T>& x, const Shape& normalized_shape, const Tensor<T>& weight = Tensor<T>(),
                     const Tensor<T>& bias = Tensor<T>(), double eps = 1e-5) {
  profiler::Scope scope("layer_norm");
  auto axes = detail::normalized_axes(x, normalized_shape, "layer_norm");
  detail::check_affine(weight, normalized_shape, "layer_norm", "weight");
  detail::check_affine(bias, normalized_shape, "layer_norm", "bias");
  check<ValueError>(eps >= 0, "layer_norm: eps must be non-negative, got ", eps);
  Tensor<T> c = sub(x, mean(x, axes, true));
  Tensor<T> v = mean(mul(c, c), axes, true);
  Tensor<T> y = mul(c, rsqrt(add(v, detail::scalar_tensor(static_cast<T>(eps)))));
  if (weight.defined()) y = mul(y, weight);
  if (bias.defined()) y = add(y, bias);
  return y;
}

// x: [..., *normalized_shape], weight: normalized_shape or undefined -> x.shape
// x / sqrt(mean(x², trailing dims) + eps) · weight
template <class T>
Tensor<T> rms_norm(const Tensor<T>& x, const Shape& normalized_shape, const Tensor<T>& weight = Tensor<T>(),
                   double eps = 1e-6) {
  profiler::Scope scope("rms_norm");
  auto axes = detail::normalized_axes(x, normalized_shape, "rms_norm");
  detail::check_affine(weight, normalized_shape, "rms_norm", "weight");
  check<ValueError>(eps >= 0, "rms_norm: eps must be non-negative, got ", eps);
  Tensor<T> ms = mean(mul(x, x), axes, true);
  Tensor<T> y = mul(x, rsqrt(add(ms, detail::scalar_tensor(static_cast<T>(eps)))));
  return weight.defined() ? mul(y, weight) : y;
}

}  // namespace strata
