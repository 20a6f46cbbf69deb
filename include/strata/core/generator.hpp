#pragma once
/// @file
/// Counter-based random numbers (Philox4x32-10, Salmon et al., SC'11). Element i
/// of a draw is a pure function of (seed, offset + i), so results do not depend
/// on how the work is split over threads, and a generator's whole state is two
/// integers that a checkpoint can store.
#include <array>
#include <cmath>
#include <cstdint>

namespace strata {

namespace detail {
inline std::array<uint32_t, 4> philox4x32(uint64_t counter, uint64_t stream, uint64_t key) {
  constexpr uint32_t kM0 = 0xD2511F53u, kM1 = 0xCD9E8D57u, kW0 = 0x9E3779B9u, kW1 = 0xBB67AE85u;
  uint32_t c0 = static_cast<uint32_t>(counter), c1 = static_cast<uint32_t>(counter >> 32);
  uint32_t c2 = static_cast<uint32_t>(stream), c3 = static_cast<uint32_t>(stream >> 32);
  uint32_t k0 = static_cast<uint32_t>(key), k1 = static_cast<uint32_t>(key >> 32);
  for (int r = 0; r < 10; ++r) {
    uint64_t p0 = static_cast<uint64_t>(kM0) * c0, p1 = static_cast<uint64_t>(kM1) * c2;
    uint32_t hi0 = static_cast<uint32_t>(p0 >> 32), lo0 = static_cast<uint32_t>(p0);
    uint32_t hi1 = static_cast<uint32_t>(p1 >> 32), lo1 = static_cast<uint32_t>(p1);
    uint32_t n0 = hi1 ^ c1 ^ k0, n2 = hi0 ^ c3 ^ k1;
    c0 = n0; c1 = lo1; c2 = n2; c3 = lo0;
    k0 += kW0; k1 += kW1;
  }
  return {c0, c1, c2, c3};
}
// 53 random bits -> [0, 1).
inline double unit_double(uint32_t hi, uint32_t lo) {
  uint64_t bits = (static_cast<uint64_t>(hi) << 21) ^ (lo >> 11);
  return static_cast<double>(bits & ((uint64_t{1} << 53) - 1)) * 0x1.0p-53;
}
}  // namespace detail

/// A Philox4x32-10 random stream whose whole state is a seed and an offset (the next counter).
class Generator {
 public:
  /// A generator at offset 0 of `seed`.
  explicit Generator(uint64_t seed = 0x5eed) : seed_(seed) {}

  /// The seed.
  uint64_t seed() const { return seed_; }
  /// The first counter the next draw will use.
  uint64_t offset() const { return offset_; }
  /// Restarts at offset 0 of `seed`.
  void manual_seed(uint64_t seed) { seed_ = seed; offset_ = 0; }
  /// Restores a state saved from seed() and offset() (as a checkpoint does).
  void set_state(uint64_t seed, uint64_t offset) { seed_ = seed; offset_ = offset; }

  /// Claims n counters for one draw and returns the first.
  uint64_t reserve(uint64_t n) {
    uint64_t base = offset_;
    offset_ += n;
    return base;
  }

  /// The i-th value of a draw that started at `base`: uniform in [0,1) and standard normal.
  double uniform_at(uint64_t base, uint64_t i) const {
    auto r = detail::philox4x32(base + i, 0, seed_);
    return detail::unit_double(r[0], r[1]);
  }
  /// The i-th standard-normal value of a draw that started at `base` (Box-Muller on one counter's bits).
  double normal_at(uint64_t base, uint64_t i) const {
    auto r = detail::philox4x32(base + i, 0, seed_);
    double u1 = 1.0 - detail::unit_double(r[0], r[1]);  // (0, 1]: log is finite
    double u2 = detail::unit_double(r[2], r[3]);
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t seed_;
  uint64_t offset_ = 0;
};

/// The generator factories use when none is passed.
inline Generator& default_generator() {
  static Generator g;
  return g;
}
/// Restarts the default generator at offset 0 of `seed`.
inline void manual_seed(uint64_t seed) { default_generator().manual_seed(seed); }

}  // namespace strata
