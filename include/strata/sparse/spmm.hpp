#pragma once
/// @file
/// Sparse × dense products through CHOLMOD (cholmod_l_sdmult), differentiable
/// in the dense argument.
///
/// @code
///   y = strata::sparse_mm(A, x);   // A [m, n] sparse; x [n, c] or [B, n, c] -> [m, c] or [B, m, c]
/// @endcode
///
/// A is a constant: it takes no gradient (SparseMatrix is not a tensor and is
/// never part of the graph); the gradient flows to x only, dx = Aᵀ·dy.
/// Structurally absent entries of A are never read, so a NaN in a row of x
/// that A does not touch stays out of y (a dense matmul would spread it).
///
/// CHOLMOD 5.x is double only: float x is converted to double at the boundary
/// and the result rounded back to float once. The batch is one product: x is
/// laid out as the n × (B·c) column-major matrix CHOLMOD expects and A is
/// applied to all B·c columns; the columns are split over threads in chunks
/// whose size depends on the problem only, each thread with its own
/// cholmod_common, so results are bitwise the same for any thread count.
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/parallel.hpp"
#include "../ops/tensor_ops.hpp"
#include "sparse_matrix.hpp"

namespace strata {

namespace detail {

// A CHOLMOD view of a column-major rows×cols double buffer (no copy).
inline cholmod_dense cholmod_dense_view(double* data, int64_t rows, int64_t cols) {
  cholmod_dense d{};
  d.nrow = d.d = static_cast<std::size_t>(rows);
  d.ncol = static_cast<std::size_t>(cols);
  d.nzmax = static_cast<std::size_t>(rows * cols);
  d.x = data;
  d.xtype = CHOLMOD_REAL;
  d.dtype = CHOLMOD_DOUBLE;
  return d;
}

// out[b, :, j] = op(A)·x[b, :, j] for every b and j; op(A) = A or Aᵀ.
// x: [B, k, c] with k = op(A)'s columns -> fresh [B, r, c], r = op(A)'s rows.
template <Floating T>
Tensor<T> sparse_mm_kernel(const SparseMatrix& a, const Tensor<T>& x3, bool transpose) {
  const int64_t B = x3.shape()[0], k = x3.shape()[1], c = x3.shape()[2];
  const int64_t r = transpose ? a.cols() : a.rows();
  const int64_t ncols = B * c;
  if (ncols == 0 || r == 0 || k == 0 || a.nnz() == 0) return zeros<T>({B, r, c});
  Tensor<T> out{Shape{B, r, c}};  // every element is written below
  Tensor<T> xc = x3.detach().contiguous();
  const T* px = xc.data();
  T* po = out.data();
  // A chunk of columns is worth a thread once it holds ~kParallelThreshold flops.
  const int64_t per_col = a.nnz() + k + r;
  const int64_t grain = std::max<int64_t>(1, kParallelThreshold / std::max<int64_t>(per_col, 1));
  std::atomic<int> failed{0};
  parallel_for(ncols, grain, [&](int64_t lo, int64_t hi) {
    const int64_t w = hi - lo;
    // Column q of the batch is (b, j) = (q / c, q % c); in column-major buffers.
    std::vector<double> xs(static_cast<std::size_t>(k * w)), ys(static_cast<std::size_t>(r * w));
    for (int64_t q = lo; q < hi; ++q) {
      const T* src = px + (q / c) * k * c + (q % c);
      double* dst = xs.data() + (q - lo) * k;
      for (int64_t i = 0; i < k; ++i) dst[i] = static_cast<double>(src[i * c]);
    }
    cholmod_dense X = cholmod_dense_view(xs.data(), k, w), Y = cholmod_dense_view(ys.data(), r, w);
    double one[2] = {1.0, 0.0}, zero[2] = {0.0, 0.0};
    cholmod_common* cm = cholmod_thread_common();
    if (!cholmod_l_sdmult(a.cholmod(), transpose ? 1 : 0, one, zero, &X, &Y, cm) || cm->status < CHOLMOD_OK) {
      failed.store(cm->status < CHOLMOD_OK ? cm->status : CHOLMOD_INVALID);
      return;  // parallel_for bodies must not throw
    }
    for (int64_t q = lo; q < hi; ++q) {
      T* dst = po + (q / c) * r * c + (q % c);
      const double* src = ys.data() + (q - lo) * r;
      for (int64_t i = 0; i < r; ++i) dst[i * c] = static_cast<T>(src[i]);
    }
  });
  if (int s = failed.load()) check_cholmod(false, s, "sparse_mm", "cholmod_l_sdmult");
  return out;
}

// y = op(A)·x with its backward, dx = op(A)ᵀ·dy: the same op with the
// transpose flag flipped, so double backward works too.
template <Floating T>
Tensor<T> sparse_mm_op(const SparseMatrix& a, const Tensor<T>& x, bool transpose) {
  const bool batched = x.ndim() == 3;
  Tensor<T> x3 = batched ? x.detach() : x.detach().unsqueeze(0);
  Tensor<T> y = sparse_mm_kernel(a, x3, transpose);
  if (!batched) y = y.squeeze(0);
  return autograd::record<T>(transpose ? "sparse_mm (transposed)" : "sparse_mm", y, {x},
                             [a, transpose](const Tensor<T>& g, autograd::Needs) {
                               return autograd::Grads<T>{sparse_mm_op(a, g, !transpose)};
                             });
}

}  // namespace detail

/// torch.sparse.mm with a batch: a [m, n] (sparse, no gradient), x [n, c] or
/// [B, n, c] -> [m, c] or [B, m, c]. Differentiable in x: dx = aᵀ·dy.
template <Floating T>
Tensor<T> sparse_mm(const SparseMatrix& a, const Tensor<T>& x) {
  check<ShapeError>(x.ndim() == 2 || x.ndim() == 3, "sparse_mm: x must be [n, c] or [B, n, c], got ", x.shape());
  check<ShapeError>(x.shape()[x.ndim() - 2] == a.cols(), "sparse_mm: inner dimensions differ: a is ", a.shape(),
                    ", x is ", x.shape());
  return detail::sparse_mm_op(a, x, false);
}

}  // namespace strata
