// The GEMM kernel (ops/gemm.hpp) against a naive double-accumulated
// reference: all four transpose combinations, edge shapes around the
// micro-tile and cache blocks, alpha/beta, padded leading dimensions (NaN in
// the padding, so a read past the matrix shows), bitwise equality across
// thread counts, and matmul/bmm on strided and transposed tensor views.
#include <gtest/gtest.h>
#include <omp.h>

#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "gemm_test_helpers.hpp"

namespace {

using strata::Tensor;
using strata::detail::gemm;

using strata_test::gemm::Case;
using strata_test::gemm::Problem;
using strata_test::gemm::Stored;
using strata_test::gemm::bitwise_equal;
using strata_test::gemm::describe;
using strata_test::gemm::kNaN;
using strata_test::gemm::kSentinel;
using strata_test::gemm::make_problem;
using strata_test::gemm::random_stored;
using strata_test::gemm::with_threads;

Stored run(const Problem& p) {
  Stored out = p.c0;
  const Case& c = p.c;
  gemm<float>(c.ta, c.tb, c.m, c.n, c.k, c.alpha, p.a.v.data(), p.a.ld, p.b.v.data(), p.b.ld, c.beta, out.v.data(),
              out.ld);
  return out;
}

// Every element of C against the reference alpha·Σ a·b + beta·c0 computed in
// double. The bound is the standard one for a k-term float dot product,
// (k + 2)·eps·(|alpha|·Σ|a·b| + |beta·c0|), times 2 for slack; the padding of
// C must still hold the sentinel.
void check(const Problem& p, const Stored& out) {
  const Case& c = p.c;
  strata_test::gemm::expect_elements(p, out, [&](int64_t i, int64_t j) -> std::string {
    double sum = 0, mag = 0;
    for (int64_t q = 0; q < c.k; ++q) {
      double x = c.ta ? p.a.at(q, i) : p.a.at(i, q);
      double y = c.tb ? p.b.at(j, q) : p.b.at(q, j);
      sum += x * y;
      mag += std::fabs(x * y);
    }
    double old = c.beta == 0.0f ? 0.0 : static_cast<double>(p.c0.at(i, j));
    double want = c.alpha * sum + c.beta * old;
    double bound = std::fabs(c.alpha) * mag + std::fabs(c.beta * old);
    double tol = 2.0 * (static_cast<double>(c.k) + 2.0) * FLT_EPSILON * bound;
    if (std::fabs(out.at(i, j) - want) <= tol + 1e-30) return "";
    return "want " + std::to_string(want) + " +- " + std::to_string(tol);
  });
}

void run_and_check(const Case& c, uint32_t seed) {
  Problem p = make_problem(c, seed);
  check(p, run(p));
}

class GemmTrans : public ::testing::TestWithParam<std::pair<bool, bool>> {};

}  // namespace

// Every m from 1 to 70 (all row-edge micro-tiles, 1..5 panels) against
// widths around one and two vectors and depths 0, 1 and small.
TEST_P(GemmTrans, SmallShapesAroundTheMicroTile) {
  auto [ta, tb] = GetParam();
  const int64_t ns[] = {1, 2, 7, 8, 9, 15, 16, 17, 31, 32, 33, 48, 63, 64, 65, 70};
  const int64_t ks[] = {0, 1, 2, 5, 16, 17, 33};
  strata_test::gemm::sweep_small_shapes(ta, tb, ns, ks, run_and_check);
}

// Shapes with partial tiles in both directions, several K blocks (k > kKC),
// several column blocks in one task (n > kNC: A panels are reused), and row
// and column splits into tasks.
TEST_P(GemmTrans, LargerShapesWithEdges) {
  auto [ta, tb] = GetParam();
  run_and_check({ta, tb, 101, 131, 70}, 11);
  run_and_check({ta, tb, 257, 97, 803}, 12);  // k > kKC: three K blocks
  run_and_check({ta, tb, 45, 600, 120}, 13);  // column split
  run_and_check({ta, tb, 30, 1100, 24}, 15);  // one task, three column blocks
  run_and_check({ta, tb, 600, 37, 41}, 14);
  run_and_check({ta, tb, 40, 30, 2100, 0.5f, -1.0f, 5}, 16);  // deep and narrow: split along K
  run_and_check({ta, tb, 131, 70, 1500}, 17);                 // K split into parts of several K blocks
}

TEST_P(GemmTrans, AlphaBetaAndPaddedLeadingDimensions) {
  auto [ta, tb] = GetParam();
  run_and_check({ta, tb, 29, 45, 19, 1.0f, 1.0f}, 21);
  run_and_check({ta, tb, 29, 45, 19, -2.0f, 0.5f, 17}, 22);
  run_and_check({ta, tb, 33, 70, 400, 0.25f, -1.5f, 40}, 23);  // beta applied once with several K blocks
  run_and_check({ta, tb, 16, 16, 16, 3.0f, 0.0f, 64}, 24);
}

INSTANTIATE_TEST_SUITE_P(AllLayouts, GemmTrans,
                         ::testing::Values(std::pair{false, false}, std::pair{true, false}, std::pair{false, true},
                                           std::pair{true, true}),
                         [](const auto& info) {
                           return std::string(info.param.first ? "At" : "A") + (info.param.second ? "Bt" : "B");
                         });

TEST(Gemm, ZeroDepthOrZeroAlphaOnlyScalesC) {
  for (float beta : {0.0f, 1.0f, -3.0f}) {
    run_and_check({false, false, 20, 40, 0, 1.0f, beta}, 31);
    run_and_check({true, true, 20, 40, 25, 0.0f, beta}, 32);
  }
}

TEST(Gemm, MatrixVectorShapes) {
  for (auto [ta, tb] : {std::pair{false, false}, std::pair{true, true}}) {
    run_and_check({ta, tb, 1, 300, 50}, 41);
    run_and_check({ta, tb, 300, 1, 50, 2.0f, 0.5f}, 42);
    run_and_check({ta, tb, 1, 1, 77}, 43);
  }
}

TEST(Gemm, DoubleRunsTheSameContract) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  const int64_t m = 37, n = 29, k = 53;
  std::vector<double> a(static_cast<std::size_t>(k * m)), b(static_cast<std::size_t>(n * k)),
      c(static_cast<std::size_t>(m * n), std::numeric_limits<double>::quiet_NaN());
  for (auto& x : a) x = u(rng);
  for (auto& x : b) x = u(rng);
  gemm<double>(true, true, m, n, k, 2.0, a.data(), m, b.data(), k, 0.0, c.data(), n);
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      double s = 0;
      for (int64_t p = 0; p < k; ++p)
        s += a[static_cast<std::size_t>(p * m + i)] * b[static_cast<std::size_t>(j * k + p)];
      EXPECT_NEAR(c[static_cast<std::size_t>(i * n + j)], 2.0 * s, 1e-12) << i << "," << j;
    }
}

TEST(Gemm, OneAndTwoThreadsAreBitwiseIdentical) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs 2 processors to run 2 threads";
  // A row split, a column split, a row split with three K blocks, and a K split.
  const Case cases[] = {{false, false, 200, 150, 450},
                        {true, true, 40, 1000, 100},
                        {false, true, 150, 120, 800},
                        {true, false, 128, 96, 2048, 1.0f, 1.0f}};
  for (const Case& c : cases) {
    ASSERT_GE(strata::detail::gemm_tasks<float>(c.m, c.n, c.k), 2) << describe(c) << " is not split, so the test proves nothing";
    Problem p = make_problem(c, 51);
    Stored one = with_threads(1, [&] { return run(p); });
    Stored two = with_threads(2, [&] { return run(p); });
    check(p, two);
    EXPECT_TRUE(bitwise_equal(one, two)) << describe(c);
  }
}

#if defined(STRATA_GEMM_PACKED_F32)
// The packed kernel computes each element by the same instruction sequence
// wherever it falls: a block of C computed on its own equals those rows and
// columns of the whole product, bit for bit.
TEST(Gemm, PackedBlockOfCEqualsTheSameBlockOfTheWholeProduct) {
  const int64_t m = 150, n = 170, k = 450;
  std::mt19937 rng(61);
  Stored a = random_stored(m, k, 0, rng), b = random_stored(k, n, 0, rng);
  Stored whole(m, n, 0, 0.0f), part(m, n, 0, 0.0f);
  gemm<float>(false, false, m, n, k, 1.0f, a.v.data(), k, b.v.data(), n, 0.0f, whole.v.data(), n);
  const int64_t i0 = 23, j0 = 37, bm = 61, bn = 75;  // off every tile boundary
  gemm<float>(false, false, bm, bn, k, 1.0f, a.v.data() + i0 * k, k, b.v.data() + j0, n, 0.0f,
              part.v.data() + i0 * n + j0, n);
  int64_t differ = 0;
  for (int64_t i = i0; i < i0 + bm; ++i)
    for (int64_t j = j0; j < j0 + bn; ++j) differ += std::memcmp(&whole.at(i, j), &part.at(i, j), sizeof(float)) != 0;
  EXPECT_EQ(differ, 0);
}
#endif

namespace {

// Naive [.., n, k]·[.., k, m] of two contiguous 3-D tensors (batch may be 1
// and broadcast), in double.
std::vector<double> reference_bmm(const Tensor<float>& a, const Tensor<float>& b) {
  auto x = a.contiguous().to_vector(), y = b.contiguous().to_vector();
  int64_t ba = a.shape()[0], bb = b.shape()[0], batch = std::max(ba, bb);
  int64_t n = a.shape()[1], k = a.shape()[2], m = b.shape()[2];
  std::vector<double> out(static_cast<std::size_t>(batch * n * m));
  for (int64_t q = 0; q < batch; ++q)
    for (int64_t i = 0; i < n; ++i)
      for (int64_t j = 0; j < m; ++j) {
        double s = 0;
        for (int64_t p = 0; p < k; ++p)
          s += static_cast<double>(x[static_cast<std::size_t>(((ba == 1 ? 0 : q) * n + i) * k + p)]) *
               y[static_cast<std::size_t>(((bb == 1 ? 0 : q) * k + p) * m + j)];
        out[static_cast<std::size_t>((q * n + i) * m + j)] = s;
      }
  return out;
}

void expect_close(const Tensor<float>& got, const std::vector<double>& want, int64_t k, const std::string& what) {
  auto g = got.contiguous().to_vector();
  ASSERT_EQ(g.size(), want.size()) << what;
  // A loose bound (run_and_check applies the exact one): a wrong element is off by O(1).
  const double tol = 16.0 * static_cast<double>(k + 2) * FLT_EPSILON;
  int64_t bad = 0;
  for (std::size_t i = 0; i < g.size(); ++i) bad += !(std::fabs(g[i] - want[i]) <= tol * (1.0 + std::fabs(want[i])));
  EXPECT_EQ(bad, 0) << what;
}

}  // namespace

TEST(GemmThroughTensors, MatmulOnTransposedAndStridedViews) {
  strata::Generator g(7);
  const int64_t n = 67, k = 45, m = 53;
  auto a = strata::randn<float>({n, k}, g), b = strata::randn<float>({k, m}, g);
  auto want = reference_bmm(a.unsqueeze(0), b.unsqueeze(0));
  // Stored transposed: a.t().t() reads a through a column-major view.
  auto at = a.t().contiguous().t(), bt = b.t().contiguous().t();
  expect_close(strata::matmul(at, b), want, k, "A transposed");
  expect_close(strata::matmul(a, bt), want, k, "B transposed");
  expect_close(strata::matmul(at, bt), want, k, "both transposed");
  // Row stride larger than the width: a column window of a wider matrix.
  auto wide_a = strata::randn<float>({n, k + 9}, g), wide_b = strata::randn<float>({k, m + 12}, g);
  auto va = wide_a.narrow(1, 4, k), vb = wide_b.narrow(1, 7, m);
  expect_close(strata::matmul(va, vb), reference_bmm(va.unsqueeze(0), vb.unsqueeze(0)), k, "padded rows");
  // Column stride 2: not a GEMM layout, copied first.
  auto sa = wide_a.slice(1, 0, 2 * 22, 2);
  auto sb = strata::randn<float>({22, m}, g);
  expect_close(strata::matmul(sa, sb), reference_bmm(sa.unsqueeze(0), sb.unsqueeze(0)), 22, "column stride 2");
}

TEST(GemmThroughTensors, BmmOnPermutedAndBroadcastBatches) {
  strata::Generator g(8);
  const int64_t batch = 6, n = 40, k = 33, m = 50;
  // [n, B, k] permuted to [B, n, k]: rows of one matrix are B·k apart.
  auto a = strata::randn<float>({n, batch, k}, g).permute({1, 0, 2});
  auto b = strata::randn<float>({batch, m, k}, g).transpose(1, 2);  // [B, k, m] stored transposed
  auto want = reference_bmm(a, b);
  expect_close(strata::bmm(a, b), want, k, "bmm on views");
  // Broadcast batch: one left matrix against the whole batch.
  auto a1 = strata::randn<float>({1, n, k}, g);
  expect_close(strata::matmul(a1, b), reference_bmm(a1, b), k, "broadcast batch");
}

TEST(GemmThroughTensors, BatchedSmallProductsAreBitwiseIdenticalAcrossThreads) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs 2 processors to run 2 threads";
  strata::Generator g(9);
  // Each product is too small to split: the batch is spread over the threads.
  auto a = strata::randn<float>({16, 48, 40}, g), b = strata::randn<float>({16, 40, 56}, g);
  ASSERT_EQ(strata::detail::gemm_tasks<float>(48, 56, 40), 1);
  auto one = with_threads(1, [&] { return strata::bmm(a, b); });
  auto two = with_threads(2, [&] { return strata::bmm(a, b); });
  auto x = one.to_vector(), y = two.to_vector();
  EXPECT_EQ(std::memcmp(x.data(), y.data(), x.size() * sizeof(float)), 0);
  expect_close(two, reference_bmm(a, b), 40, "batched small products");
  // Large products in a short batch: each split over the threads instead.
  auto c = strata::randn<float>({3, 200, 150}, g), d = strata::randn<float>({3, 150, 180}, g);
  auto p1 = with_threads(1, [&] { return strata::bmm(c, d); });
  auto p2 = with_threads(2, [&] { return strata::bmm(c, d); });
  auto u = p1.to_vector(), v = p2.to_vector();
  EXPECT_EQ(std::memcmp(u.data(), v.data(), u.size() * sizeof(float)), 0);
  expect_close(p2, reference_bmm(c, d), 150, "batch of split products");
}
