#pragma once
// ‖got − want‖ / ‖want‖ (Frobenius, in double): how far a reduced-precision
// result is from its reference, for the tests whose bounds are on norms.
#include <cmath>
#include <cstddef>
#include <vector>

#include <strata/strata.hpp>

namespace strata_test {

inline double relative_error(const strata::Tensor<float>& got, const strata::Tensor<float>& want) {
  const std::vector<float> g = got.to_vector(), w = want.to_vector();
  double num = 0, den = 0;
  for (std::size_t i = 0; i < g.size(); ++i) {
    num += (static_cast<double>(g[i]) - w[i]) * (static_cast<double>(g[i]) - w[i]);
    den += static_cast<double>(w[i]) * w[i];
  }
  return std::sqrt(num / den);
}

}  // namespace strata_test
