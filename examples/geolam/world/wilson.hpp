#pragma once
// The Wilson score interval for a binomial proportion: with 20 trials, as in
// the paper's robot evaluation, the normal approximation would put 19/20 at
// [0.85, 1.05]; Wilson's interval stays inside [0,1] and keeps its coverage
// near the nominal level for small n and rates near 0 or 1.
#include <cmath>
#include <stdexcept>
#include <string>

namespace geolam {

struct Interval {
  double lo = 0.0, hi = 0.0;
};

// successes out of n trials; z = 1.96 gives the 95 % interval. n = 0 gives [0, 1].
inline Interval wilson_interval(long successes, long n, double z = 1.959963984540054) {
  if (n < 0 || successes < 0 || successes > n)
    throw std::runtime_error("wilson_interval: need 0 <= successes <= n, got " + std::to_string(successes) +
                             " of " + std::to_string(n));
  if (n == 0) return {0.0, 1.0};
  const double nn = static_cast<double>(n), p = static_cast<double>(successes) / nn, z2 = z * z;
  const double denom = 1.0 + z2 / nn;
  const double centre = (p + z2 / (2.0 * nn)) / denom;
  const double half = z * std::sqrt(p * (1.0 - p) / nn + z2 / (4.0 * nn * nn)) / denom;
  // Exact at the ends (the formula gives them only up to rounding).
  return {successes == 0 ? 0.0 : centre - half, successes == n ? 1.0 : centre + half};
}

}  // namespace geolam
