#pragma once
/// @file
/// Vectorized float math for the fused elementwise kernels: exp and erf
/// (with e^{-x²}, which erf computes anyway and GELU's backward needs), each
/// written once over a lane type with the handful of operations the
/// polynomials need:
/// @verbatim
///   VecF1  one float (the portable path, and a reference in the tests),
///   VecF8  AVX2 + FMA (8 lanes), VecF16 AVX-512 (16 lanes),
/// @endverbatim
/// each defined where the compiler can target it. NativeVecF is the one the
/// kernels use, chosen like every other kernel by core/isa.hpp.
///
/// Accuracy against double precision: at most 0.91 ulp for erf and 1.02 for
/// exp over every 1024th float (tests/unit/test_ops.cpp checks <= 2 ulps on
/// every lane type, over 256 floats per binade and a dense grid). The polynomials are Chebyshev fits (mpmath.chebyfit):
/// @verbatim
///   erf(x)  = x + x·(A(x²) - 1)                for |x| < 1,
///   erf(|x|) = 1 - e^{-x²}·B((|x| - 2.46) / 1.46) for 1 <= |x|; B fits
///             erfc(x)·e^{x²} on [1, 3.92], where float erf reaches 1,
///   e^y = 2^n · (1 + r + r²·C(r)), n = round(y/ln2), |r| <= ln2/2.
/// @endverbatim
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

#include "../core/isa.hpp"

// GCC 12 reports -Wmaybe-uninitialized inside its own AVX-512 intrinsics
// (GCC bug 105593, fixed in GCC 13); see attention/tile_kernels.hpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#define STRATA_VEC_MATH_DIAG_PUSHED 1
#endif
#if defined(__AVX2__) || defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace strata::detail::vec {

// ---- lane types: load/store/broadcast, + - * /, fmadd, min/max, abs,
// comparisons to a Mask, select, copysign, round to nearest, scale2.

struct VecF1 {
  static constexpr int kWidth = 1;
  using Mask = bool;
  float v;
  static VecF1 set1(float s) { return {s}; }
  static VecF1 load(const float* p) { return {*p}; }
  void store(float* p) const { *p = v; }
};
inline VecF1 operator+(VecF1 a, VecF1 b) { return {a.v + b.v}; }
inline VecF1 operator-(VecF1 a, VecF1 b) { return {a.v - b.v}; }
inline VecF1 operator*(VecF1 a, VecF1 b) { return {a.v * b.v}; }
inline VecF1 operator/(VecF1 a, VecF1 b) { return {a.v / b.v}; }
inline VecF1 fmadd(VecF1 a, VecF1 b, VecF1 c) { return {a.v * b.v + c.v}; }  // a fused fma is a libm call here
inline VecF1 min(VecF1 a, VecF1 b) { return {a.v < b.v ? a.v : b.v}; }
inline VecF1 max(VecF1 a, VecF1 b) { return {a.v > b.v ? a.v : b.v}; }
inline VecF1 abs(VecF1 a) { return {std::fabs(a.v)}; }
inline bool lt(VecF1 a, VecF1 b) { return a.v < b.v; }
inline bool is_nan(VecF1 a) { return a.v != a.v; }
inline VecF1 select(bool m, VecF1 a, VecF1 b) { return m ? a : b; }
inline VecF1 copysign(VecF1 mag, VecF1 sgn) { return {std::copysign(mag.v, sgn.v)}; }
inline VecF1 round_nearest(VecF1 a) { return {std::nearbyint(a.v)}; }
// p·2^n for integer-valued n in [-150, 128], in two steps so that neither
// factor leaves the normal range: the product underflows gradually and
// overflows to inf exactly as the true value does.
inline VecF1 scale2(VecF1 p, VecF1 n) {
  int32_t k = static_cast<int32_t>(n.v), h = k >> 1;
  float s1 = std::bit_cast<float>(static_cast<uint32_t>(h + 127) << 23);
  float s2 = std::bit_cast<float>(static_cast<uint32_t>(k - h + 127) << 23);
  return {p.v * s1 * s2};
}

#if defined(__AVX2__) && defined(__FMA__)
struct VecF8 {
  static constexpr int kWidth = 8;
  using Mask = __m256;
  __m256 v;
  static VecF8 set1(float s) { return {_mm256_set1_ps(s)}; }
  static VecF8 load(const float* p) { return {_mm256_loadu_ps(p)}; }
  void store(float* p) const { _mm256_storeu_ps(p, v); }
};
inline VecF8 operator+(VecF8 a, VecF8 b) { return {_mm256_add_ps(a.v, b.v)}; }
inline VecF8 operator-(VecF8 a, VecF8 b) { return {_mm256_sub_ps(a.v, b.v)}; }
inline VecF8 operator*(VecF8 a, VecF8 b) { return {_mm256_mul_ps(a.v, b.v)}; }
inline VecF8 operator/(VecF8 a, VecF8 b) { return {_mm256_div_ps(a.v, b.v)}; }
inline VecF8 fmadd(VecF8 a, VecF8 b, VecF8 c) { return {_mm256_fmadd_ps(a.v, b.v, c.v)}; }
inline VecF8 min(VecF8 a, VecF8 b) { return {_mm256_min_ps(a.v, b.v)}; }
inline VecF8 max(VecF8 a, VecF8 b) { return {_mm256_max_ps(a.v, b.v)}; }
inline VecF8 abs(VecF8 a) { return {_mm256_andnot_ps(_mm256_set1_ps(-0.0f), a.v)}; }
inline __m256 lt(VecF8 a, VecF8 b) { return _mm256_cmp_ps(a.v, b.v, _CMP_LT_OQ); }
inline __m256 is_nan(VecF8 a) { return _mm256_cmp_ps(a.v, a.v, _CMP_UNORD_Q); }
inline VecF8 select(__m256 m, VecF8 a, VecF8 b) { return {_mm256_blendv_ps(b.v, a.v, m)}; }
inline VecF8 copysign(VecF8 mag, VecF8 sgn) {
  __m256 s = _mm256_set1_ps(-0.0f);
  return {_mm256_or_ps(_mm256_andnot_ps(s, mag.v), _mm256_and_ps(s, sgn.v))};
}
inline VecF8 round_nearest(VecF8 a) { return {_mm256_round_ps(a.v, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC)}; }
inline VecF8 scale2(VecF8 p, VecF8 n) {
  __m256i k = _mm256_cvtps_epi32(n.v), h = _mm256_srai_epi32(k, 1), bias = _mm256_set1_epi32(127);
  __m256 s1 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(h, bias), 23));
  __m256 s2 = _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(_mm256_sub_epi32(k, h), bias), 23));
  return {_mm256_mul_ps(_mm256_mul_ps(p.v, s1), s2)};
}
#endif

#if defined(__AVX512F__)
// The zero-masked forms of min, max, roundscale, cvtps_epi32 and the shifts
// (all lanes kept: the same instructions) because GCC 12's unmasked ones
// start from _mm512_undefined_*, which -Wuninitialized reports wherever they
// are inlined (GCC bug 105593).
inline constexpr __mmask16 kAll16 = 0xFFFF;
struct VecF16 {
  static constexpr int kWidth = 16;
  using Mask = __mmask16;
  __m512 v;
  static VecF16 set1(float s) { return {_mm512_set1_ps(s)}; }
  static VecF16 load(const float* p) { return {_mm512_loadu_ps(p)}; }
  void store(float* p) const { _mm512_storeu_ps(p, v); }
};
inline VecF16 operator+(VecF16 a, VecF16 b) { return {_mm512_add_ps(a.v, b.v)}; }
inline VecF16 operator-(VecF16 a, VecF16 b) { return {_mm512_sub_ps(a.v, b.v)}; }
inline VecF16 operator*(VecF16 a, VecF16 b) { return {_mm512_mul_ps(a.v, b.v)}; }
inline VecF16 operator/(VecF16 a, VecF16 b) { return {_mm512_div_ps(a.v, b.v)}; }
inline VecF16 fmadd(VecF16 a, VecF16 b, VecF16 c) { return {_mm512_fmadd_ps(a.v, b.v, c.v)}; }
inline VecF16 min(VecF16 a, VecF16 b) { return {_mm512_maskz_min_ps(kAll16, a.v, b.v)}; }
inline VecF16 max(VecF16 a, VecF16 b) { return {_mm512_maskz_max_ps(kAll16, a.v, b.v)}; }
inline VecF16 abs(VecF16 a) {
  return {_mm512_castsi512_ps(_mm512_and_epi32(_mm512_castps_si512(a.v), _mm512_set1_epi32(0x7fffffff)))};
}
inline __mmask16 lt(VecF16 a, VecF16 b) { return _mm512_cmp_ps_mask(a.v, b.v, _CMP_LT_OQ); }
inline __mmask16 is_nan(VecF16 a) { return _mm512_cmp_ps_mask(a.v, a.v, _CMP_UNORD_Q); }
inline VecF16 select(__mmask16 m, VecF16 a, VecF16 b) { return {_mm512_mask_blend_ps(m, b.v, a.v)}; }
inline VecF16 copysign(VecF16 mag, VecF16 sgn) {
  __m512i s = _mm512_set1_epi32(static_cast<int>(0x80000000u));
  return {_mm512_castsi512_ps(_mm512_ternarylogic_epi32(s, _mm512_castps_si512(sgn.v), _mm512_castps_si512(mag.v),
                                                        0xCA))};  // s ? sgn : mag, bitwise
}
inline VecF16 round_nearest(VecF16 a) {
  return {_mm512_maskz_roundscale_ps(kAll16, a.v, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC)};
}
inline VecF16 scale2(VecF16 p, VecF16 n) {
  __m512i k = _mm512_maskz_cvtps_epi32(kAll16, n.v), h = _mm512_maskz_srai_epi32(kAll16, k, 1);
  __m512i bias = _mm512_set1_epi32(127);
  __m512 s1 = _mm512_castsi512_ps(_mm512_maskz_slli_epi32(kAll16, _mm512_add_epi32(h, bias), 23));
  __m512 s2 = _mm512_castsi512_ps(_mm512_maskz_slli_epi32(kAll16, _mm512_add_epi32(_mm512_sub_epi32(k, h), bias), 23));
  return {_mm512_mul_ps(_mm512_mul_ps(p.v, s1), s2)};
}
#endif

#if defined(STRATA_ISA_AVX512)
using NativeVecF = VecF16;
#elif defined(STRATA_ISA_AVX2)
using NativeVecF = VecF8;
#else
using NativeVecF = VecF1;
#endif

// ---- the functions, one definition for every lane type

// Horner's rule, highest coefficient first.
template <class V, int N>
inline V horner(V x, const float (&c)[N]) {
  V p = V::set1(c[0]);
  for (int i = 1; i < N; ++i) p = fmadd(p, x, V::set1(c[i]));
  return p;
}

// e^y. Below about -103.9 the result is 0, above 88.72 it is +inf; NaN stays NaN.
template <class V>
inline V exp(V y) {
  static constexpr float kC[] = {1.3926176119935579e-3f, 8.3631730745137109e-3f, 4.1666554662050534e-2f,
                                 1.6666577025597988e-1f, 0.5f};
  // Cody-Waite: n·ln2_hi is exact for |n| <= 256 (ln2_hi has 16 significant bits).
  constexpr float kLog2e = 1.44269504088896340736f, kLn2Hi = 0.693145751953125f, kLn2Lo = 1.42860682030941723212e-6f;
  V yc = min(max(y, V::set1(-104.0f)), V::set1(89.0f));
  V n = round_nearest(yc * V::set1(kLog2e));
  V r = fmadd(n, V::set1(-kLn2Hi), yc);
  r = fmadd(n, V::set1(-kLn2Lo), r);
  V p = fmadd(r * r, horner(r, kC), r) + V::set1(1.0f);
  return select(is_nan(y), y, scale2(p, n));
}

// erf(x), and gauss = e^{-x²}.
template <class V>
inline V erf_gauss(V x, V& gauss) {
  static constexpr float kA[] = {7.8758750626854883e-5f, -8.0168642871658695e-4f, 5.189087423433974e-3f,
                                 -2.6854212010626412e-2f, 1.1283594715160218e-1f, -3.7612626666720331e-1f,
                                 1.283791658483509e-1f};  // the fit's 1.1283791658483509, less the 1 of x + x·(A - 1)
  static constexpr float kB[] = {-2.9330247641645859e-5f, 8.0712590618741845e-5f, -1.2929244592200951e-4f,
                                 3.294322960424925e-4f,   -9.1442949733396671e-4f, 2.2283675213014518e-3f,
                                 -5.2145173147493396e-3f, 1.1895553752388048e-2f,  -2.6167926448291949e-2f,
                                 5.5256440557090309e-2f,  -1.1151689357405307e-1f, 2.1382067212361074e-1f};
  constexpr float kMid = 2.46f, kInvHalf = 0.68493150684931507f;  // [1, 3.92] -> [-1, 1]
  V a = abs(x), t = a * a;
  gauss = exp(V::set1(0.0f) - t);
  V small = fmadd(x, horner(t, kA), x);  // x exact, the rest a 0.13·x correction
  // Past 3.92 the fit is held at its end value: e^{-x²} alone takes 1 - e·B to 1.
  V u = fmadd(min(a, V::set1(3.92f)), V::set1(kInvHalf), V::set1(-kMid * kInvHalf));
  V large = V::set1(1.0f) - gauss * horner(u, kB);
  return select(lt(a, V::set1(1.0f)), small, copysign(large, x));
}

template <class V>
inline V erf(V x) {
  V gauss;
  return erf_gauss(x, gauss);
}

// Applies f (V -> V) to n floats; the tail goes through a zero-padded
// vector, so every element gets the same instruction sequence wherever it sits.
template <class V, class F>
inline void apply(const float* x, float* y, int64_t n, F f) {
  constexpr int W = V::kWidth;
  int64_t i = 0;
  for (; i + W <= n; i += W) f(V::load(x + i)).store(y + i);
  if (i < n) {
    float buf[W] = {};
    for (int64_t j = i; j < n; ++j) buf[j - i] = x[j];
    f(V::load(buf)).store(buf);
    for (int64_t j = i; j < n; ++j) y[j] = buf[j - i];
  }
}

// As apply, with two inputs: y[i] = f(a[i], b[i]).
template <class V, class F>
inline void apply2(const float* a, const float* b, float* y, int64_t n, F f) {
  constexpr int W = V::kWidth;
  int64_t i = 0;
  for (; i + W <= n; i += W) f(V::load(a + i), V::load(b + i)).store(y + i);
  if (i < n) {
    float ba[W] = {}, bb[W] = {};
    for (int64_t j = i; j < n; ++j) {
      ba[j - i] = a[j];
      bb[j - i] = b[j];
    }
    f(V::load(ba), V::load(bb)).store(ba);
    for (int64_t j = i; j < n; ++j) y[j] = ba[j - i];
  }
}

}  // namespace strata::detail::vec

#if defined(STRATA_VEC_MATH_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_VEC_MATH_DIAG_PUSHED
#endif
