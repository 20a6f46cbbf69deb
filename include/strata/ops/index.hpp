#pragma once
/// @file
/// Indexing with integer tensors: index_select / index_add (whole slices along
/// an axis) and gather / scatter_add (one element per index), as in PyTorch.
/// Each pair is the other's backward, so double backward works. Scatters are
/// deterministic: the work is split over disjoint parts of the output and the
/// adds into one output element always run in index order.
#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/factories.hpp"
#include "tensor_ops.hpp"
#include "join.hpp"
#include "../core/kernels.hpp"

namespace strata {

namespace detail {

// The index values in row-major order, each checked against [0, n).
inline std::vector<int64_t> checked_indices(const Tensor<int64_t>& index, int64_t n, int axis, const char* op) {
  std::vector<int64_t> v = index.to_vector();
  for (int64_t i : v)
    check<ValueError>(i >= 0 && i < n, op, ": index ", i, " is out of range for axis ", axis, " of size ", n);
  return v;
}

// Size before `axis`, for viewing a contiguous tensor as [outer, n, inner].
inline int64_t index_outer_size(const Shape& s, int axis) {
  int64_t outer = 1;
  for (int d = 0; d < axis; ++d) outer *= s[d];
  return outer;
}
inline int64_t index_inner_size(const Shape& s, int axis) {
  int64_t inner = 1;
  for (int d = axis + 1; d < s.ndim(); ++d) inner *= s[d];
  return inner;
}

template <class T>
Tensor<T> index_contiguous(const Tensor<T>& x) {
  return x.is_contiguous() ? x.detach() : copy_contiguous(x);
}

// Walks the elements of `shape` one column at a time (a column: all positions
// along `axis` with the other coordinates fixed). fn(off, inner, len) gets the
// offsets of the column's first element in each operand and their strides
// along the axis. Columns are disjoint, so a scatter over them never races.
template <std::size_t N, class Fn>
void for_each_column(const Shape& shape, int axis, std::array<Strides, N> st, Fn&& fn) {
  int64_t len = shape[axis];
  if (shape.numel() == 0) return;
  Shape perm;
  for (int d = 0; d < shape.ndim(); ++d)
    if (d != axis) perm.push_back(shape[d]);
  perm.push_back(len);
  for (auto& s : st) {
    Strides p;
    for (int d = 0; d < shape.ndim(); ++d)
      if (d != axis) p.push_back(s[d]);
    p.push_back(s[axis]);
    s = p;
  }
  int64_t columns = shape.numel() / len;
  int64_t grain = std::max<int64_t>(1, kParallelThreshold / len);
  parallel_for(columns, grain, [&](int64_t lo, int64_t hi) {
    for_each_run<N>(perm, st, lo * len, hi * len, fn);
  });
}

// Checks index against x (and src) as gather and scatter_add require.
inline void check_gather_shapes(const Shape& x, const Shape& index, int axis, const char* op, const Shape* src) {
  check<ShapeError>(index.ndim() == x.ndim(), op, ": index of shape ", index, " must have as many dimensions as ",
                    "the input of shape ", x);
  for (int d = 0; d < x.ndim(); ++d) {
    check<ShapeError>(d == axis || index[d] <= x[d], op, ": index of shape ", index,
                      " is larger than the input of shape ", x, " outside axis ", axis);
    if (src)
      check<ShapeError>(src->ndim() == x.ndim() && index[d] <= (*src)[d], op, ": index of shape ", index,
                        " is larger than src of shape ", *src);
  }
}

}  // namespace detail

template <class T>
Tensor<T> index_add(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index, const Tensor<T>& src);

/// x: [..., n, ...], index: [k] (values in [0, n)) -> [..., k, ...]
template <class T>
Tensor<T> index_select(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index) {
  profiler::Scope scope("index_select");
  check<ShapeError>(x.ndim() > 0, "index_select: expected a tensor with at least one dimension, got shape ",
                    x.shape());
  int d = wrap_axis(axis, x.ndim(), "index_select");
  check<ShapeError>(index.ndim() <= 1, "index_select: index must be 1-D, got shape ", index.shape());
  std::vector<int64_t> iv = detail::checked_indices(index, x.shape()[d], d, "index_select");
  int64_t k = static_cast<int64_t>(iv.size()), n = x.shape()[d];
  Shape out_shape = x.shape();
  out_shape[d] = k;
  Tensor<T> out(out_shape);
  int64_t outer = detail::index_outer_size(x.shape(), d), inner = detail::index_inner_size(x.shape(), d);
  Tensor<T> xc = detail::index_contiguous(x);
  const T* src = xc.data();
  T* o = out.data();
  // One task per output row [o, j, :]; each is written once.
  parallel_for(outer * k, std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(1, inner)),
               [&](int64_t lo, int64_t hi) {
                 for (int64_t r = lo; r < hi; ++r) {
                   int64_t oi = r / k, j = r % k;
                   std::copy_n(src + (oi * n + iv[static_cast<std::size_t>(j)]) * inner, inner, o + r * inner);
                 }
               });
  return autograd::record<T>("index_select", out, {x},
                             [si = autograd::SavedTensor<int64_t>(index), in = x.shape(), d](const Tensor<T>& g,
                                                                                            autograd::Needs) {
                               return autograd::Grads<T>{
                                   index_add(zeros<T>(in), d, si.get("index_select"), g)};
                             });
}

/// x: [..., n, ...], index: [k] (values in [0, n)), src: [..., k, ...] -> x.shape;
/// out = x with src's slice j added to slice index[j] (repeats accumulate).
template <class T>
Tensor<T> index_add(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index, const Tensor<T>& src) {
  profiler::Scope scope("index_add");
  check<ShapeError>(x.ndim() > 0, "index_add: expected a tensor with at least one dimension, got shape ", x.shape());
  int d = wrap_axis(axis, x.ndim(), "index_add");
  check<ShapeError>(index.ndim() <= 1, "index_add: index must be 1-D, got shape ", index.shape());
  Shape want = x.shape();
  want[d] = index.numel();
  check<ShapeError>(src.shape() == want, "index_add: src of shape ", src.shape(), " does not match ", want,
                    " (input ", x.shape(), " with axis ", d, " of the index's length ", index.numel(), ")");
  std::vector<int64_t> iv = detail::checked_indices(index, x.shape()[d], d, "index_add");
  int64_t k = static_cast<int64_t>(iv.size()), n = x.shape()[d];
  Tensor<T> out = detail::copy_contiguous(x);
  int64_t outer = detail::index_outer_size(x.shape(), d), inner = detail::index_inner_size(x.shape(), d);
  Tensor<T> sc = detail::index_contiguous(src);
  const T* s = sc.data();
  T* o = out.data();
  // Tasks own disjoint (outer, inner-block) parts of the output and add the k
  // source slices in order, so the sum order is fixed.
  constexpr int64_t kBlock = 4096;
  int64_t blocks = std::max<int64_t>(1, (inner + kBlock - 1) / kBlock);
  int64_t work = std::max<int64_t>(1, k * std::min(inner, kBlock));
  parallel_for(outer * blocks, std::max<int64_t>(1, kParallelThreshold / work), [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      int64_t oi = t / blocks, b = t % blocks;
      int64_t i0 = b * kBlock, i1 = std::min(inner, i0 + kBlock);
      for (int64_t j = 0; j < k; ++j) {
        T* dst = o + (oi * n + iv[static_cast<std::size_t>(j)]) * inner;
        const T* from = s + (oi * k + j) * inner;
        for (int64_t i = i0; i < i1; ++i) dst[i] = static_cast<T>(dst[i] + from[i]);
      }
    }
  });
  return autograd::record<T>("index_add", out, {x, src},
                             [si = autograd::SavedTensor<int64_t>(index), d](const Tensor<T>& g, autograd::Needs nd) {
                               return autograd::Grads<T>{
                                   nd[0] ? g : Tensor<T>(),
                                   nd[1] ? index_select(g, d, si.get("index_add")) : Tensor<T>()};
                             });
}

template <class T>
Tensor<T> scatter_add(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index, const Tensor<T>& src);

/// x: [s...], index: [t...] with t[d] <= s[d] off axis (values in [0, s[axis])) -> [t...];
/// out[i][j][k] = x[i][index[i][j][k]][k] for axis 1, as torch.gather.
template <class T>
Tensor<T> gather(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index) {
  profiler::Scope scope("gather");
  check<ShapeError>(x.ndim() > 0, "gather: expected a tensor with at least one dimension, got shape ", x.shape());
  int d = wrap_axis(axis, x.ndim(), "gather");
  detail::check_gather_shapes(x.shape(), index.shape(), d, "gather", nullptr);
  std::vector<int64_t> iv = detail::checked_indices(index, x.shape()[d], d, "gather");
  Tensor<T> out(index.shape());
  Strides xs = x.strides();
  int64_t step = xs[d];
  xs[d] = 0;  // the position along the axis comes from the index
  const T* src = x.data();
  T* o = out.data();
  const int64_t* ip = iv.data();
  Strides cs = contiguous_strides(index.shape());
  detail::for_each_column<2>(index.shape(), d, {cs, xs}, [&](auto off, auto inner, int64_t len) {
    for (int64_t i = 0; i < len; ++i) {
      int64_t e = off[0] + i * inner[0];
      o[e] = src[off[1] + ip[e] * step];
    }
  });
  return autograd::record<T>("gather", out, {x},
                             [si = autograd::SavedTensor<int64_t>(index), in = x.shape(), d](const Tensor<T>& g,
                                                                                            autograd::Needs) {
                               return autograd::Grads<T>{scatter_add(zeros<T>(in), d, si.get("gather"), g)};
                             });
}

/// x: [s...], index: [t...] (t[d] <= s[d] off axis, t[d] <= src[d] everywhere), src: [u...] -> [s...];
/// out = x, then out[i][index[i][j][k]][k] += src[i][j][k] for axis 1, as torch.scatter_add.
template <class T>
Tensor<T> scatter_add(const Tensor<T>& x, int64_t axis, const Tensor<int64_t>& index, const Tensor<T>& src) {
  profiler::Scope scope("scatter_add");
  check<ShapeError>(x.ndim() > 0, "scatter_add: expected a tensor with at least one dimension, got shape ",
                    x.shape());
  int d = wrap_axis(axis, x.ndim(), "scatter_add");
  Shape ss = src.shape();
  detail::check_gather_shapes(x.shape(), index.shape(), d, "scatter_add", &ss);
  std::vector<int64_t> iv = detail::checked_indices(index, x.shape()[d], d, "scatter_add");
  Tensor<T> out = detail::copy_contiguous(x);
  Strides os = out.strides();
  int64_t step = os[d];
  os[d] = 0;
  T* o = out.data();
  const T* s = src.data();
  const int64_t* ip = iv.data();
  Strides cs = contiguous_strides(index.shape());
  // A column of the index writes only into the matching column of out.
  detail::for_each_column<3>(index.shape(), d, {cs, os, src.strides()}, [&](auto off, auto inner, int64_t len) {
    for (int64_t i = 0; i < len; ++i) {
      T& dst = o[off[1] + ip[off[0] + i * inner[0]] * step];
      dst = static_cast<T>(dst + s[off[2] + i * inner[2]]);
    }
  });
  return autograd::record<T>(
      "scatter_add", out, {x, src},
      [si = autograd::SavedTensor<int64_t>(index), ss, d](const Tensor<T>& g, autograd::Needs n) {
        Tensor<T> gs;
        if (n[1]) {
          gs = gather(g, d, si.get("scatter_add"));
          // src elements outside the index's extent took no part: zero gradient.
          for (int a = 0; a < ss.ndim(); ++a) {
            if (gs.shape()[a] == ss[a]) continue;
            Shape pad = gs.shape();
            pad[a] = ss[a] - gs.shape()[a];
            gs = cat(std::vector<Tensor<T>>{gs, zeros<T>(pad)}, a);
          }
        }
        return autograd::Grads<T>{n[0] ? g : Tensor<T>(), gs};
      });
}

}  // namespace strata
