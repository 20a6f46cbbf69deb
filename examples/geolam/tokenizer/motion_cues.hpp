#pragma once
// Per-query motion cues of one clip (paper, "4D Geometric Teacher"): the
// reliability ω_i, the residual image-plane motion r_i, the descriptor
// φ_i = [δ3d; δ2d; δn; δm] and the pooling weight a_i = ω_i·g(|r_i|).
//
// The choices the paper leaves open, as implemented here:
// - ω_i from visibility and confidence at both endpoints (TokenizerConfig::reliability).
// - Only reliable queries (ω_i > 0) count: they alone define the median
//   image motion and the scene scale, and an unreliable query's row of the
//   pooling input is exactly zero (its φ is never computed), so whatever an
//   invisible or unconfident query says changes no token, bit for bit.
// - r_i = (uv_i^{t+k} - uv_i^t) - median over reliable queries, per
//   component (the exact median; the mean of the two middle values for an
//   even count). The median is the dominant image motion, i.e. the camera's
//   for a scene that is mostly static, so r_i is motion relative to it.
// - scene scale s = median depth (z in the reference camera, frame t) of the
//   reliable points at t, at least min_scale. Median depth rather than the
//   spread around a centroid: robust to a teacher's outliers and a far
//   background, meaningful for a flat table seen from above (whose spread
//   along the view is ~0), and taken at t only, so motion cannot change it.
// - δ3d = tanh((p^{t+k} - p^t) / (alpha·s)), per component, both points in
//   the reference camera frame: camera motion alone gives zero.
// - δ2d = tanh(r_i / beta) per component; δm = tanh(|r_i| / beta).
// - δn = |n̂^t - n̂^{t+k}|² / 4 = (1 - n̂^t·n̂^{t+k}) / 2 ∈ [0, 1], n̂ = n/|n|
//   (0 unchanged, 1 flipped). Computed as the squared distance, which is
//   exactly 0 for equal normals and does not cancel for small angles.
// - g(x) = epsilon + (1 - epsilon)·(1 - exp(-x / gamma)).
// Arithmetic is in double; inputs are the teacher's float32 values.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "geolam/tokenizer/tokenizer_config.hpp"

namespace geolam {

// Channels of a token: δ3d (x, y, z), δ2d (u, v), δn, δm.
inline constexpr int64_t kTokenChannels = 7;
inline constexpr const char* kTokenChannelNames[kTokenChannels] = {"d3d_x", "d3d_y", "d3d_z", "d2d_u",
                                                                  "d2d_v", "dn",    "dm"};
// Columns of the pooling input per query: a·φ (7 channels), then a.
inline constexpr int64_t kPoolColumns = kTokenChannels + 1;

// One clip's teacher rows (contiguous; Q queries, endpoint e = 0 for t, 1 for t+k).
struct ClipInput {
  int64_t queries = 0;
  const float* points = nullptr;      // [Q, 2, 3]
  const float* normals = nullptr;     // [Q, 2, 3]
  const float* uv = nullptr;          // [Q, 2, 2]
  const float* visibility = nullptr;  // [Q, 2]
  const float* confidence = nullptr;  // [Q, 2]
};

// What a clip's cues say as a whole.
struct ClipSummary {
  double mean_reliability = 0;   // mean ω over all Q queries
  int64_t reliable_queries = 0;  // queries with ω > 0
  double scale = 0;              // scene scale s (metres); min_scale when no query is reliable
  double median_motion[2] = {0, 0};  // median image displacement (u, v) of the reliable queries
};

namespace tokenizer_detail {

inline double reliability(const float* v, const float* c, ReliabilityRule rule) {
  if (rule == ReliabilityRule::min) return std::min({double(v[0]), double(c[0]), double(v[1]), double(c[1])});
  return double(v[0]) * c[0] * v[1] * c[1];
}

// The exact median of xs (reordered in place); 0 for none.
inline double median(std::vector<double>& xs) {
  if (xs.empty()) return 0.0;
  const auto n = xs.size(), mid = n / 2;
  std::nth_element(xs.begin(), xs.begin() + static_cast<std::ptrdiff_t>(mid), xs.end());
  const double upper = xs[mid];
  if (n % 2 == 1) return upper;
  const double lower = *std::max_element(xs.begin(), xs.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

// tanh(x) as 1 - 2/(e^{2x} + 1): one exp, about twice as fast as std::tanh
// (which is most of the tokenizer's time), within ~1e-16 of it in absolute
// terms (tokens are stored as float), exactly 0 at 0 and ±1 in the limits.
inline double fast_tanh(double x) { return 1.0 - 2.0 / (std::exp(2.0 * x) + 1.0); }

// Unit vector of n (float inputs); zero when n is zero.
inline void unit(const float* n, double* out) {
  const double x = n[0], y = n[1], z = n[2], len = std::sqrt(x * x + y * y + z * z);
  const double s = len > 0 ? 1.0 / len : 0.0;
  out[0] = x * s;
  out[1] = y * s;
  out[2] = z * s;
}

}  // namespace tokenizer_detail

// The weight g of a residual motion magnitude x >= 0 (bounded in [epsilon, 1), increasing).
inline double motion_weight(double x, const TokenizerConfig& cfg) {
  return cfg.epsilon + (1.0 - cfg.epsilon) * (1.0 - std::exp(-x / cfg.gamma));
}

// Fills `out` [Q, kPoolColumns] (row q: a_q·φ_q, then a_q; exactly zero for
// unreliable queries) and returns the clip's summary.
inline ClipSummary clip_cues(const ClipInput& in, const TokenizerConfig& cfg, double* out) {
  using namespace tokenizer_detail;
  const int64_t Q = in.queries;
  ClipSummary s;
  std::vector<double> w(static_cast<std::size_t>(Q));
  std::vector<double> du, dv, depth;
  du.reserve(static_cast<std::size_t>(Q));
  dv.reserve(static_cast<std::size_t>(Q));
  depth.reserve(static_cast<std::size_t>(Q));
  double wsum = 0;
  for (int64_t q = 0; q < Q; ++q) {
    const double wq = reliability(in.visibility + 2 * q, in.confidence + 2 * q, cfg.reliability);
    w[static_cast<std::size_t>(q)] = wq;
    wsum += wq;
    if (!(wq > 0)) continue;
    const float* uv = in.uv + 4 * q;
    du.push_back(double(uv[2]) - double(uv[0]));
    dv.push_back(double(uv[3]) - double(uv[1]));
    depth.push_back(double(in.points[6 * q + 2]));
  }
  s.mean_reliability = Q > 0 ? wsum / static_cast<double>(Q) : 0.0;
  s.reliable_queries = static_cast<int64_t>(du.size());
  s.median_motion[0] = median(du);
  s.median_motion[1] = median(dv);
  s.scale = std::max(median(depth), cfg.min_scale);

  const double inv3d = 1.0 / (cfg.alpha * s.scale), inv2d = 1.0 / cfg.beta;
  for (int64_t q = 0; q < Q; ++q) {
    double* row = out + q * kPoolColumns;
    const double wq = w[static_cast<std::size_t>(q)];
    if (!(wq > 0)) {
      std::fill(row, row + kPoolColumns, 0.0);
      continue;
    }
    const float* p = in.points + 6 * q;
    const float* uv = in.uv + 4 * q;
    const double ru = (double(uv[2]) - double(uv[0])) - s.median_motion[0];
    const double rv = (double(uv[3]) - double(uv[1])) - s.median_motion[1];
    const double rnorm = std::sqrt(ru * ru + rv * rv);
    double n0[3], n1[3];
    unit(in.normals + 6 * q, n0);
    unit(in.normals + 6 * q + 3, n1);
    const double ex = n0[0] - n1[0], ey = n0[1] - n1[1], ez = n0[2] - n1[2];
    const double phi[kTokenChannels] = {fast_tanh((double(p[3]) - double(p[0])) * inv3d),
                                        fast_tanh((double(p[4]) - double(p[1])) * inv3d),
                                        fast_tanh((double(p[5]) - double(p[2])) * inv3d),
                                        fast_tanh(ru * inv2d),
                                        fast_tanh(rv * inv2d),
                                        std::clamp((ex * ex + ey * ey + ez * ez) / 4.0, 0.0, 1.0),
                                        fast_tanh(rnorm * inv2d)};
    const double a = wq * motion_weight(rnorm, cfg);
    for (int64_t c = 0; c < kTokenChannels; ++c) row[c] = a * phi[c];
    row[kTokenChannels] = a;
  }
  return s;
}

}  // namespace geolam
