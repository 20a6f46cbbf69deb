#pragma once
// Scalar draws for scene generation on top of strata::Generator. Every draw
// claims its own counter, so a generated world is a pure function of the seed
// and of the order of draws, never of threads or timing.
#include <cmath>
#include <cstdint>
#include <strata/core/generator.hpp>

#include "scene.hpp"

namespace geolam {

class Sampler {
 public:
  explicit Sampler(strata::Generator& gen) : gen_(&gen) {}

  double uniform() { return gen_->uniform_at(gen_->reserve(1), 0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  double normal() { return gen_->normal_at(gen_->reserve(1), 0); }
  // Integer in [lo, hi] (inclusive).
  int integer(int lo, int hi) {
    int v = lo + static_cast<int>(std::floor(uniform() * (hi - lo + 1)));
    return v > hi ? hi : v;
  }
  bool bernoulli(double p) { return uniform() < p; }
  double sign() { return uniform() < 0.5 ? -1.0 : 1.0; }
  uint32_t bits() { return static_cast<uint32_t>(uniform() * 4294967296.0); }
  // Unit vector uniform on the sphere.
  Vec3 direction() {
    double z = uniform(-1.0, 1.0), a = uniform(0.0, 6.283185307179586), r = std::sqrt(1.0 - z * z);
    return {r * std::cos(a), r * std::sin(a), z};
  }

  strata::Generator& generator() { return *gen_; }

 private:
  strata::Generator* gen_;
};

// Rotation by `angle` radians about unit `axis` (right-handed).
inline Mat3 axis_angle_matrix(const Vec3& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
}
inline Mat3 rot_z(double angle) { return axis_angle_matrix(Vec3::UnitZ(), angle); }

// The rotation vector (axis · angle, angle in [0, π]) of a rotation matrix:
// the inverse of axis_angle_matrix, accurate near 0 and near π.
inline Vec3 rotation_vector(const Mat3& R) {
  const Vec3 v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));  // 2 sin θ · axis
  const double s = 0.5 * v.norm(), c = 0.5 * (R.trace() - 1.0);
  const double theta = std::atan2(s, c);
  if (s > 1e-6) return v * (theta / (2.0 * s));
  if (c > 0) return 0.5 * v;  // θ ≈ 0: sin θ ≈ θ
  // θ ≈ π: (R + I) / 2 ≈ a·aᵀ; its largest diagonal entry gives a well-conditioned column.
  const Mat3 B = 0.5 * (R + Mat3::Identity());
  int k = 0;
  for (int i = 1; i < 3; ++i)
    if (B(i, i) > B(k, k)) k = i;
  Vec3 a = B.col(k) / std::sqrt(std::max(B(k, k), 1e-300));
  if (a.dot(v) < 0) a = -a;
  return a.normalized() * theta;
}

// Linear RGB of an HSV colour (h in [0,1), s, v in [0,1]), then decoded from
// display gamma 2 so that the rendered (sqrt-encoded) image shows `v`.
inline Vec3 hsv_color(double h, double s, double v) {
  h = (h - std::floor(h)) * 6.0;
  int i = static_cast<int>(h) % 6;
  double f = h - std::floor(h);
  double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  Vec3 c;
  switch (i) {
    case 0: c = {v, t, p}; break;
    case 1: c = {q, v, p}; break;
    case 2: c = {p, v, t}; break;
    case 3: c = {p, q, v}; break;
    case 4: c = {t, p, v}; break;
    default: c = {v, p, q}; break;
  }
  return c.cwiseProduct(c);
}

}  // namespace geolam
