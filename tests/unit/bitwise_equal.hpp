#pragma once
// Bitwise equality of two tensors' values (same count, same bytes): what
// determinism and bitwise-resume tests assert.
#include <cstring>
#include <strata/strata.hpp>
#include <vector>

namespace strata_test {

template <class T>
bool bitwise_equal(const strata::Tensor<T>& a, const strata::Tensor<T>& b) {
  const std::vector<T> x = a.to_vector(), y = b.to_vector();
  return x.size() == y.size() && std::memcmp(x.data(), y.data(), x.size() * sizeof(T)) == 0;
}

}  // namespace strata_test
