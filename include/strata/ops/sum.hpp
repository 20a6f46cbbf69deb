#pragma once
/// @file
/// sum and sum_to, and the reduction kernels every reduction runs on (the
/// others: ops/reduce.hpp). Summation order is fixed by the shape alone
/// (chunks of kReduceChunk elements, or of rows when leading axes are reduced,
/// combined in order), so results are bitwise the same for any thread count.
/// sum_to, which sums a broadcast gradient back to its input's shape, is the
/// backward of every broadcasting op (and expand's, in ops/shape.hpp).
#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/kernels.hpp"
#include "../core/tensor.hpp"
#include "shape.hpp"

namespace strata {

/// Axes to reduce: one axis, a list, or all (the default).
class Axes {
 public:
  Axes() : all_(true) {}
  Axes(int64_t axis) : v_{axis} {}  // NOLINT: implicit, so sum(x, 1) reads naturally
  Axes(int axis) : v_{axis} {}      // NOLINT
  Axes(std::initializer_list<int64_t> axes) : v_(axes) {}
  Axes(std::vector<int64_t> axes) : v_(std::move(axes)) {}  // NOLINT
  static Axes all() { return Axes(); }
  /// A mask over the dimensions of a tensor with `ndim` dimensions.
  std::vector<bool> mask(int ndim, const char* op) const {
    std::vector<bool> m(static_cast<std::size_t>(ndim), all_);
    for (int64_t a : v_) {
      int d = wrap_axis(a, ndim, op);
      if (ndim == 0) continue;
      check<ShapeError>(!m[static_cast<std::size_t>(d)], op, ": axis ", a, " is listed twice");
      m[static_cast<std::size_t>(d)] = true;
    }
    return m;
  }

 private:
  std::vector<int64_t> v_;
  bool all_ = false;
};

namespace detail {

inline constexpr int64_t kReduceChunk = 8192;

struct ReducePlan {
  Shape kept_shape;     // output shape with keepdim
  Shape out_shape;      // output shape as returned
  Shape perm_shape;     // kept dims first, reduced dims last
  Strides perm_strides;
  int64_t outer = 1, inner = 1;
};

template <class T>
ReducePlan plan_reduce(const Tensor<T>& x, const std::vector<bool>& mask, bool keepdim) {
  ReducePlan p;
  Shape red_shape, red_strides;
  for (int d = 0; d < x.ndim(); ++d) {
    bool r = mask[static_cast<std::size_t>(d)];
    p.kept_shape.push_back(r ? 1 : x.shape()[d]);
    if (!r || keepdim) p.out_shape.push_back(r ? 1 : x.shape()[d]);
    if (r) {
      red_shape.push_back(x.shape()[d]);
      red_strides.push_back(x.strides()[d]);
      p.inner *= x.shape()[d];
    } else {
      p.perm_shape.push_back(x.shape()[d]);
      p.perm_strides.push_back(x.strides()[d]);
      p.outer *= x.shape()[d];
    }
  }
  for (int i = 0; i < red_shape.ndim(); ++i) {
    p.perm_shape.push_back(red_shape[i]);
    p.perm_strides.push_back(red_strides[i]);
  }
  return p;
}

// x seen as [outer, rows, cols] (after dropping size-1 dims and merging
// neighbours), with the rows reduced and the cols kept and contiguous: the
// shape of every broadcast gradient ([B, N, C] -> [C]) and of reductions over
// leading axes. `ok` is false for any other layout.
struct RowsPlan {
  bool ok = false;
  int64_t outer = 1, rows = 1, cols = 1, outer_stride = 0, row_stride = 0;
};

template <class T>
RowsPlan plan_rows(const Tensor<T>& x, const std::vector<bool>& mask) {
  struct Seg {
    int64_t size, stride;
    bool reduced;
  };
  std::vector<Seg> segs;
  for (int d = 0; d < x.ndim(); ++d) {
    int64_t n = x.shape()[d], st = x.strides()[d];
    bool red = mask[static_cast<std::size_t>(d)];
    if (n == 1) continue;
    if (!segs.empty() && segs.back().reduced == red && segs.back().stride == st * n) {
      segs.back().size *= n;
      segs.back().stride = st;
    } else {
      segs.push_back({n, st, red});
    }
  }
  RowsPlan p;
  std::size_t k = segs.size();
  if (x.numel() == 0 || k < 2 || k > 3 || segs[k - 1].reduced || segs[k - 1].stride != 1 || !segs[k - 2].reduced ||
      (k == 3 && segs[0].reduced))
    return p;
  p.ok = true;
  p.cols = segs[k - 1].size;
  p.rows = segs[k - 2].size;
  p.row_stride = segs[k - 2].stride;
  if (k == 3) {
    p.outer = segs[0].size;
    p.outer_stride = segs[0].stride;
  }
  return p;
}

// Contiguous row accumulation for a RowsPlan: each task adds a chunk of rows,
// one column block wide, into its own accumulator row; the chunks are then
// merged in order. Chunks and blocks depend on the shape only.
template <class T, class R>
void reduce_rows_plan(const T* src, const RowsPlan& p, R r, T* out) {
  using Acc = decltype(r.init());
  constexpr int64_t kColBlock = 1024;
  const int64_t cb = std::min(p.cols, kColBlock), blocks = (p.cols + cb - 1) / cb;
  const int64_t per = std::max<int64_t>(1, kReduceChunk / cb), chunks = (p.rows + per - 1) / per;
  std::vector<Acc> partial(static_cast<std::size_t>(p.outer * chunks * p.cols));
  int64_t tasks = p.outer * blocks * chunks;
  parallel_for(tasks, std::max<int64_t>(1, kParallelThreshold / (per * cb)), [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      int64_t o = t / (blocks * chunks), b = (t / chunks) % blocks, c = t % chunks;
      int64_t j0 = b * cb, w = std::min(cb, p.cols - j0);
      Acc* acc = partial.data() + (o * chunks + c) * p.cols + j0;
      for (int64_t j = 0; j < w; ++j) acc[j] = r.init();
      for (int64_t i = c * per; i < std::min(p.rows, (c + 1) * per); ++i) {
        const T* row = src + o * p.outer_stride + i * p.row_stride + j0;
        for (int64_t j = 0; j < w; ++j) acc[j] = r.step(acc[j], row[j]);
      }
    }
  });
  for (int64_t o = 0; o < p.outer; ++o) {
    Acc* first = partial.data() + o * chunks * p.cols;
    for (int64_t c = 1; c < chunks; ++c) {
      const Acc* next = first + c * p.cols;
      for (int64_t j = 0; j < p.cols; ++j) first[j] = r.merge(first[j], next[j]);
    }
    for (int64_t j = 0; j < p.cols; ++j) out[o * p.cols + j] = r.finish(first[j], p.rows);
  }
}

// Reduces x over the masked axes. R: reducer with Acc, init(), step(acc, v),
// merge(acc, acc), finish(acc, count) -> T.
template <class T, class R>
Tensor<T> reduce(const Tensor<T>& x, const std::vector<bool>& mask, bool keepdim, R r) {
  ReducePlan p = plan_reduce(x, mask, keepdim);
  Tensor<T> out(p.out_shape);
  // Reducing leading axes: walk rows in memory order instead of strided columns.
  if (RowsPlan rp = plan_rows(x, mask); rp.ok) {
    reduce_rows_plan(x.data(), rp, r, out.data());
    return out;
  }
  T* o = out.data();
  const T* src = x.data();
  int64_t chunks = std::max<int64_t>(1, (p.inner + kReduceChunk - 1) / kReduceChunk);
  using Acc = decltype(r.init());
  std::vector<Acc> partial(static_cast<std::size_t>(p.outer * chunks), r.init());
  int64_t tasks = p.outer * chunks;
  int64_t grain = std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(1, std::min(p.inner, kReduceChunk)));
  parallel_for(tasks, grain, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      int64_t oi = t / chunks, c = t % chunks;
      int64_t b = oi * p.inner + c * kReduceChunk, e = oi * p.inner + std::min(p.inner, (c + 1) * kReduceChunk);
      Acc acc = r.init();
      for_each_run<1>(p.perm_shape, {p.perm_strides}, b, e, [&](auto off, auto inner, int64_t len) {
        const T* q = src + off[0];
        for (int64_t i = 0; i < len; ++i) acc = r.step(acc, q[i * inner[0]]);
      });
      partial[static_cast<std::size_t>(t)] = acc;
    }
  });
  for (int64_t oi = 0; oi < p.outer; ++oi) {
    Acc acc = partial[static_cast<std::size_t>(oi * chunks)];
    for (int64_t c = 1; c < chunks; ++c) acc = r.merge(acc, partial[static_cast<std::size_t>(oi * chunks + c)]);
    o[oi] = r.finish(acc, p.inner);
  }
  return out;
}

template <class T>
struct SumReducer {
  using Acc = std::conditional_t<std::is_floating_point_v<T>, double, int64_t>;
  Acc init() const { return 0; }
  Acc step(Acc a, T v) const { return a + static_cast<Acc>(v); }
  Acc merge(Acc a, Acc b) const { return a + b; }
  T finish(Acc a, int64_t) const { return static_cast<T>(a); }
};

template <class T, bool Max>
struct ExtremeReducer {
  T init() const {
    if constexpr (std::numeric_limits<T>::has_infinity)
      return Max ? -std::numeric_limits<T>::infinity() : std::numeric_limits<T>::infinity();
    else return Max ? std::numeric_limits<T>::lowest() : std::numeric_limits<T>::max();
  }
  // NaN propagates, as in PyTorch.
  T step(T a, T v) const {
    if (v != v) return v;
    return Max ? (v > a ? v : a) : (v < a ? v : a);
  }
  T merge(T a, T b) const { return step(a, b); }
  T finish(T a, int64_t) const { return a; }
};

// Shape of a keepdim reduction: the reduced axes set to 1.
template <class T>
Tensor<T> unreduce(const Tensor<T>& g, const Shape& kept_shape, const Shape& in_shape) {
  return g.reshape(kept_shape.vec()).expand(in_shape);
}

}  // namespace detail

/// x: any -> x reduced over axes (kept as size 1 with keepdim)
template <class T>
Tensor<T> sum(const Tensor<T>& x, Axes axes = Axes::all(), bool keepdim = false) {
  profiler::Scope scope("sum");
  auto mask = axes.mask(x.ndim(), "sum");
  Tensor<T> out = detail::reduce(x, mask, keepdim, detail::SumReducer<T>{});
  Shape kept = detail::plan_reduce(x, mask, true).kept_shape;
  return autograd::record<T>("sum", out, {x}, [kept, in = x.shape()](const Tensor<T>& g, autograd::Needs) {
    return autograd::Grads<T>{detail::unreduce(g, kept, in)};
  });
}

template <class T>
Tensor<T> sum_to(const Tensor<T>& x, const Shape& shape) {
  if (x.shape() == shape) return x;
  int lead = x.ndim() - shape.ndim();
  check<ShapeError>(lead >= 0, "sum_to: cannot reduce ", x.shape(), " to the larger shape ", shape);
  std::vector<int64_t> axes;
  for (int d = 0; d < x.ndim(); ++d) {
    if (d < lead) axes.push_back(d);
    else if (shape[d - lead] == 1 && x.shape()[d] != 1) axes.push_back(d);
    else
      check<ShapeError>(shape[d - lead] == x.shape()[d], "sum_to: shape ", x.shape(), " does not broadcast from ",
                        shape);
  }
  if (axes.empty()) return x.reshape(shape.vec());
  return sum(x, axes, true).reshape(shape.vec());
}

}  // namespace strata
