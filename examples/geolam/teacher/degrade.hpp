#pragma once
// Turns one clip of exact teacher outputs into what a learned teacher would
// say (the error model is documented field by field in teacher_config.hpp).
// Every random number is a pure function of (key, query, endpoint, slot),
// where the caller derives the key from (seed, episode, t, k): a clip's
// degradation depends neither on the batch it is in nor on the thread count.
// Queries that hit nothing stay exactly zero with visibility and confidence 0.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <strata/core/generator.hpp>

#include "geolam/teacher/teacher_config.hpp"
#include "geolam/teacher/teacher_file.hpp"

namespace geolam {

// One clip's rows of a TeacherOutputs (contiguous, Q = grid_h·grid_w), exact on entry.
struct ClipTracks {
  int64_t grid_h = 0, grid_w = 0;
  float* points = nullptr;      // [Q, 2, 3] reference camera frame
  float* normals = nullptr;     // [Q, 2, 3]
  float* uv = nullptr;          // [Q, 2, 2]
  float* visibility = nullptr;  // [Q, 2]
  float* confidence = nullptr;  // [Q, 2]
  const float* depth = nullptr; // [Q] camera-t depth of each query's source point, 0 = miss
};

// Philox key of a clip: every input changes every bit (splitmix64 finalizer per step).
inline uint64_t clip_noise_key(uint64_t config_seed, uint64_t seed, int64_t episode, int64_t t, int64_t k) {
  auto mix = [](uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
  };
  uint64_t h = mix(config_seed);
  for (uint64_t v : {seed, static_cast<uint64_t>(episode), static_cast<uint64_t>(t), static_cast<uint64_t>(k)})
    h = mix(h ^ v);
  return h;
}

// [Q] 1 where a depth edge lies within `radius` grid cells of the query
// (relative jump above `threshold`, or a neighbour that hits nothing), else 0.
// Misses themselves are never edges: they have no prediction to doubt.
inline std::vector<uint8_t> depth_edges(const float* depth, int64_t grid_h, int64_t grid_w, int64_t radius,
                                        double threshold) {
  std::vector<uint8_t> edge(static_cast<std::size_t>(grid_h * grid_w), 0);
  for (int64_t r = 0; r < grid_h; ++r)
    for (int64_t c = 0; c < grid_w; ++c) {
      const double z = depth[r * grid_w + c];
      if (!(z > 0)) continue;
      bool found = false;
      for (int64_t dr = -radius; dr <= radius && !found; ++dr)
        for (int64_t dc = -radius; dc <= radius && !found; ++dc) {
          int64_t rr = r + dr, cc = c + dc;
          if (rr < 0 || rr >= grid_h || cc < 0 || cc >= grid_w) continue;
          const double zn = depth[rr * grid_w + cc];
          found = !(zn > 0) || std::abs(zn - z) > threshold * std::min(zn, z);
        }
      edge[static_cast<std::size_t>(r * grid_w + c)] = found ? 1 : 0;
    }
  return edge;
}

namespace teacher_detail {

// Random slots of one (query, endpoint); each is one Philox draw (one
// uniform_at), and a "pair" slot yields two normals (see normal_pair).
enum Slot : uint64_t {
  kPointXY = 0,        // pair: 3D noise x, y
  kPointZVis = 1,      // pair: 3D noise z, visibility noise
  kUvNoise = 2,        // pair: 2D noise u, v
  kNormalXY = 3,       // pair: normal perturbation x, y
  kNormalZ = 4,        // pair: normal perturbation z (second value unused)
  kFlipOutlier = 5,    // two uniforms: visibility flip, outlier
  kOutlierShape = 6,   // two uniforms: outlier length, 2D direction
  kOutlierXY = 7,      // pair: outlier direction x, y
  kOutlierZ = 8,       // pair: outlier direction z
  kSlots = 16
};

// Two independent uniforms in [0, 1) from one 53-bit uniform (its top 26 and
// low 27 bits): plenty of resolution for a probability test.
inline void uniform_pair(const strata::Generator& gen, uint64_t base, uint64_t slot, double* a, double* b) {
  const auto bits = static_cast<uint64_t>(gen.uniform_at(base, slot) * 0x1.0p53);
  *a = static_cast<double>(bits >> 27) * 0x1.0p-26;
  *b = static_cast<double>(bits & ((uint64_t{1} << 27) - 1)) * 0x1.0p-27;
}

// Two independent standard normals from one 53-bit uniform (Box-Muller on its
// top 26 and low 27 bits): half the Philox draws and logarithms of one
// normal_at per value, which is most of the error model's cost. The tails stop
// at 6.1 sigma, irrelevant for noise.
inline void normal_pair(const strata::Generator& gen, uint64_t base, uint64_t slot, double* a, double* b) {
  const auto bits = static_cast<uint64_t>(gen.uniform_at(base, slot) * 0x1.0p53);
  const double u1 = (static_cast<double>(bits >> 27) + 0.5) * 0x1.0p-26;  // (0, 1): the log is finite
  const double u2 = static_cast<double>(bits & ((uint64_t{1} << 27) - 1)) * 0x1.0p-27;
  // Single precision is plenty for noise and halves the cost of log and sincos.
  const float r = std::sqrt(-2.0f * std::log(static_cast<float>(u1)));
  const float angle = 6.2831853f * static_cast<float>(u2);
  *a = r * std::cos(angle);
  *b = r * std::sin(angle);
}

}  // namespace teacher_detail

// Degrades `c` in place. Does nothing for an exact config.
inline void degrade(const ClipTracks& c, const TeacherConfig& cfg, uint64_t key) {
  using namespace teacher_detail;
  if (cfg.is_exact()) return;
  const int64_t Q = c.grid_h * c.grid_w;
  const std::vector<uint8_t> edge = depth_edges(c.depth, c.grid_h, c.grid_w, cfg.edge_radius, cfg.edge_threshold);
  const strata::Generator gen(key);
  for (int64_t q = 0; q < Q; ++q) {
    if (!(c.depth[q] > 0)) continue;  // a miss: defined zeros, nothing to degrade
    for (int64_t e = 0; e < 2; ++e) {
      const int64_t i = q * 2 + e;
      const uint64_t base = static_cast<uint64_t>(i) * kSlots;
      float* p = c.points + 3 * i;
      float* n = c.normals + 3 * i;
      float* uv = c.uv + 2 * i;
      const double rho = std::sqrt(double(p[0]) * p[0] + double(p[1]) * p[1] + double(p[2]) * p[2]);
      const bool visible = c.visibility[i] > 0.5f;

      double conf = std::exp(-cfg.confidence_decay * rho);
      if (edge[static_cast<std::size_t>(q)]) conf *= cfg.edge_confidence;
      if (!visible) conf *= cfg.occluded_confidence;
      c.confidence[i] = static_cast<float>(std::clamp(conf, 0.0, 1.0));

      // Draws are skipped when their term is off; every slot has its own
      // counter, so skipping one never shifts another.
      double g[4] = {0, 0, 0, 0};  // point x, y, z and visibility noise
      if (cfg.point_noise > 0) normal_pair(gen, base, kPointXY, &g[0], &g[1]);
      if (cfg.point_noise > 0 || cfg.visibility_noise > 0) normal_pair(gen, base, kPointZVis, &g[2], &g[3]);

      // The source endpoint is visible by construction; only t+k can be called wrong.
      double flip_draw = 1, outlier_draw = 1;
      if (cfg.visibility_flip > 0 || cfg.outlier_fraction > 0)
        uniform_pair(gen, base, kFlipOutlier, &flip_draw, &outlier_draw);
      bool says_visible = visible;
      if (e == 1 && flip_draw < cfg.visibility_flip) says_visible = !says_visible;
      const double soft = std::abs(g[3]) * cfg.visibility_noise;
      c.visibility[i] = static_cast<float>(std::clamp(says_visible ? 1.0 - soft : soft, 0.0, 1.0));

      const double sigma = cfg.point_noise * rho;
      for (int a = 0; a < 3; ++a) p[a] = static_cast<float>(p[a] + sigma * g[a]);
      if (cfg.uv_noise > 0) {
        double du, dv;
        normal_pair(gen, base, kUvNoise, &du, &dv);
        uv[0] = static_cast<float>(uv[0] + cfg.uv_noise * du);
        uv[1] = static_cast<float>(uv[1] + cfg.uv_noise * dv);
      }

      if (cfg.normal_noise > 0) {
        double m[3], unused;
        normal_pair(gen, base, kNormalXY, &m[0], &m[1]);
        normal_pair(gen, base, kNormalZ, &m[2], &unused);
        double len = 0;
        for (int a = 0; a < 3; ++a) {
          m[a] = n[a] + cfg.normal_noise * m[a];
          len += m[a] * m[a];
        }
        len = std::sqrt(len);
        if (len > 1e-6)  // a perturbation that cancels the normal (absurd noise) keeps the exact one
          for (int a = 0; a < 3; ++a) n[a] = static_cast<float>(m[a] / len);
      }

      if (outlier_draw < cfg.outlier_fraction) {
        // A wrong track, far beyond the noise: random direction, length in [0.5, 1]·scale.
        double length_draw, angle_draw;
        uniform_pair(gen, base, kOutlierShape, &length_draw, &angle_draw);
        const double length = (0.5 + 0.5 * length_draw) * cfg.outlier_scale;
        double d[3], unused;
        normal_pair(gen, base, kOutlierXY, &d[0], &d[1]);
        normal_pair(gen, base, kOutlierZ, &d[2], &unused);
        const double dl = std::max(std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), 1e-12);
        for (int a = 0; a < 3; ++a) p[a] = static_cast<float>(p[a] + length * rho * d[a] / dl);
        const double angle = 6.283185307179586 * angle_draw;
        uv[0] = static_cast<float>(uv[0] + length * std::cos(angle));
        uv[1] = static_cast<float>(uv[1] + length * std::sin(angle));
      }
      for (int a = 0; a < 2; ++a) uv[a] = std::clamp(uv[a], float(-kUvMargin), float(1.0 + kUvMargin));
    }
  }
}

}  // namespace geolam
