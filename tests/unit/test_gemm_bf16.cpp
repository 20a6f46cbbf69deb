// The bf16 GEMM (ops/gemm.hpp, gemm_bf16): operands rounded to bfloat16,
// products summed in fp32. Checked against double references of two kinds:
//   - the same sum of the bf16-rounded operands: within the bound of an fp32
//     sum of k exact products, 2·(k + 2)·eps·Σ|a'·b'| (as the fp32 GEMM's
//     test; a misplaced pair or a lost k step is off by about |a·b|);
//   - the exact product of the unrounded operands: RNE rounding to bf16 errs
//     by at most u = 2^-8 relative, so |a'b' − ab| <= (2u + u²)|ab| and
//     |C − A·B| <= (2^-7 + 2^-16)·Σ|a·b| plus the bound above.
// Ties round to even (checked bit for bit against integer rounding), float
// and bfloat16 operands give the same bits, and 1 and 2 threads agree.
// The portable build runs the rounding fallback through the same tests.
#include <gtest/gtest.h>
#include <omp.h>

#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "gemm_test_helpers.hpp"

namespace gemm_bf16_test {

using strata::bfloat16;
using strata::detail::gemm_bf16;
using strata_test::gemm::Case;
using strata_test::gemm::describe;
using strata_test::gemm::make_problem;
using strata_test::gemm::Problem;
using strata_test::gemm::Stored;
using strata_test::gemm::with_threads;

// Round to nearest bfloat16, ties to even, on the bits (finite inputs):
// independent of Eigen's conversion and of the hardware's.
float bf16_round(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  u = (u + 0x7FFFu + ((u >> 16) & 1u)) & 0xFFFF0000u;
  float r;
  std::memcpy(&r, &u, 4);
  return r;
}

// A stored matrix's values as bfloat16, padding included (NaN stays NaN).
std::vector<bfloat16> as_bf16(const Stored& s) {
  std::vector<bfloat16> out(s.v.size());
  for (std::size_t i = 0; i < s.v.size(); ++i) out[i] = bfloat16(s.v[i]);
  return out;
}

template <class TA = float, class TB = float>
Stored run(const Problem& p, const TA* a, const TB* b) {
  Stored out = p.c0;
  const Case& c = p.c;
  gemm_bf16(c.ta, c.tb, c.m, c.n, c.k, c.alpha, a, p.a.ld, b, p.b.ld, c.beta, out.v.data(), out.ld);
  return out;
}
Stored run(const Problem& p) { return run(p, p.a.v.data(), p.b.v.data()); }

void check(const Problem& p, const Stored& out) {
  const Case& c = p.c;
  strata_test::gemm::expect_elements(p, out, [&](int64_t i, int64_t j) -> std::string {
    double rounded = 0, rounded_mag = 0, exact = 0, exact_mag = 0;
    for (int64_t q = 0; q < c.k; ++q) {
      const float x = c.ta ? p.a.at(q, i) : p.a.at(i, q);
      const float y = c.tb ? p.b.at(j, q) : p.b.at(q, j);
      const double xr = bf16_round(x), yr = bf16_round(y);
      rounded += xr * yr;
      rounded_mag += std::fabs(xr * yr);
      exact += static_cast<double>(x) * y;
      exact_mag += std::fabs(static_cast<double>(x) * y);
    }
    const double old = c.beta == 0.0f ? 0.0 : static_cast<double>(p.c0.at(i, j));
    const double sum_tol = 2.0 * (static_cast<double>(c.k) + 2.0) * FLT_EPSILON *
                           (std::fabs(c.alpha) * rounded_mag + std::fabs(c.beta * old));
    const double got = out.at(i, j);
    const double want = c.alpha * rounded + c.beta * old;
    if (!(std::fabs(got - want) <= sum_tol + 1e-30))
      return "the rounded operands' product " + std::to_string(want) + " +- " + std::to_string(sum_tol);
    const double want_exact = c.alpha * exact + c.beta * old;
    const double tol = (std::ldexp(1.0, -7) + std::ldexp(1.0, -16)) * std::fabs(c.alpha) * exact_mag + sum_tol;
    if (!(std::fabs(got - want_exact) <= tol + 1e-30))
      return "the exact product " + std::to_string(want_exact) + " +- " + std::to_string(tol);
    return "";
  });
}

void run_and_check(const Case& c, uint32_t seed) {
  Problem p = make_problem(c, seed);
  check(p, run(p));
}

class GemmBf16Trans : public ::testing::TestWithParam<std::pair<bool, bool>> {};

// Every m from 1 to 70 against widths around one and two vectors and depths
// around one pair-step and one 32-element packing step (odd ones end in a
// half-filled pair).
TEST_P(GemmBf16Trans, SmallShapesAroundTheMicroTile) {
  auto [ta, tb] = GetParam();
  const int64_t ns[] = {1, 2, 7, 15, 16, 17, 31, 32, 33, 48, 63, 64, 65, 70};
  const int64_t ks[] = {0, 1, 2, 3, 5, 16, 31, 32, 33, 34};
  strata_test::gemm::sweep_small_shapes(ta, tb, ns, ks, run_and_check);
}

// Several K blocks (768 elements each, odd and even remainders), several
// column blocks in one task, row and column splits, the split along K.
TEST_P(GemmBf16Trans, LargerShapesWithEdges) {
  auto [ta, tb] = GetParam();
  run_and_check({ta, tb, 101, 131, 70}, 11);
  run_and_check({ta, tb, 57, 97, 767}, 12);
  run_and_check({ta, tb, 43, 65, 769}, 13);    // a second K block of one element
  run_and_check({ta, tb, 30, 40, 1537}, 14);   // three K blocks, the last odd
  run_and_check({ta, tb, 45, 600, 120}, 15);   // column split
  run_and_check({ta, tb, 30, 1100, 24}, 16);   // one task, three column blocks
  run_and_check({ta, tb, 600, 37, 41}, 17);    // row split
  run_and_check({ta, tb, 40, 30, 2101, 0.5f, -1.0f, 5}, 18);  // deep and narrow: split along K
}

TEST_P(GemmBf16Trans, AlphaBetaAndPaddedLeadingDimensions) {
  auto [ta, tb] = GetParam();
  run_and_check({ta, tb, 29, 45, 19, 1.0f, 1.0f}, 21);
  run_and_check({ta, tb, 29, 45, 19, -2.0f, 0.5f, 17}, 22);
  run_and_check({ta, tb, 33, 70, 900, 0.25f, -1.5f, 40}, 23);  // beta applied once with two K blocks
  run_and_check({ta, tb, 16, 16, 16, 3.0f, 0.0f, 64}, 24);
}

// float operands are rounded while packing; bfloat16 ones are packed as
// they are. The same values either way give the same bits, in every mix.
TEST_P(GemmBf16Trans, FloatAndBfloat16OperandsGiveTheSameBits) {
  auto [ta, tb] = GetParam();
  for (const Case& c : {Case{ta, tb, 37, 70, 45}, Case{ta, tb, 15, 33, 801}, Case{ta, tb, 40, 30, 2101}}) {
    Problem p = make_problem(c, 31);
    const std::vector<bfloat16> a16 = as_bf16(p.a), b16 = as_bf16(p.b);
    const Stored ff = run(p);
    EXPECT_TRUE(strata_test::gemm::bitwise_equal(ff, run(p, a16.data(), b16.data()))) << describe(c);
    EXPECT_TRUE(strata_test::gemm::bitwise_equal(ff, run(p, a16.data(), p.b.v.data()))) << describe(c);
    EXPECT_TRUE(strata_test::gemm::bitwise_equal(ff, run(p, p.a.v.data(), b16.data()))) << describe(c);
  }
}

// Ties (exactly halfway between two bfloat16) round to the even neighbour:
// op(A) of ties times the identity is the rounded op(A), bit for bit, and
// likewise for op(B).
TEST_P(GemmBf16Trans, TiesRoundToEven) {
  auto [ta, tb] = GetParam();
  const int64_t m = 20, n = 36;
  // An m×n matrix of ties, stored transposed if `trans`: (1 + (2t + 1)·2^-8)·2^e,
  // odd multiples of half a bf16 step.
  auto ties = [&](bool trans) {
    Stored s(trans ? n : m, trans ? m : n, 3, strata_test::gemm::kNaN);
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < n; ++j) {
        const int t = static_cast<int>((i * 7 + j) % 64);
        const float sign = (i + j) % 3 == 0 ? -1.0f : 1.0f;
        (trans ? s.at(j, i) : s.at(i, j)) =
            sign * std::ldexp(1.0f + static_cast<float>(2 * t + 1) * std::ldexp(1.0f, -8),
                              static_cast<int>((i + 2 * j) % 9) - 4);
      }
    return s;
  };
  auto identity = [](int64_t size) {
    Stored s(size, size, 2, strata_test::gemm::kNaN);
    for (int64_t i = 0; i < size; ++i)
      for (int64_t j = 0; j < size; ++j) s.at(i, j) = i == j ? 1.0f : 0.0f;
    return s;
  };
  const Stored a = ties(ta), b = ties(tb), eye_n = identity(n), eye_m = identity(m);
  Stored c(m, n, 1, 0.0f), d(m, n, 1, 0.0f);
  gemm_bf16(ta, false, m, n, n, 1.0f, a.v.data(), a.ld, eye_n.v.data(), eye_n.ld, 0.0f, c.v.data(), c.ld);  // op(A)·I
  gemm_bf16(false, tb, m, n, m, 1.0f, eye_m.v.data(), eye_m.ld, b.v.data(), b.ld, 0.0f, d.v.data(), d.ld);  // I·op(B)
  int64_t bad = 0, unrounded = 0;
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const float x = ta ? a.at(j, i) : a.at(i, j), y = tb ? b.at(j, i) : b.at(i, j);
      unrounded += bf16_round(x) == x;
      bad += c.at(i, j) != bf16_round(x);
      bad += d.at(i, j) != bf16_round(y);
    }
  EXPECT_EQ(unrounded, 0) << "every input is a tie";
  EXPECT_EQ(bad, 0);
}

INSTANTIATE_TEST_SUITE_P(AllLayouts, GemmBf16Trans,
                         ::testing::Values(std::pair{false, false}, std::pair{true, false}, std::pair{false, true},
                                           std::pair{true, true}),
                         [](const auto& info) {
                           return std::string(info.param.first ? "At" : "A") + (info.param.second ? "Bt" : "B");
                         });

TEST(GemmBf16, ZeroDepthOrZeroAlphaOnlyScalesC) {
  for (float beta : {0.0f, 1.0f, -3.0f}) {
    run_and_check({false, false, 20, 40, 0, 1.0f, beta}, 41);
    run_and_check({true, true, 20, 40, 25, 0.0f, beta}, 42);
  }
}

TEST(GemmBf16, OneAndTwoThreadsAreBitwiseIdentical) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs 2 processors to run 2 threads";
  for (const Case& c : {Case{false, false, 400, 300, 500}, Case{true, false, 40, 30, 2101},
                        Case{false, true, 1100, 64, 64}, Case{true, true, 45, 600, 801}}) {
    Problem p = make_problem(c, 51);
    const Stored one = with_threads(1, [&] { return run(p); });
    const Stored two = with_threads(2, [&] { return run(p); });
    EXPECT_TRUE(strata_test::gemm::bitwise_equal(one, two)) << describe(c);
  }
}

}  // namespace gemm_bf16_test
