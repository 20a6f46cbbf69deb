#pragma once
/// @file
/// Matrix products: matmul with torch.matmul semantics, bmm and linear, on
/// the GEMM kernel of gemm.hpp (in bf16 with fp32 accumulation inside an
/// AutocastGuard, autocast.hpp). Backward rules are matmuls themselves, so
/// double backward works.
#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/parallel.hpp"
#include "autocast.hpp"
#include "tensor_ops.hpp"
#include "elementwise.hpp"
#include "gemm.hpp"
#include "reduce.hpp"
#include "shape.hpp"

namespace strata {

namespace detail {

// How GEMM can read the last two dims of a tensor without a copy.
struct MatrixLayout {
  bool ok = false;     // false: needs a contiguous copy
  bool trans = false;  // stored transposed (column-major)
  int64_t ld = 1;
};
inline MatrixLayout matrix_layout(int64_t rows, int64_t cols, int64_t s_row, int64_t s_col) {
  // Size-1 dims have meaningless strides; pick the other layout's natural one.
  if ((cols == 1 || s_col == 1) && (rows == 1 || s_row >= std::max<int64_t>(cols, 1)))
    return {true, false, rows == 1 ? std::max<int64_t>(cols, 1) : s_row};
  if ((rows == 1 || s_row == 1) && (cols == 1 || s_col >= std::max<int64_t>(rows, 1)))
    return {true, true, cols == 1 ? std::max<int64_t>(rows, 1) : s_col};
  return {};
}

// x's last two dims as a GEMM operand of rows × cols with the given strides:
// read in place when a layout fits, else x is replaced by a contiguous copy.
template <class T>
MatrixLayout matrix_operand(Tensor<T>& x, int64_t rows, int64_t cols, int64_t s_row, int64_t s_col) {
  MatrixLayout l = matrix_layout(rows, cols, s_row, s_col);
  if (l.ok) return l;
  x = copy_contiguous(x);
  return {true, false, std::max<int64_t>(cols, 1)};
}

// C = op(A)·op(B) + beta·C at precision p: bf16 operands with fp32
// accumulation for float under Precision::bf16, else gemm<T>. Its callers
// time their GEMM calls as "gemm" in the profiler (on the calling thread,
// around any batch spread over the threads): the kernels alone, forward and
// backward, the share of a step that bf16 can speed up.
template <class T>
void gemm_at(Precision p, bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, const T* a, int64_t lda,
             const T* b, int64_t ldb, T beta, T* c, int64_t ldc) {
  if constexpr (std::is_same_v<T, float>)
    if (p == Precision::bf16) return gemm_bf16(trans_a, trans_b, m, n, k, 1.0f, a, lda, b, ldb, beta, c, ldc);
  gemm<T>(trans_a, trans_b, m, n, k, T(1), a, lda, b, ldb, beta, c, ldc);
}

// The forward kernel: a [..., n, k], b [..., k, m] (both at least 2-D) ->
// fresh [broadcast(...), n, m]. Batch dims are read through broadcast
// strides (no expanded copies).
template <class T>
Tensor<T> matmul_kernel(Tensor<T> a, Tensor<T> b, Precision p) {
  int na = a.ndim(), nbd = b.ndim();
  int64_t n = a.shape()[na - 2], k = a.shape()[na - 1], m = b.shape()[nbd - 1];
  Shape ba(a.shape().begin(), a.shape().end() - 2), bb(b.shape().begin(), b.shape().end() - 2);
  Shape batch = broadcast_shapes(ba, bb, "matmul");
  MatrixLayout la = matrix_operand(a, n, k, a.strides()[na - 2], a.strides()[na - 1]);
  MatrixLayout lb = matrix_operand(b, k, m, b.strides()[nbd - 2], b.strides()[nbd - 1]);
  Shape out_shape = batch;
  out_shape.push_back(n);
  out_shape.push_back(m);
  Tensor<T> out(out_shape);
  int64_t count = batch.numel();
  if (out.numel() == 0) return out;
  Strides sa = broadcast_strides(ba, Strides(a.strides().begin(), a.strides().end() - 2), batch);
  Strides sb = broadcast_strides(bb, Strides(b.strides().begin(), b.strides().end() - 2), batch);
  const T* pa = a.data();
  const T* pb = b.data();
  T* po = out.data();
  auto one = [&](int64_t i) {
    int64_t oa = 0, ob = 0, rem = i;
    for (int d = batch.ndim() - 1; d >= 0; --d) {
      int64_t idx = rem % batch[d];
      rem /= batch[d];
      oa += idx * sa[d];
      ob += idx * sb[d];
    }
    gemm_at<T>(p, la.trans, lb.trans, n, m, k, pa + oa, la.ld, pb + ob, lb.ld, T(0), po + i * n * m, m);
  };
  // A batch is spread over the threads, each gemm running serially (with
  // the same blocks, so the result does not change). Products that gemm
  // splits anyway run one after another, each using the threads, when the
  // batch is too short to share evenly. The choice changes the speed only.
  int64_t blocks = gemm_tasks<T>(n, m, k);
  int64_t work = std::max<int64_t>(1, n * m * std::max<int64_t>(k, 1));
  int64_t grain = std::max<int64_t>(1, (int64_t{64} * 64 * 64) / work);
  int64_t threads = get_num_threads();
  bool split_each = blocks >= 2 && count % threads != 0 && count < 4 * threads;
  profiler::Scope scope("gemm");
  if (count == 1 || split_each || grain >= count) {
    for (int64_t i = 0; i < count; ++i) one(i);
  } else {
    parallel_for(count, grain, [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) one(i);
    });
  }
  return out;
}

// a [..., n, k], b [..., k, m], both at least 2-D; the backward products
// run at the forward's precision.
template <class T>
Tensor<T> matmul_nd(const Tensor<T>& a, const Tensor<T>& b, Precision p) {
  profiler::Scope scope("matmul");
  Tensor<T> out = matmul_kernel(a, b, p);
  return autograd::record<T>("matmul", out, {a, b},
                             [sa = autograd::SavedTensor<T>(a), sb = autograd::SavedTensor<T>(b), p](
                                 const Tensor<T>& g, autograd::Needs need) {
                               const Tensor<T>& as = sa.get("matmul");
                               const Tensor<T>& bs = sb.get("matmul");
                               Tensor<T> ga, gb;
                               if (need[0]) ga = sum_to(matmul_nd(g, bs.transpose(-1, -2), p), as.shape());
                               if (need[1]) gb = sum_to(matmul_nd(as.transpose(-1, -2), g, p), bs.shape());
                               return autograd::Grads<T>{ga, gb};
                             });
}

}  // namespace detail

/// torch.matmul: 1-D·1-D -> [] (dot); [k]·[..., k, m] -> [..., m];
/// [..., n, k]·[k] -> [..., n]; a: [..., n, k], b: [..., k, m] -> [..., n, m]
/// with the batch dims broadcast.
template <class T>
Tensor<T> matmul(const Tensor<T>& a, const Tensor<T>& b) {
  check<ShapeError>(a.ndim() >= 1 && b.ndim() >= 1, "matmul: both arguments need at least 1 dimension, got a ",
                    a.shape(), " and b ", b.shape());
  int64_t ka = a.shape()[a.ndim() - 1];
  int64_t kb = b.ndim() == 1 ? b.shape()[0] : b.shape()[b.ndim() - 2];
  check<ShapeError>(ka == kb, "matmul: inner dimensions differ: a is ", a.shape(), ", b is ", b.shape());
  for (int i = 3; i <= std::min(a.ndim(), b.ndim()); ++i) {
    int64_t da = a.shape()[a.ndim() - i], db = b.shape()[b.ndim() - i];
    check<ShapeError>(da == db || da == 1 || db == 1, "matmul: batch dimensions cannot be broadcast: a is ",
                      a.shape(), ", b is ", b.shape());
  }
  if (a.ndim() == 1 && b.ndim() == 1)
    return detail::matmul_nd(a.unsqueeze(0), b.unsqueeze(1), autocast_precision()).reshape({});
  if (a.ndim() == 1) return matmul(a.unsqueeze(0), b).squeeze(-2);
  if (b.ndim() == 1) return matmul(a, b.unsqueeze(1)).squeeze(-1);
  // [..., n, k]·[k, m]: one tall GEMM instead of a batch of short ones.
  if (b.ndim() == 2 && a.ndim() > 2 && a.is_contiguous()) {
    std::vector<int64_t> s = a.shape().vec();
    s.back() = b.shape()[1];
    return detail::matmul_nd(a.reshape({-1, ka}), b, autocast_precision()).reshape(s);
  }
  return detail::matmul_nd(a, b, autocast_precision());
}

/// a: [B, n, k], b: [B, k, m] -> [B, n, m] (no broadcasting)
template <class T>
Tensor<T> bmm(const Tensor<T>& a, const Tensor<T>& b) {
  check<ShapeError>(a.ndim() == 3 && b.ndim() == 3, "bmm: expected two 3-D tensors, got a ", a.shape(), " and b ",
                    b.shape());
  check<ShapeError>(a.shape()[0] == b.shape()[0], "bmm: batch sizes differ: a is ", a.shape(), ", b is ",
                    b.shape());
  check<ShapeError>(a.shape()[2] == b.shape()[1], "bmm: inner dimensions differ: a is ", a.shape(), ", b is ",
                    b.shape());
  return detail::matmul_nd(a, b, autocast_precision());
}

namespace detail {

// The forward kernel of linear: x viewed as [rows, in] (a copy only when no
// matrix view exists), y[rows, out] = x·wᵀ + b. The bias is written into
// every row of y first and GEMM adds the product to it (beta = 1): no second
// pass over y and no broadcast add.
template <class T>
Tensor<T> linear_kernel(Tensor<T> x, Tensor<T> w, const Tensor<T>& b, const Shape& y_shape, int64_t rows,
                        Precision p) {
  const int64_t in = w.shape()[1], out = w.shape()[0];
  // x as [rows, in]: a view unless reshaping it would copy.
  Strides sx;
  if (!view_strides(x.shape(), x.strides(), Shape{rows, in}, sx)) {
    x = copy_contiguous(x);
    sx = Strides{in, 1};
  }
  MatrixLayout lx = matrix_operand(x, rows, in, sx[0], sx[1]);
  MatrixLayout lw = matrix_operand(w, out, in, w.strides()[0], w.strides()[1]);
  Tensor<T> y(y_shape);
  if (y.numel() == 0) return y;
  T* py = y.data();
  if (b.defined()) {
    const T* pb = b.data();
    const int64_t bs = b.strides()[0];
    parallel_for(rows, std::max<int64_t>(1, elementwise_grain(rows * out) / out), [&](int64_t lo, int64_t hi) {
      for (int64_t r = lo; r < hi; ++r)
        for (int64_t j = 0; j < out; ++j) py[r * out + j] = pb[j * bs];
    });
  }
  // op(B) = wᵀ: w stored row-major [out, in] is B transposed; stored
  // column-major it is wᵀ row-major.
  profiler::Scope scope("gemm");
  gemm_at<T>(p, lx.trans, !lw.trans, rows, out, in, x.data(), lx.ld, w.data(), lw.ld, b.defined() ? T(1) : T(0), py,
             out);
  return y;
}

}  // namespace detail

/// x: [..., in], w: [out, in], b: [out] or undefined -> [..., out] = x·wᵀ + b,
/// one node. Backward, from differentiable ops (double backward): with x and
/// g seen as [rows, in] and [rows, out], dx = g·w, dw = gᵀ·x, db = Σ_rows g;
/// the products at the forward's precision (autocast.hpp), the bias sum in fp32.
template <class T>
Tensor<T> linear(const Tensor<T>& x, const Tensor<T>& w, const Tensor<T>& b = Tensor<T>()) {
  profiler::Scope scope("linear");
  check<ShapeError>(w.ndim() == 2, "linear: weight must be 2-D [out, in], got ", w.shape());
  check<ShapeError>(x.ndim() >= 1 && x.shape()[x.ndim() - 1] == w.shape()[1], "linear: input ", x.shape(),
                    " does not end in the weight's in_features (weight is ", w.shape(), ")");
  if (b.defined())
    check<ShapeError>(b.ndim() == 1 && b.shape()[0] == w.shape()[0], "linear: bias must be [", w.shape()[0],
                      "] for weight ", w.shape(), ", got ", b.shape());
  const int64_t in = w.shape()[1], out = w.shape()[0];
  int64_t rows = 1;
  for (int d = 0; d + 1 < x.ndim(); ++d) rows *= x.shape()[d];
  Shape y_shape = x.shape();
  y_shape[y_shape.ndim() - 1] = out;
  const Precision p = autocast_precision();
  Tensor<T> y = detail::linear_kernel(x, w, b, y_shape, rows, p);
  return autograd::record<T>(
      "linear", y, {x, w, b},
      [sx = autograd::SavedTensor<T>(x), sw = autograd::SavedTensor<T>(w), rows, in, out, p](const Tensor<T>& g,
                                                                                             autograd::Needs need) {
        const Tensor<T>& xs = sx.get("linear");
        const Tensor<T>& ws = sw.get("linear");
        auto as_matrix = [](const Tensor<T>& t, int64_t r, int64_t c) {
          return t.ndim() == 2 ? t : t.reshape({r, c});
        };
        Tensor<T> g2 = as_matrix(g, rows, out);
        autograd::Grads<T> grads(3);
        if (need[0]) {
          grads[0] = detail::matmul_nd(g2, ws, p);
          if (xs.ndim() != 2) grads[0] = grads[0].reshape(xs.shape().vec());
        }
        if (need[1]) grads[1] = detail::matmul_nd(g2.t(), as_matrix(xs, rows, in), p);
        if (need[2]) grads[2] = sum(g2, 0);
        return grads;
      });
}

}  // namespace strata
