#pragma once
// Procedural surface colour. Patterns are evaluated in body coordinates so a
// texture moves rigidly with its body: a tracked surface point keeps its
// colour, which is what makes the synthetic teacher's tracks consistent with
// the pixels. Everything is a pure function of (material, point): no tables,
// no state, the same colour on every thread.
#include <cmath>
#include <cstdint>

#include "scene.hpp"

namespace geolam {

namespace texture_detail {

// Integer lattice hash (a murmur3-style finalizer over the mixed coordinates).
inline uint32_t lattice_hash(int64_t x, int64_t y, int64_t z, uint32_t seed) {
  uint32_t h = seed * 0x9E3779B9u;
  h ^= static_cast<uint32_t>(x) * 0x85EBCA6Bu;
  h = (h << 13) | (h >> 19);
  h ^= static_cast<uint32_t>(y) * 0xC2B2AE35u;
  h = (h << 17) | (h >> 15);
  h ^= static_cast<uint32_t>(z) * 0x27D4EB2Fu;
  h ^= h >> 16;
  h *= 0x85EBCA6Bu;
  h ^= h >> 13;
  h *= 0xC2B2AE35u;
  h ^= h >> 16;
  return h;
}

inline double lattice_value(int64_t x, int64_t y, int64_t z, uint32_t seed) {
  return static_cast<double>(lattice_hash(x, y, z, seed)) * (1.0 / 4294967296.0);
}

inline double smooth(double f) { return f * f * (3.0 - 2.0 * f); }

// Value noise in [0,1): trilinear interpolation of lattice values with a
// smoothstep fade; p is in lattice units.
inline double value_noise(const Vec3& p, uint32_t seed) {
  double fx = std::floor(p.x()), fy = std::floor(p.y()), fz = std::floor(p.z());
  auto x = static_cast<int64_t>(fx), y = static_cast<int64_t>(fy), z = static_cast<int64_t>(fz);
  double ux = smooth(p.x() - fx), uy = smooth(p.y() - fy), uz = smooth(p.z() - fz);
  auto lerp = [](double a, double b, double w) { return a + (b - a) * w; };
  double c00 = lerp(lattice_value(x, y, z, seed), lattice_value(x + 1, y, z, seed), ux);
  double c10 = lerp(lattice_value(x, y + 1, z, seed), lattice_value(x + 1, y + 1, z, seed), ux);
  double c01 = lerp(lattice_value(x, y, z + 1, seed), lattice_value(x + 1, y, z + 1, seed), ux);
  double c11 = lerp(lattice_value(x, y + 1, z + 1, seed), lattice_value(x + 1, y + 1, z + 1, seed), ux);
  return lerp(lerp(c00, c10, uy), lerp(c01, c11, uy), uz);
}

// Two octaves: enough structure at 64×64 without doubling the cost again.
inline double fbm2(const Vec3& p, uint32_t seed) {
  return (2.0 * value_noise(p, seed) + value_noise(2.03 * p, seed + 1u)) * (1.0 / 3.0);
}

inline int parity(double a) { return static_cast<int>(static_cast<int64_t>(std::floor(a)) & 1); }

}  // namespace texture_detail

// Colour (linear RGB) of `m` at body-frame point `local`.
inline Vec3 albedo(const Material& m, const Vec3& local) {
  const double inv = 1.0 / (m.scale > 1e-9 ? m.scale : 1e-9);
  switch (m.pattern) {
    case Pattern::Solid:
      return m.color;
    case Pattern::Checker: {
      Vec3 q = local * inv;
      int odd = texture_detail::parity(q.x()) ^ texture_detail::parity(q.y()) ^ texture_detail::parity(q.z());
      return odd ? m.color2 : m.color;
    }
    case Pattern::Stripes: {
      // Diagonal in x-y so stripes are visible on the table and on upright sides;
      // z shifts them so a cylinder's side is striped too.
      double s = (local.x() + 0.5 * local.y() + 0.7 * local.z()) * inv;
      return texture_detail::parity(s) ? m.color2 : m.color;
    }
    case Pattern::Noise: {
      double n = texture_detail::fbm2(local * inv, m.seed);
      return m.color + (m.color2 - m.color) * n;
    }
    case Pattern::Wood: {
      // Rings around an axis along body y, displaced so the table top (z = 0)
      // shows long grain rather than concentric circles; noise bends the rings.
      double dx = local.x() * inv, dz = local.z() * inv + 3.7;
      double ring = std::sqrt(dx * dx + dz * dz) +
                    1.2 * texture_detail::value_noise(Vec3(local.x() * inv, local.y() * inv * 0.15, local.z() * inv), m.seed);
      double f = ring - std::floor(ring);
      double w = f * f;  // sharp dark late-wood edge, broad early wood
      return m.color + (m.color2 - m.color) * w;
    }
  }
  return m.color;
}

}  // namespace geolam
