#pragma once
/// @file
/// Element types as files store them. A file can hold float16, which strata has
/// no tensor type for, so files get their own tag (core's Dtype stays the list
/// of tensor types); float16 is read by converting (get_as<float>).
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "../core/dtype.hpp"
#include "../core/error.hpp"

namespace strata::io {

// Both formats are little-endian on disk and this library copies bytes as they are.
static_assert(std::endian::native == std::endian::little, "strata::io: only little-endian hosts are supported");
// BOOL is one byte per element on disk and is copied as C++ bool.
static_assert(sizeof(bool) == 1, "strata::io: bool must be one byte");

enum class FileDtype { f32, f64, bf16, f16, i64, i32, u8, boolean };

constexpr std::size_t file_dtype_size(FileDtype d) {
  switch (d) {
    case FileDtype::f64: case FileDtype::i64: return 8;
    case FileDtype::f32: case FileDtype::i32: return 4;
    case FileDtype::bf16: case FileDtype::f16: return 2;
    case FileDtype::u8: case FileDtype::boolean: return 1;
  }
  return 0;
}

/// The safetensors spelling, also used in messages.
constexpr std::string_view file_dtype_name(FileDtype d) {
  switch (d) {
    case FileDtype::f32: return "F32";
    case FileDtype::f64: return "F64";
    case FileDtype::bf16: return "BF16";
    case FileDtype::f16: return "F16";
    case FileDtype::i64: return "I64";
    case FileDtype::i32: return "I32";
    case FileDtype::u8: return "U8";
    case FileDtype::boolean: return "BOOL";
  }
  return "?";
}

inline std::optional<FileDtype> file_dtype_from_name(std::string_view s) {
  for (FileDtype d : {FileDtype::f32, FileDtype::f64, FileDtype::bf16, FileDtype::f16, FileDtype::i64, FileDtype::i32,
                      FileDtype::u8, FileDtype::boolean})
    if (file_dtype_name(d) == s) return d;
  return std::nullopt;
}

template <Element T>
constexpr FileDtype file_dtype_of() {
  if constexpr (std::is_same_v<T, float>) return FileDtype::f32;
  else if constexpr (std::is_same_v<T, double>) return FileDtype::f64;
  else if constexpr (std::is_same_v<T, bfloat16>) return FileDtype::bf16;
  else if constexpr (std::is_same_v<T, int64_t>) return FileDtype::i64;
  else if constexpr (std::is_same_v<T, int32_t>) return FileDtype::i32;
  else if constexpr (std::is_same_v<T, uint8_t>) return FileDtype::u8;
  else return FileDtype::boolean;
}

namespace detail {

// IEEE binary16 -> float, exact (every half is a float).
inline float half_to_float(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);  // inf / nan (payload kept)
  } else if (exp != 0) {
    bits = sign | ((exp + 112u) << 23) | (mant << 13);  // rebias 15 -> 127
  } else if (mant == 0) {
    bits = sign;
  } else {
    // Subnormal half: normalize into a float, whose range is wider.
    uint32_t e = 113;
    while ((mant & 0x400u) == 0) {
      mant <<= 1;
      --e;
    }
    bits = sign | (e << 23) | ((mant & 0x3ffu) << 13);
  }
  return std::bit_cast<float>(bits);
}

// A floating value that a file asks to be turned into an integer type must fit:
// the plain cast would be undefined behavior on hostile data.
template <class U, class S>
inline void check_fits(S v, std::string_view what) {
  if constexpr (std::is_integral_v<U> && !std::is_same_v<U, bool> && std::is_floating_point_v<S>) {
    // Bounds as doubles: [min, max + 1) is exactly representable for these widths.
    const double lo = static_cast<double>(std::numeric_limits<U>::min());
    const double hi = static_cast<double>(std::numeric_limits<U>::max()) + 1.0;
    const double d = static_cast<double>(v);
    check<IoError>(std::isfinite(d) && d >= lo && d < hi, what, ": value ", d, " does not fit in the requested ",
                   dtype_name(dtype_of<U>()), " type");
  } else if constexpr (std::is_integral_v<U> && !std::is_same_v<U, bool> && std::is_integral_v<S> &&
                       !std::is_same_v<S, bool>) {
    check<IoError>(std::in_range<U>(v), what, ": value ", static_cast<int64_t>(v),
                   " does not fit in the requested ", dtype_name(dtype_of<U>()), " type");
  } else {
    (void)v;
    (void)what;
  }
}

// Multiplies non-zero dimensions with overflow checks; false when the product
// (times `elem` bytes) passes int64. Zero dimensions are skipped because the
// strides of a tensor with a zero dimension still multiply the others.
inline bool dims_fit(const std::vector<int64_t>& shape, uint64_t elem, uint64_t* numel) {
  uint64_t n = 1, nz = elem;
  constexpr auto lim = static_cast<uint64_t>(std::numeric_limits<int64_t>::max());
  for (int64_t d : shape) {
    if (d < 0) return false;
    auto u = static_cast<uint64_t>(d);
    if (u == 0) {
      n = 0;
      continue;
    }
    if (nz > lim / u) return false;
    nz *= u;
    n *= u;  // n <= nz
  }
  *numel = n;
  return true;
}

template <class S>
inline S load_le(const std::byte* p) {
  S v;
  std::memcpy(&v, p, sizeof(S));
  return v;
}

// Converts `n` elements stored as `src` (unaligned bytes) into `out`, checking
// that bools are 0 or 1 and that values fit an integer destination.
template <Element U>
inline void convert_elements(FileDtype src, const std::byte* p, std::size_t n, U* out, std::string_view what) {
  auto run = [&](auto tag) {
    using S = decltype(tag);
    for (std::size_t i = 0; i < n; ++i) {
      S v = load_le<S>(p + i * sizeof(S));
      check_fits<U>(v, what);
      out[i] = convert<U>(v);
    }
  };
  switch (src) {
    case FileDtype::f32: run(float{}); break;
    case FileDtype::f64: run(double{}); break;
    case FileDtype::bf16: {
      for (std::size_t i = 0; i < n; ++i) {
        float v = static_cast<float>(std::bit_cast<bfloat16>(load_le<uint16_t>(p + 2 * i)));
        check_fits<U>(v, what);
        out[i] = convert<U>(v);
      }
      break;
    }
    case FileDtype::f16: {
      for (std::size_t i = 0; i < n; ++i) {
        float v = half_to_float(load_le<uint16_t>(p + 2 * i));
        check_fits<U>(v, what);
        out[i] = convert<U>(v);
      }
      break;
    }
    case FileDtype::i64: run(int64_t{}); break;
    case FileDtype::i32: run(int32_t{}); break;
    case FileDtype::u8: run(uint8_t{}); break;
    case FileDtype::boolean: {
      for (std::size_t i = 0; i < n; ++i) {
        uint8_t b = load_le<uint8_t>(p + i);
        check<IoError>(b <= 1, what, ": bool element ", i, " holds the byte ", static_cast<int>(b),
                       " (must be 0 or 1)");
        out[i] = convert<U>(b != 0);
      }
      break;
    }
  }
}

// Bytes of a BOOL tensor must be 0 or 1 before they are read as C++ bool
// (any other value is undefined behavior).
inline void check_bool_bytes(const std::byte* p, std::size_t n, std::string_view what) {
  for (std::size_t i = 0; i < n; ++i) {
    auto b = static_cast<uint8_t>(p[i]);
    check<IoError>(b <= 1, what, ": bool element ", i, " holds the byte ", static_cast<int>(b), " (must be 0 or 1)");
  }
}

}  // namespace detail
}  // namespace strata::io
