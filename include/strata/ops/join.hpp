#pragma once
/// @file
/// Joining and splitting along an axis: cat, stack, split, chunk. cat copies
/// into a fresh tensor and its backward hands each input its narrow window of
/// the gradient; split and chunk return narrow views, which are differentiable
/// on their own.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "../autograd/node.hpp"
#include "tensor_ops.hpp"
#include "../core/kernels.hpp"

namespace strata {

namespace detail {
inline std::string join_shapes_string(const std::vector<Shape>& shapes) {
  std::string s;
  for (std::size_t i = 0; i < shapes.size(); ++i) {
    if (i) s += ", ";
    s += shapes[i].str();
  }
  return s;
}

// An op records at most 32 inputs (autograd::record_inputs), so a longer cat
// that needs a graph is done as a cat of cats.
inline constexpr std::size_t kMaxCatInputs = 32;
}  // namespace detail

/// xs: k tensors equal in shape except along axis, [..., n_i, ...] -> [..., sum n_i, ...]
template <class T>
Tensor<T> cat(const std::vector<Tensor<T>>& xs, int64_t axis = 0) {
  profiler::Scope scope("cat");
  check<ValueError>(!xs.empty(), "cat: expected at least one tensor, got none");
  std::vector<Shape> shapes;
  for (const auto& x : xs) shapes.push_back(x.shape());
  const Shape& first = xs[0].shape();
  check<ShapeError>(first.ndim() > 0, "cat: cannot concatenate 0-dimensional tensors (shapes ",
                    detail::join_shapes_string(shapes), ")");
  int d = wrap_axis(axis, first.ndim(), "cat");
  Shape out_shape = first;
  out_shape[d] = 0;
  for (const auto& x : xs) {
    bool same = x.ndim() == first.ndim();
    for (int i = 0; same && i < first.ndim(); ++i) same = i == d || x.shape()[i] == first[i];
    check<ShapeError>(same, "cat: shapes ", detail::join_shapes_string(shapes), " differ outside axis ", axis);
    out_shape[d] += x.shape()[d];
  }
  if constexpr (is_differentiable_v<T>) {
    bool graph = is_grad_enabled() && std::any_of(xs.begin(), xs.end(), [](const Tensor<T>& x) {
                   return x.requires_grad();
                 });
    if (graph && xs.size() > detail::kMaxCatInputs) {
      std::vector<Tensor<T>> parts;
      for (std::size_t i = 0; i < xs.size(); i += detail::kMaxCatInputs)
        parts.push_back(cat(std::vector<Tensor<T>>(
                                xs.begin() + static_cast<std::ptrdiff_t>(i),
                                xs.begin() + static_cast<std::ptrdiff_t>(std::min(xs.size(), i + detail::kMaxCatInputs))),
                            d));
      return cat(parts, d);
    }
  }
  Tensor<T> out(out_shape);
  std::vector<int64_t> starts;
  {
    NoGradGuard ng;
    int64_t at = 0;
    for (const auto& x : xs) {
      starts.push_back(at);
      int64_t n = x.shape()[d];
      if (n > 0) detail::update(out.detach().narrow(d, at, n), x.detach(), [](T, T v) { return v; }, "cat");
      at += n;
    }
  }
  std::vector<int64_t> sizes;
  for (const auto& x : xs) sizes.push_back(x.shape()[d]);
  return autograd::record_inputs<T>("cat", out, xs,
                                    [d, starts, sizes](const Tensor<T>& g, autograd::Needs n) {
                                      autograd::Grads<T> gs(sizes.size());
                                      for (std::size_t i = 0; i < sizes.size(); ++i)
                                        if (n[i]) gs[i] = g.narrow(d, starts[i], sizes[i]);
                                      return gs;
                                    });
}

/// xs: k tensors of one shape [s...] -> [s[:axis], k, s[axis:]]
template <class T>
Tensor<T> stack(const std::vector<Tensor<T>>& xs, int64_t axis = 0) {
  profiler::Scope scope("stack");
  check<ValueError>(!xs.empty(), "stack: expected at least one tensor, got none");
  std::vector<Shape> shapes;
  for (const auto& x : xs) shapes.push_back(x.shape());
  for (const auto& s : shapes)
    check<ShapeError>(s == shapes[0], "stack: expected tensors of one shape, got ", detail::join_shapes_string(shapes));
  int d = wrap_axis(axis, shapes[0].ndim() + 1, "stack");
  // The gradient of each input is then select(g, axis, i), through cat's
  // narrow and unsqueeze's reshape.
  std::vector<Tensor<T>> us;
  us.reserve(xs.size());
  for (const auto& x : xs) us.push_back(x.unsqueeze(d));
  return cat(us, d);
}

/// x: [..., n, ...] -> views of split_size along axis (the last one shorter), as torch.split
template <class T>
std::vector<Tensor<T>> split(const Tensor<T>& x, int64_t split_size, int64_t axis = 0) {
  check<ShapeError>(x.ndim() > 0, "split: cannot split a 0-dimensional tensor");
  int d = wrap_axis(axis, x.ndim(), "split");
  int64_t n = x.shape()[d];
  check<ValueError>(split_size > 0 || (split_size == 0 && n == 0), "split: split_size must be positive, got ",
                    split_size, " for shape ", x.shape());
  if (n == 0) return {x.narrow(d, 0, 0)};
  std::vector<Tensor<T>> out;
  for (int64_t at = 0; at < n; at += split_size) out.push_back(x.narrow(d, at, std::min(split_size, n - at)));
  return out;
}

/// x: [..., n, ...], sizes summing to n -> views of those sizes along axis
template <class T>
std::vector<Tensor<T>> split(const Tensor<T>& x, const std::vector<int64_t>& sizes, int64_t axis = 0) {
  check<ShapeError>(x.ndim() > 0, "split: cannot split a 0-dimensional tensor");
  int d = wrap_axis(axis, x.ndim(), "split");
  int64_t total = 0;
  for (int64_t s : sizes) {
    check<ValueError>(s >= 0, "split: sizes must be non-negative, got ", s, " for shape ", x.shape());
    total += s;
  }
  check<ShapeError>(total == x.shape()[d], "split: sizes sum to ", total, " but axis ", axis, " of shape ",
                    x.shape(), " has size ", x.shape()[d]);
  std::vector<Tensor<T>> out;
  int64_t at = 0;
  for (int64_t s : sizes) {
    out.push_back(x.narrow(d, at, s));
    at += s;
  }
  return out;
}

/// x: [..., n, ...] -> at most `chunks` views of ceil(n / chunks) along axis, as torch.chunk
template <class T>
std::vector<Tensor<T>> chunk(const Tensor<T>& x, int64_t chunks, int64_t axis = 0) {
  check<ValueError>(chunks > 0, "chunk: chunks must be positive, got ", chunks, " for shape ", x.shape());
  check<ShapeError>(x.ndim() > 0, "chunk: cannot chunk a 0-dimensional tensor");
  int d = wrap_axis(axis, x.ndim(), "chunk");
  int64_t n = x.shape()[d];
  // An empty axis still gives `chunks` empty pieces, as PyTorch does.
  if (n == 0) return split(x, std::vector<int64_t>(static_cast<std::size_t>(chunks), 0), d);
  return split(x, (n + chunks - 1) / chunks, d);
}

}  // namespace strata
