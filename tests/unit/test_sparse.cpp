// The sparse layer: SparseMatrix construction (CHOLMOD's triplet conversion),
// transpose, and sparse_mm against the dense product in float and double,
// with empty rows/columns, batches, gradients (finite differences in
// double), thread safety and bad input.
#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <strata/sparse.hpp>
#include <strata/strata.hpp>
#include <thread>
#include <vector>

using namespace strata;

namespace {

// A random m×n matrix with about `density`·m·n entries, plus its dense twin.
std::vector<Triplet> random_triplets(int64_t m, int64_t n, double density, uint64_t seed) {
  Generator g(seed);
  Tensor<double> keep = rand<double>({m, n}, g), val = randn<double>({m, n}, g);
  std::vector<Triplet> e;
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j)
      if (keep(i, j) < density) e.push_back({i, j, val(i, j)});
  return e;
}

template <class T>
double max_abs_diff(const Tensor<T>& a, const Tensor<T>& b) {
  EXPECT_EQ(a.shape(), b.shape());
  auto x = a.to_vector(), y = b.to_vector();
  double d = 0;
  for (std::size_t i = 0; i < x.size(); ++i) d = std::max(d, std::fabs(double(x[i]) - double(y[i])));
  return d;
}

template <class T>
bool bitwise_equal(const Tensor<T>& a, const Tensor<T>& b) {
  auto x = a.to_vector(), y = b.to_vector();
  return a.shape() == b.shape() && std::memcmp(x.data(), y.data(), x.size() * sizeof(T)) == 0;
}

}  // namespace

TEST(SparseMatrix, FromTripletsSortsAndSumsDuplicates) {
  // Out of order, with (1, 2) given twice.
  std::vector<Triplet> e{{1, 2, 4.0}, {0, 0, 1.0}, {2, 1, -2.0}, {1, 2, 0.5}, {0, 2, 3.0}};
  auto A = SparseMatrix::from_triplets(3, 4, e);
  EXPECT_EQ(A.rows(), 3);
  EXPECT_EQ(A.cols(), 4);
  EXPECT_EQ(A.shape(), Shape({3, 4}));
  EXPECT_EQ(A.nnz(), 4);
  EXPECT_EQ(std::vector<int64_t>(A.col_ptr().begin(), A.col_ptr().end()), (std::vector<int64_t>{0, 1, 2, 4, 4}));
  EXPECT_EQ(std::vector<int64_t>(A.row_indices().begin(), A.row_indices().end()),
            (std::vector<int64_t>{0, 2, 0, 1}));
  EXPECT_EQ(std::vector<double>(A.values().begin(), A.values().end()), (std::vector<double>{1.0, -2.0, 3.0, 4.5}));
  auto D = A.to_dense<double>();
  EXPECT_EQ(D(1, 2), 4.5);
  EXPECT_EQ(D(2, 1), -2.0);
  EXPECT_EQ(D(2, 3), 0.0);
}

TEST(SparseMatrix, FromCooMatchesFromTriplets) {
  auto idx = tensor<int64_t>({0, 2, 1, /*cols*/ 1, 0, 1}, {2, 3});
  auto val = tensor<float>({1.5f, -1.0f, 2.0f}, {3});
  auto A = SparseMatrix::from_coo(idx, val, 3, 2);
  auto D = A.to_dense<float>();
  EXPECT_EQ(D(0, 1), 1.5f);
  EXPECT_EQ(D(2, 0), -1.0f);
  EXPECT_EQ(D(1, 1), 2.0f);
  EXPECT_EQ(A.nnz(), 3);
}

TEST(SparseMatrix, TransposeIsTheDenseTranspose) {
  auto A = SparseMatrix::from_triplets(5, 7, random_triplets(5, 7, 0.4, 1));
  auto At = A.transpose();
  EXPECT_EQ(At.shape(), Shape({7, 5}));
  EXPECT_EQ(At.nnz(), A.nnz());
  EXPECT_EQ(max_abs_diff(At.to_dense<double>(), A.to_dense<double>().t().contiguous()), 0.0);
}

TEST(SparseMatrix, EmptyAndDefault) {
  SparseMatrix none;
  EXPECT_EQ(none.shape(), Shape({0, 0}));
  EXPECT_EQ(none.nnz(), 0);
  auto Z = SparseMatrix::from_triplets(3, 2, std::vector<Triplet>{});
  EXPECT_EQ(Z.nnz(), 0);
  EXPECT_EQ(Z.transpose().shape(), Shape({2, 3}));
  auto y = sparse_mm(Z, ones<float>({2, 4}));
  EXPECT_EQ(y.shape(), Shape({3, 4}));
  EXPECT_EQ(max_abs_diff(y, zeros<float>({3, 4})), 0.0);
}

TEST(SparseMatrix, RejectsBadEntries) {
  auto msg = [](auto f) {
    try {
      f();
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(msg([] { SparseMatrix::from_triplets(2, 2, std::vector<Triplet>{{2, 0, 1.0}}); }).find("outside the [2,2]"),
            std::string::npos);
  EXPECT_NE(msg([] { SparseMatrix::from_triplets(2, 2, std::vector<Triplet>{{0, -1, 1.0}}); }).find("(0, -1)"),
            std::string::npos);
  EXPECT_NE(msg([] { SparseMatrix::from_triplets(2, 2, std::vector<Triplet>{{0, 0, NAN}}); }).find("finite"),
            std::string::npos);
  EXPECT_NE(msg([] { SparseMatrix::from_triplets(2, 2, std::vector<Triplet>{{0, 0, INFINITY}}); }).find("finite"),
            std::string::npos);
  EXPECT_NE(msg([] { SparseMatrix::from_triplets(-1, 2, std::vector<Triplet>{}); }).find("non-negative"),
            std::string::npos);
  EXPECT_THROW(SparseMatrix::from_coo(tensor<int64_t>({0, 1, 2}, {3, 1}), tensor<double>({1.0}), 2, 2), ShapeError);
  EXPECT_THROW(SparseMatrix::from_coo(tensor<int64_t>({0, 1}, {2, 1}), tensor<double>({1.0, 2.0}), 2, 2), ShapeError);
}

TEST(SparseMm, MatchesDenseDouble) {
  auto A = SparseMatrix::from_triplets(13, 29, random_triplets(13, 29, 0.2, 2));
  Generator g(3);
  auto x = randn<double>({29, 6}, g);
  auto y = sparse_mm(A, x);
  EXPECT_EQ(y.shape(), Shape({13, 6}));
  EXPECT_LT(max_abs_diff(y, matmul(A.to_dense<double>(), x)), 1e-13);
}

TEST(SparseMm, MatchesDenseFloat) {
  auto A = SparseMatrix::from_triplets(17, 11, random_triplets(17, 11, 0.3, 4));
  Generator g(5);
  auto x = randn<float>({11, 5}, g);
  auto y = sparse_mm(A, x);
  // Computed in double, rounded once: within one float rounding of the exact product.
  auto exact = matmul(A.to_dense<double>(), x.to<double>());
  auto yd = y.to<double>();
  auto e = exact.to_vector(), v = yd.to_vector();
  for (std::size_t i = 0; i < e.size(); ++i) EXPECT_EQ(v[i], double(float(e[i]))) << i;
}

TEST(SparseMm, EmptyRowsAndColumns) {
  // Row 1 and column 2 of A are empty: y's row 1 is zero, x's row 2 is never read.
  std::vector<Triplet> e{{0, 0, 2.0}, {2, 1, -1.0}, {3, 3, 0.5}, {0, 3, 1.0}};
  auto A = SparseMatrix::from_triplets(4, 4, e);
  auto x = tensor<double>({1, 2, 3, 4, NAN, NAN, 7, 8}, {4, 2});
  auto y = sparse_mm(A, x);
  auto expect = tensor<double>({2 + 7, 4 + 8, 0, 0, -3, -4, 3.5, 4}, {4, 2});
  EXPECT_EQ(max_abs_diff(y, expect), 0.0);
}

TEST(SparseMm, BatchedEqualsEachBatchAndNonContiguousInput) {
  auto A = SparseMatrix::from_triplets(9, 16, random_triplets(9, 16, 0.25, 6));
  Generator g(7);
  auto x = randn<float>({4, 3, 16}, g).transpose(1, 2);  // [4, 16, 3], not contiguous
  ASSERT_FALSE(x.is_contiguous());
  auto y = sparse_mm(A, x);
  ASSERT_EQ(y.shape(), Shape({4, 9, 3}));
  for (int64_t b = 0; b < 4; ++b) EXPECT_TRUE(bitwise_equal(y.select(0, b).contiguous(), sparse_mm(A, x.select(0, b))));
  EXPECT_LT(max_abs_diff(y, matmul(A.to_dense<float>(), x)), 1e-5);
  auto none = sparse_mm(A, zeros<float>({0, 16, 3}));
  EXPECT_EQ(none.shape(), Shape({0, 9, 3}));
}

TEST(SparseMm, GradcheckDouble) {
  auto A = SparseMatrix::from_triplets(6, 8, random_triplets(6, 8, 0.4, 8));
  Generator g(9);
  for (const Shape& s : {Shape{8, 3}, Shape{2, 8, 3}}) {
    auto fn = [A](const std::vector<Tensor<double>>& in) { return sparse_mm(A, in[0]); };
    auto x = randn<double>(s, g);
    auto r = gradcheck(fn, {x});
    EXPECT_TRUE(r) << r;
    auto r2 = gradgradcheck([A](const std::vector<Tensor<double>>& in) { return sparse_mm(A, mul(in[0], in[0])); },
                            {x});
    EXPECT_TRUE(r2) << r2;
  }
}

TEST(SparseMm, GradientIsTransposedProduct) {
  auto A = SparseMatrix::from_triplets(5, 4, random_triplets(5, 4, 0.5, 10));
  Generator g(11);
  auto x = randn<float>({4, 2}, g).requires_grad_();
  auto dy = randn<float>({5, 2}, g);
  sparse_mm(A, x).backward(dy);
  EXPECT_LT(max_abs_diff(x.grad(), matmul(A.to_dense<float>().t(), dy)), 1e-6);
}

TEST(SparseMm, BitwiseSameForOneAndTwoThreads) {
  auto A = SparseMatrix::from_triplets(16, 1024, random_triplets(16, 1024, 0.1, 12));
  Generator g(13);
  auto x = randn<float>({64, 1024, 8}, g);
  int old = get_num_threads();
  set_num_threads(1);
  auto one = sparse_mm(A, x);
  set_num_threads(2);
  auto two = sparse_mm(A, x);
  set_num_threads(old);
  EXPECT_TRUE(bitwise_equal(one, two));
}

TEST(SparseMm, ConcurrentCallsAreSafe) {
  // Many products at once from parallel_for and from plain std::threads, on one
  // shared matrix: each thread's own cholmod_common keeps them apart.
  auto A = SparseMatrix::from_triplets(32, 200, random_triplets(32, 200, 0.2, 14));
  Generator g(15);
  std::vector<Tensor<double>> xs;
  std::vector<Tensor<double>> expect;
  for (int i = 0; i < 16; ++i) {
    xs.push_back(randn<double>({200, 4}, g));
    expect.push_back(sparse_mm(A, xs.back()));
  }
  int old = get_num_threads();
  set_num_threads(std::max(2, omp_get_num_procs()));
  std::atomic<int> bad{0};
  for (int rep = 0; rep < 20; ++rep)
    parallel_for(16, 1, [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i)
        if (!bitwise_equal(sparse_mm(A, xs[static_cast<std::size_t>(i)]), expect[static_cast<std::size_t>(i)])) ++bad;
    });
  set_num_threads(old);
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([&, t] {
      for (int i = 0; i < 40; ++i) {
        std::size_t j = static_cast<std::size_t>((i + t) % 16);
        if (!bitwise_equal(sparse_mm(A, xs[j]), expect[j])) ++bad;
        if (A.transpose().nnz() != A.nnz()) ++bad;
      }
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(bad.load(), 0);
}

TEST(SparseMm, RejectsBadShapes) {
  auto A = SparseMatrix::from_triplets(3, 4, std::vector<Triplet>{{0, 0, 1.0}});
  EXPECT_THROW(sparse_mm(A, zeros<float>({5, 2})), ShapeError);
  EXPECT_THROW(sparse_mm(A, zeros<float>({4})), ShapeError);
  EXPECT_THROW(sparse_mm(A, zeros<float>({1, 1, 4, 2})), ShapeError);
  try {
    sparse_mm(A, zeros<double>({2, 3, 2}));
    FAIL() << "no error";
  } catch (const ShapeError& e) {
    EXPECT_NE(std::string(e.what()).find("inner dimensions differ: a is [3,4], x is [2,3,2]"), std::string::npos)
        << e.what();
  }
  auto r = check_rejects([A](const std::vector<Tensor<double>>& in) { return sparse_mm(A, in[0]); },
                         {zeros<double>({3, 2})});
  EXPECT_TRUE(r) << r;
}
