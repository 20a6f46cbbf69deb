#pragma once
/// @file
/// SparseMatrix: an immutable real m×n matrix in compressed-column (CSC) form,
/// double precision, laid out exactly as CHOLMOD's cholmod_sparse (packed,
/// sorted, 64-bit indices), so CHOLMOD routines read it in place.
///
/// @code
///   std::vector<strata::Triplet> e{{0, 2, 1.0}, {1, 0, -3.5}};
///   auto A = strata::SparseMatrix::from_triplets(2, 3, e);   // duplicates are summed
///   auto y = strata::sparse_mm(A, x);                        // sparse/spmm.hpp
/// @endcode
///
/// It is built once (CHOLMOD's triplet-to-sparse conversion sorts the columns
/// and sums duplicates) and never changes afterwards, so copies share one
/// buffer and any number of threads may read it at once. The arrays are owned
/// by the matrix, not by a cholmod_common: a matrix built on one thread may be
/// used and destroyed on another.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "../core/error.hpp"
#include "../core/factories.hpp"
#include "../core/shape.hpp"
#include "../ops/tensor_ops.hpp"
#include "cholmod_common.hpp"

namespace strata {

/// One entry of a matrix in coordinate (COO) form.
struct Triplet {
  int64_t row = 0, col = 0;
  double value = 0.0;
};

class SparseMatrix {
 public:
  /// The 0×0 matrix.
  SparseMatrix() : SparseMatrix(0, 0, {0}, {}, {}) {}

  /// A rows×cols matrix holding `entries` (any order; duplicates are summed).
  /// Indices out of range and NaN/Inf values are rejected.
  static SparseMatrix from_triplets(int64_t rows, int64_t cols, std::span<const Triplet> entries) {
    const char* op = "SparseMatrix::from_triplets";
    check<ShapeError>(rows >= 0 && cols >= 0, op, ": the shape must be non-negative, got [", rows, ",", cols, "]");
    for (std::size_t k = 0; k < entries.size(); ++k) {
      const Triplet& e = entries[k];
      check<ValueError>(e.row >= 0 && e.row < rows && e.col >= 0 && e.col < cols, op, ": entry ", k, " is at (",
                        e.row, ", ", e.col, "), outside the [", rows, ",", cols, "] matrix");
      check<ValueError>(std::isfinite(e.value), op, ": entry ", k, " at (", e.row, ", ", e.col, ") has value ",
                        e.value, "; values must be finite");
    }
    cholmod_common* c = cholmod_thread_common();
    const std::size_t nnz = entries.size();
    cholmod_triplet* t = cholmod_l_allocate_triplet(static_cast<std::size_t>(rows), static_cast<std::size_t>(cols),
                                                    std::max<std::size_t>(nnz, 1), 0, CHOLMOD_REAL, c);
    detail::check_cholmod(t != nullptr, c->status, op, "cholmod_l_allocate_triplet");
    auto* ti = static_cast<SuiteSparse_long*>(t->i);
    auto* tj = static_cast<SuiteSparse_long*>(t->j);
    auto* tx = static_cast<double*>(t->x);
    for (std::size_t k = 0; k < nnz; ++k) {
      ti[k] = entries[k].row;
      tj[k] = entries[k].col;
      tx[k] = entries[k].value;
    }
    t->nnz = nnz;
    cholmod_sparse* s = cholmod_l_triplet_to_sparse(t, nnz, c);
    cholmod_l_free_triplet(&t, c);
    detail::check_cholmod(s != nullptr, c->status, op, "cholmod_l_triplet_to_sparse");
    SparseMatrix out = adopt(s);
    cholmod_l_free_sparse(&s, c);
    return out;
  }
  static SparseMatrix from_triplets(int64_t rows, int64_t cols, const std::vector<Triplet>& entries) {
    return from_triplets(rows, cols, std::span<const Triplet>(entries));
  }

  /// torch.sparse_coo_tensor(indices, values, size): indices i64 [2, nnz]
  /// (row indices, then column indices), values [nnz] -> a [rows, cols] matrix.
  template <Floating T>
  static SparseMatrix from_coo(const Tensor<int64_t>& indices, const Tensor<T>& values, int64_t rows, int64_t cols) {
    check<ShapeError>(indices.ndim() == 2 && indices.shape()[0] == 2, "SparseMatrix::from_coo: indices must be [2, nnz], got ",
                      indices.shape());
    check<ShapeError>(values.ndim() == 1 && values.shape()[0] == indices.shape()[1],
                      "SparseMatrix::from_coo: values must be [nnz] = [", indices.shape()[1], "], got ", values.shape());
    std::vector<int64_t> idx = indices.to_vector();
    std::vector<T> val = values.to_vector();
    const std::size_t nnz = val.size();
    std::vector<Triplet> e(nnz);
    for (std::size_t k = 0; k < nnz; ++k) e[k] = {idx[k], idx[nnz + k], static_cast<double>(val[k])};
    return from_triplets(rows, cols, e);
  }

  int64_t rows() const { return d_->rows; }
  int64_t cols() const { return d_->cols; }
  Shape shape() const { return {d_->rows, d_->cols}; }
  int64_t nnz() const { return static_cast<int64_t>(d_->values.size()); }

  /// CSC arrays: column j's entries are row_indices()[col_ptr()[j] .. col_ptr()[j+1]), rows ascending.
  std::span<const int64_t> col_ptr() const { return d_->col_ptr; }
  std::span<const int64_t> row_indices() const { return d_->row_idx; }
  std::span<const double> values() const { return d_->values; }

  /// Aᵀ (a new matrix, computed by CHOLMOD).
  SparseMatrix transpose() const {
    cholmod_common* c = cholmod_thread_common();
    cholmod_sparse* s = cholmod_l_transpose(cholmod(), 1, c);
    detail::check_cholmod(s != nullptr, c->status, "SparseMatrix::transpose", "cholmod_l_transpose");
    SparseMatrix out = adopt(s);
    cholmod_l_free_sparse(&s, c);
    return out;
  }
  SparseMatrix t() const { return transpose(); }

  /// The dense [rows, cols] matrix (for tests and small matrices).
  template <Floating T>
  Tensor<T> to_dense() const {
    Tensor<T> out = zeros<T>(shape());
    T* o = out.data();
    for (int64_t j = 0; j < cols(); ++j)
      for (int64_t p = d_->col_ptr[j]; p < d_->col_ptr[j + 1]; ++p)
        o[d_->row_idx[p] * cols() + j] = static_cast<T>(d_->values[p]);
    return out;
  }

  /// A read-only CHOLMOD view of this matrix, to pass to CHOLMOD routines that
  /// take a cholmod_sparse* but do not modify it (cholmod_l_sdmult,
  /// cholmod_l_transpose, ...). Valid while this matrix (or a copy) lives.
  cholmod_sparse* cholmod() const { return &d_->view; }

 private:
  struct Data {
    int64_t rows = 0, cols = 0;
    std::vector<int64_t> col_ptr, row_idx;
    std::vector<double> values;
    mutable cholmod_sparse view{};
  };

  SparseMatrix(int64_t rows, int64_t cols, std::vector<int64_t> p, std::vector<int64_t> i, std::vector<double> x) {
    auto d = std::make_shared<Data>();
    d->rows = rows;
    d->cols = cols;
    d->col_ptr = std::move(p);
    d->row_idx = std::move(i);
    d->values = std::move(x);
    // CHOLMOD wants non-null arrays even for nnz = 0; a spare slot makes
    // data() non-null without changing nnz().
    d->row_idx.reserve(d->row_idx.size() + 1);
    d->values.reserve(d->values.size() + 1);
    cholmod_sparse& v = d->view;
    v.nrow = static_cast<std::size_t>(rows);
    v.ncol = static_cast<std::size_t>(cols);
    v.nzmax = std::max<std::size_t>(d->values.size(), 1);
    v.p = d->col_ptr.data();
    v.i = d->row_idx.data();
    v.nz = nullptr;
    v.x = d->values.data();
    v.z = nullptr;
    v.stype = 0;  // unsymmetric: every stored entry counts
    v.itype = CHOLMOD_LONG;
    v.xtype = CHOLMOD_REAL;
    v.dtype = CHOLMOD_DOUBLE;
    v.sorted = 1;
    v.packed = 1;
    d_ = std::move(d);
  }

  // Copies a packed, sorted CHOLMOD matrix into a SparseMatrix (the caller frees `s`).
  static SparseMatrix adopt(const cholmod_sparse* s) {
    check(s->packed && s->sorted && s->itype == CHOLMOD_LONG && s->xtype == CHOLMOD_REAL,
          "SparseMatrix: CHOLMOD returned a matrix that is not packed, sorted, 64-bit and real");
    const auto* p = static_cast<const SuiteSparse_long*>(s->p);
    const auto* i = static_cast<const SuiteSparse_long*>(s->i);
    const auto* x = static_cast<const double*>(s->x);
    const std::size_t ncol = s->ncol, nnz = static_cast<std::size_t>(p[ncol]);
    return SparseMatrix(static_cast<int64_t>(s->nrow), static_cast<int64_t>(ncol), std::vector<int64_t>(p, p + ncol + 1),
                        std::vector<int64_t>(i, i + nnz), std::vector<double>(x, x + nnz));
  }

  std::shared_ptr<const Data> d_;
};

}  // namespace strata
