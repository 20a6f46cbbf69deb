#pragma once
// Comparisons the attention tests share: flash against the reference within
// a float tolerance scaled to the values, and bitwise equality (thread-count
// independence).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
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

}  // namespace attention_test
