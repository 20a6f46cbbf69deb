#pragma once
// The checks the guide's example programs share: each program records a
// failed check by name and exits non-zero at the end if any failed, so a
// page whose example no longer does what it says fails ctest.
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <strata/strata.hpp>

namespace guide {

inline int failures = 0;

// Records `what` as failed unless ok.
inline void expect(bool ok, const char* what) {
  if (!ok) {
    std::printf("FAILED: %s\n", what);
    ++failures;
  }
}

// True if f throws an E.
template <class E = strata::Error, class F>
bool throws(F f) {
  try {
    f();
  } catch (const E&) {
    return true;
  }
  return false;
}

// The message of the E that f throws, or "" when it throws none.
template <class E = strata::Error, class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  }
  return "";
}

// Same shape and every element within tol (float kernels that differ in
// summation order only).
inline bool close(const strata::Tensor<float>& a, const strata::Tensor<float>& b, float tol = 1e-5f) {
  if (!(a.shape() == b.shape())) return false;
  const std::vector<float> x = a.to_vector(), y = b.to_vector();
  for (std::size_t i = 0; i < x.size(); ++i)
    if (std::fabs(x[i] - y[i]) > tol) return false;
  return true;
}

}  // namespace guide
