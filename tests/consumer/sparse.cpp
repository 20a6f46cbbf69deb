// The consumer's use of strata::sparse (built where that component exists):
// a sparse product against the dense one, and its gradient.
#include <strata/sparse.hpp>
#include <strata/sparse/cholmod_common.hpp>
#include <strata/sparse/sparse_matrix.hpp>
#include <strata/sparse/spmm.hpp>
#include <strata/strata.hpp>

#include <vector>

#include "consumer.hpp"

int consumer::run_sparse() {
  using namespace strata;
  Checks c("sparse");
  // [[1, 0, 2], [0, 0, 3]], with the 2 given as two entries that add up.
  SparseMatrix a =
      SparseMatrix::from_triplets(2, 3, std::vector<Triplet>{{0, 0, 1.0}, {0, 2, 1.5}, {1, 2, 3.0}, {0, 2, 0.5}});
  c.expect(a.nnz() == 3 && a.to_dense<double>().to_vector() == std::vector<double>{1, 0, 2, 0, 0, 3},
           "from_triplets sums duplicates");
  Tensor<double> x = tensor<double>({1, 2, 3, 4, 5, 6}, {3, 2}).requires_grad_();
  Tensor<double> y = sparse_mm(a, x);
  c.expect(y.to_vector() == matmul(a.to_dense<double>(), x.detach()).to_vector(), "sparse_mm is the dense product");
  sum(y).backward();
  c.expect(x.grad().to_vector() == std::vector<double>{1, 1, 0, 0, 5, 5}, "sparse_mm's gradient is a^T g");
  return c.failed();
}
