#pragma once
// Comparisons the attention tests share: flash against the reference within
// a float tolerance scaled to the values, and bitwise equality (thread-count
// independence).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <strata/strata.hpp>
#include <string>
#include <vector>

#include "bitwise_equal.hpp"

namespace attention_test {

inline double max_abs_diff(const strata::Tensor<float>& a, const strata::Tensor<float>& b) {
  EXPECT_EQ(a.shape(), b.shape());
  std::vector<float> x = a.to_vector(), y = b.to_vector();
  double m = 0;
  for (std::size_t i = 0; i < std::min(x.size(), y.size()); ++i)
    m = std::max(m, std::abs(static_cast<double>(x[i]) - y[i]));
  return m;
}

inline double max_abs(const strata::Tensor<float>& a) {
  double m = 0;
  for (float x : a.to_vector()) m = std::max(m, std::abs(static_cast<double>(x)));
  return m;
}

// |a - b| <= 2e-5 + 2e-4·max|b| everywhere.
inline void expect_close(const strata::Tensor<float>& a, const strata::Tensor<float>& b, const std::string& what) {
  ASSERT_TRUE(a.defined()) << what;
  ASSERT_TRUE(b.defined()) << what;
  ASSERT_EQ(a.shape(), b.shape()) << what;
  double tol = 2e-5 + 2e-4 * max_abs(b);
  EXPECT_LE(max_abs_diff(a, b), tol) << what;
}

using strata_test::bitwise_equal;

// A prior for a tile product's column maxima, [c + 16]: -inf, or 2 (above
// some of the products' maxima, below others) in every third column, and a
// guard value past c, which the product must leave alone.
template <class T>
std::vector<T> column_maxima_prior(int64_t c) {
  std::vector<T> prior(static_cast<std::size_t>(c + 16));
  for (int64_t j = 0; j < c + 16; ++j)
    prior[static_cast<std::size_t>(j)] = j >= c ? T(12345) : j % 3 == 0 ? T(2) : -std::numeric_limits<T>::infinity();
  return prior;
}

// The entries of cmax [c + 16] a tile product with column maxima got wrong:
// columns j < c must hold max(prior[j], max_i C[i][j]) over the r rows of
// c_plain (the same product without maxima), the 16 past c their prior.
template <class T>
int64_t wrong_column_maxima(const std::vector<T>& c_plain, int64_t r, int64_t c, const std::vector<T>& prior,
                            const std::vector<T>& cmax) {
  int64_t wrong = 0;
  for (int64_t j = 0; j < c + 16; ++j) {
    T want = prior[static_cast<std::size_t>(j)];
    if (j < c)
      for (int64_t i = 0; i < r; ++i) want = std::max(want, c_plain[static_cast<std::size_t>(i * c + j)]);
    wrong += cmax[static_cast<std::size_t>(j)] != want;
  }
  return wrong;
}

}  // namespace attention_test
