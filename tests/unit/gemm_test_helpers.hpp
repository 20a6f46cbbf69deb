#pragma once
// Shared by the GEMM tests (fp32 and bf16): stored matrices with padded
// leading dimensions (NaN in the input padding, so a read past the matrix
// shows; a sentinel in C's, which gemm must not write), the cases and their
// random inputs, and thread-count helpers.
#include <strata/strata.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace strata_test::gemm {

inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
inline constexpr float kSentinel = 12345.0f;  // C's padding, which gemm must not write

// A stored matrix: rows × cols values, row stride ld >= cols; the padding
// columns hold `pad` (NaN for inputs).
struct Stored {
  int64_t rows = 0, cols = 0, ld = 0;
  std::vector<float> v;
  Stored(int64_t r, int64_t c, int64_t extra, float pad) : rows(r), cols(c), ld(c + extra) {
    v.assign(static_cast<std::size_t>(std::max<int64_t>(r * ld, 1)), pad);
  }
  float& at(int64_t i, int64_t j) { return v[static_cast<std::size_t>(i * ld + j)]; }
  float at(int64_t i, int64_t j) const { return v[static_cast<std::size_t>(i * ld + j)]; }
};

inline Stored random_stored(int64_t rows, int64_t cols, int64_t extra, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Stored s(rows, cols, extra, kNaN);
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j) s.at(i, j) = u(rng);
  return s;
}

struct Case {
  bool ta, tb;
  int64_t m, n, k;
  float alpha = 1.0f, beta = 0.0f;
  int64_t extra = 3;  // leading dimension = width + extra
};

inline std::string describe(const Case& c) {
  std::string s = "ta=" + std::to_string(c.ta) + " tb=" + std::to_string(c.tb);
  s += " m=" + std::to_string(c.m) + " n=" + std::to_string(c.n) + " k=" + std::to_string(c.k);
  s += " alpha=" + std::to_string(c.alpha) + " beta=" + std::to_string(c.beta);
  return s;
}

// The inputs of a case: op(A), op(B) and the initial C (NaN where beta = 0,
// which must not read it; the sentinel in its padding).
struct Problem {
  Case c;
  Stored a, b, c0;
};

inline Problem make_problem(const Case& c, uint32_t seed) {
  std::mt19937 rng(seed);
  Stored a = c.ta ? random_stored(c.k, c.m, c.extra, rng) : random_stored(c.m, c.k, c.extra, rng);
  Stored b = c.tb ? random_stored(c.n, c.k, c.extra + 2, rng) : random_stored(c.k, c.n, c.extra + 2, rng);
  Stored c0(c.m, c.n, c.extra + 1, kSentinel);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  for (int64_t i = 0; i < c.m; ++i)
    for (int64_t j = 0; j < c.n; ++j) c0.at(i, j) = c.beta == 0.0f ? kNaN : u(rng);
  return {c, std::move(a), std::move(b), std::move(c0)};
}

inline bool bitwise_equal(const Stored& x, const Stored& y) {
  return x.v.size() == y.v.size() && std::memcmp(x.v.data(), y.v.data(), x.v.size() * sizeof(float)) == 0;
}

template <class F>
auto with_threads(int n, F f) {
  int old = strata::get_num_threads();
  strata::set_num_threads(n);
  auto r = f();
  strata::set_num_threads(old);
  return r;
}

// Every element of C through element(i, j), which returns what is wrong
// with C(i, j) or "" when it holds, and C's padding still the sentinel: one
// expectation that counts the failures and names the first.
template <class F>
void expect_elements(const Problem& p, const Stored& out, F element) {
  const Case& c = p.c;
  int64_t bad = 0;
  std::string first;
  for (int64_t i = 0; i < c.m; ++i) {
    for (int64_t j = 0; j < c.n; ++j)
      if (std::string what = element(i, j); !what.empty() && bad++ == 0)
        first = "C(" + std::to_string(i) + "," + std::to_string(j) + ") = " + std::to_string(out.at(i, j)) + ", " + what;
    for (int64_t j = c.n; j < out.ld; ++j)
      if (out.at(i, j) != kSentinel && bad++ == 0)
        first = "padding of C written at (" + std::to_string(i) + "," + std::to_string(j) + ")";
  }
  EXPECT_EQ(bad, 0) << describe(c) << ": " << first;
}

// Every m from 1 to 70 (all row-edge micro-tiles, 1..5 panels), each meeting
// every width of ns once and the depths of ks in turn: check(case, seed).
template <class F>
void sweep_small_shapes(bool ta, bool tb, std::span<const int64_t> ns, std::span<const int64_t> ks, F check) {
  uint32_t seed = 1;
  for (int64_t m = 1; m <= 70; ++m)
    for (std::size_t t = 0; t < ns.size(); ++t)
      check(Case{ta, tb, m, ns[(t + static_cast<std::size_t>(m)) % ns.size()],
                 ks[(t + 3 * static_cast<std::size_t>(m)) % ks.size()]},
            seed++);
}

}  // namespace strata_test::gemm
