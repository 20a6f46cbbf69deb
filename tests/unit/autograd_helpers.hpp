#pragma once
// Test helpers shared by the autograd test files.
#include <strata/strata.hpp>

#include <string>

namespace strata_test {

// x³ as a custom autograd function; double_differentiable = false marks its
// backward as a raw kernel.
inline strata::Tensor<double> cube(const strata::Tensor<double>& x, bool double_differentiable = true) {
  return strata::autograd::custom_function<double>(
      "cube", {x}, [](const auto& in) { return in[0] * in[0] * in[0]; },
      [](const auto& in, const auto& /*out*/, const auto& g) {
        return strata::autograd::Grads<double>{g * in[0] * in[0] * 3.0};
      },
      {.double_differentiable = double_differentiable});
}

// The message of the strata::Error that f throws ("" if it throws none).
template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const strata::Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace strata_test
