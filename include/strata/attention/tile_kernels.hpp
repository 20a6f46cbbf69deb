#pragma once
/// @file
/// The inner kernels of the flash attention passes, on one tile:
/// @verbatim
///   gemm_tile: C[r×c] (+)= A[r×k]·B[k×c], all row-major, r, c, k <= a few hundred,
///   accumulating into C or into C's rows rescaled, optionally folding each
///   column's maximum into a running maximum (gemm_tile_tn: the same with A
///   stored transposed);
///   transpose_rows: a tile transposed and scaled;
///   scale_row, dot_row: a row times a scalar, the dot product of two rows.
/// @endverbatim
/// The softmax's kernels on a tile are in softmax_kernels.hpp.
/// A portable version for any T, and register-blocked AVX2/FMA and AVX-512
/// versions for float (chosen at compile time by core/isa.hpp). Each output
/// element is computed by the same instruction sequence whatever the thread
/// count, so results only depend on the build.
#include <cmath>
#include <algorithm>
#include <cstdint>
#include <limits>
#include <type_traits>

#include "../core/isa.hpp"

// GCC 12 reports -Wmaybe-uninitialized inside its own AVX-512 intrinsics
// (the `__Y = __Y` of _mm512_undefined_ps, GCC bug 105593, fixed in GCC 13)
// wherever they are inlined; the warning is about GCC's headers, not ours.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#define STRATA_TILE_KERNELS_DIAG_PUSHED 1
#endif
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
#include <immintrin.h>
#endif

namespace strata::detail::attn {

// With trans_a, A is stored k×r: element (i, p) is a[p·lda + i].
template <class T>
inline void gemm_tile_portable(bool trans_a, int64_t r, int64_t c, int64_t k, const T* a, int64_t lda, const T* b,
                               int64_t ldb, T* cm, int64_t ldc, bool accumulate, const T* rs, T* cmax) {
  for (int64_t i = 0; i < r; ++i) {
    T* ci = cm + i * ldc;
    if (!accumulate)
      for (int64_t j = 0; j < c; ++j) ci[j] = T(0);
    else if (rs)
      for (int64_t j = 0; j < c; ++j) ci[j] *= rs[i];
    for (int64_t p = 0; p < k; ++p) {
      T av = trans_a ? a[p * lda + i] : a[i * lda + p];
      const T* bp = b + p * ldb;
      for (int64_t j = 0; j < c; ++j) ci[j] += av * bp[j];
    }
    if (cmax)
      for (int64_t j = 0; j < c; ++j) cmax[j] = ci[j] > cmax[j] ? ci[j] : cmax[j];
  }
}

// Splits r rows into the register blocks of a tile kernel, calling
// block(i, std::integral_constant<int, R>) for rows i .. i+R: blocks of 6,
// with a remainder of 4 (a 64-row tile) taken as 5 + 5, since the 4-row
// kernels ran at about half the rate of the others. The blocking never
// changes a bit: each element sums over k in the same order in every kernel.
template <class Block>
inline void for_row_blocks(int64_t r, Block&& block) {
  const int64_t sixes = r % 6 == 4 && r >= 10 ? r - 10 : r - r % 6;
  int64_t i = 0;
  for (; i < sixes; i += 6) block(i, std::integral_constant<int, 6>{});
  if (r - i == 10) {
    block(i, std::integral_constant<int, 5>{});
    i += 5;
  }
  switch (r - i) {
    case 5: block(i, std::integral_constant<int, 5>{}); break;
    case 4: block(i, std::integral_constant<int, 4>{}); break;
    case 3: block(i, std::integral_constant<int, 3>{}); break;
    case 2: block(i, std::integral_constant<int, 2>{}); break;
    case 1: block(i, std::integral_constant<int, 1>{}); break;
    default: break;
  }
}

// dst[c·ldd + r] = mul·src[r·lds + c]: a tile of rows × cols transposed and scaled.
template <class T>
inline void transpose_rows_portable(const T* src, int64_t lds, int64_t rows, int64_t cols, T* dst, int64_t ldd,
                                    T mul) {
  for (int64_t r0 = 0; r0 < rows; r0 += 8)  // 8-row strips: the reads stay in a few lines
    for (int64_t c = 0; c < cols; ++c)
      for (int64_t r = r0; r < std::min(rows, r0 + 8); ++r) dst[c * ldd + r] = src[r * lds + c] * mul;
}

template <class T>
inline void scale_row_portable(const T* x, int64_t n, T a, T* dst) {
  for (int64_t j = 0; j < n; ++j) dst[j] = x[j] * a;
}

#if defined(STRATA_ISA_AVX512)

// What accumulating adds to the product's sum: the prior C, or with row
// scales rs (the forward's online-softmax rescale of O, fused here) rs[i]·C in
// one rounding.
inline __m512 add_prior(__m512 sum, __m512 prior, const float* rs, int i) {
  return rs ? _mm512_fmadd_ps(prior, _mm512_set1_ps(rs[i]), sum) : _mm512_add_ps(sum, prior);
}

// R rows × 64 columns (four zmm per row): 4R accumulators; R <= 6 keeps the
// 24 accumulators, four B vectors and the broadcast in the 32 registers, and
// each broadcast feeds four FMAs. Every C element sums over p in the same
// order as in mk32 and mk16m, so the column split never changes a bit.
template <int R, bool TA>
inline void mk64(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                 const float* rs, float* cmax) {
  __m512 c0[R], c1[R], c2[R], c3[R];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) c0[i] = c1[i] = c2[i] = c3[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; ++p) {
    const float* bp = b + p * ldb;
    __m512 b0 = _mm512_loadu_ps(bp), b1 = _mm512_loadu_ps(bp + 16);
    __m512 b2 = _mm512_loadu_ps(bp + 32), b3 = _mm512_loadu_ps(bp + 48);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      __m512 av = _mm512_set1_ps(TA ? a[p * lda + i] : a[i * lda + p]);
      c0[i] = _mm512_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm512_fmadd_ps(av, b1, c1[i]);
      c2[i] = _mm512_fmadd_ps(av, b2, c2[i]);
      c3[i] = _mm512_fmadd_ps(av, b3, c3[i]);
    }
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (acc) {
      c0[i] = add_prior(c0[i], _mm512_loadu_ps(ci), rs, i);
      c1[i] = add_prior(c1[i], _mm512_loadu_ps(ci + 16), rs, i);
      c2[i] = add_prior(c2[i], _mm512_loadu_ps(ci + 32), rs, i);
      c3[i] = add_prior(c3[i], _mm512_loadu_ps(ci + 48), rs, i);
    }
    _mm512_storeu_ps(ci, c0[i]);
    _mm512_storeu_ps(ci + 16, c1[i]);
    _mm512_storeu_ps(ci + 32, c2[i]);
    _mm512_storeu_ps(ci + 48, c3[i]);
  }
  if (cmax) {  // on the FP adders, beside a loop bound by the FMAs
    __m512 m0 = _mm512_loadu_ps(cmax), m1 = _mm512_loadu_ps(cmax + 16);
    __m512 m2 = _mm512_loadu_ps(cmax + 32), m3 = _mm512_loadu_ps(cmax + 48);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      m0 = _mm512_max_ps(m0, c0[i]);
      m1 = _mm512_max_ps(m1, c1[i]);
      m2 = _mm512_max_ps(m2, c2[i]);
      m3 = _mm512_max_ps(m3, c3[i]);
    }
    _mm512_storeu_ps(cmax, m0);
    _mm512_storeu_ps(cmax + 16, m1);
    _mm512_storeu_ps(cmax + 32, m2);
    _mm512_storeu_ps(cmax + 48, m3);
  }
}

// R rows × 32 columns (two zmm per row), for a remainder of 32 to 63 columns.
template <int R, bool TA>
inline void mk32(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                 const float* rs, float* cmax) {
  __m512 c0[R], c1[R];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) c0[i] = c1[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; ++p) {
    __m512 b0 = _mm512_loadu_ps(b + p * ldb), b1 = _mm512_loadu_ps(b + p * ldb + 16);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      __m512 av = _mm512_set1_ps(TA ? a[p * lda + i] : a[i * lda + p]);
      c0[i] = _mm512_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm512_fmadd_ps(av, b1, c1[i]);
    }
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (acc) {
      c0[i] = add_prior(c0[i], _mm512_loadu_ps(ci), rs, i);
      c1[i] = add_prior(c1[i], _mm512_loadu_ps(ci + 16), rs, i);
    }
    _mm512_storeu_ps(ci, c0[i]);
    _mm512_storeu_ps(ci + 16, c1[i]);
  }
  if (cmax) {
    __m512 m0 = _mm512_loadu_ps(cmax), m1 = _mm512_loadu_ps(cmax + 16);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      m0 = _mm512_max_ps(m0, c0[i]);
      m1 = _mm512_max_ps(m1, c1[i]);
    }
    _mm512_storeu_ps(cmax, m0);
    _mm512_storeu_ps(cmax + 16, m1);
  }
}

// R rows × 16 columns, masked to `w` <= 16 columns.
template <int R, bool TA>
inline void mk16m(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                  const float* rs, float* cmax, int w) {
  __mmask16 mk = static_cast<__mmask16>((1u << w) - 1u);
  __m512 c0[R];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) c0[i] = _mm512_setzero_ps();
  for (int64_t p = 0; p < k; ++p) {
    __m512 b0 = _mm512_maskz_loadu_ps(mk, b + p * ldb);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) c0[i] = _mm512_fmadd_ps(_mm512_set1_ps(TA ? a[p * lda + i] : a[i * lda + p]), b0, c0[i]);
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (acc) c0[i] = add_prior(c0[i], _mm512_maskz_loadu_ps(mk, ci), rs, i);
    _mm512_mask_storeu_ps(ci, mk, c0[i]);
  }
  if (cmax) {
    __m512 m0 = _mm512_maskz_loadu_ps(mk, cmax);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) m0 = _mm512_max_ps(m0, c0[i]);
    _mm512_mask_storeu_ps(cmax, mk, m0);
  }
}

template <int R, bool TA>
inline void gemm_rows(int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* cm,
                      int64_t ldc, bool acc, const float* rs, float* cmax) {
  auto mx = [cmax](int64_t j) { return cmax ? cmax + j : nullptr; };
  int64_t j = 0;
  for (; j + 64 <= c; j += 64) mk64<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, rs, mx(j));
  for (; j + 32 <= c; j += 32) mk32<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, rs, mx(j));
  for (; j < c; j += 16)
    mk16m<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, rs, mx(j), static_cast<int>(std::min<int64_t>(16, c - j)));
}

// dst[c·ldd + r] = mul·src[r·lds + c] in 16 × 16 blocks, each transposed in
// registers (unpack within 128-bit lanes, then two rounds of lane shuffles);
// the edges of a block are masked.
inline void transpose_rows_f32(const float* src, int64_t lds, int64_t rows, int64_t cols, float* dst, int64_t ldd,
                               float mul) {
  const __m512 mv = _mm512_set1_ps(mul);
  for (int64_t r0 = 0; r0 < rows; r0 += 16) {
    int64_t nr = std::min<int64_t>(16, rows - r0);
    __mmask16 rmask = static_cast<__mmask16>(nr == 16 ? 0xFFFFu : (1u << nr) - 1u);
    for (int64_t c0 = 0; c0 < cols; c0 += 16) {
      int64_t nc = std::min<int64_t>(16, cols - c0);
      __mmask16 cmask = static_cast<__mmask16>(nc == 16 ? 0xFFFFu : (1u << nc) - 1u);
      __m512 x[16], t[16];
      for (int i = 0; i < 16; ++i)
        x[i] = i < nr ? _mm512_mul_ps(_mm512_maskz_loadu_ps(cmask, src + (r0 + i) * lds + c0), mv) : _mm512_setzero_ps();
      for (int k = 0; k < 8; ++k) {  // t: pairs of rows interleaved per lane
        t[2 * k] = _mm512_unpacklo_ps(x[2 * k], x[2 * k + 1]);
        t[2 * k + 1] = _mm512_unpackhi_ps(x[2 * k], x[2 * k + 1]);
      }
      for (int k = 0; k < 4; ++k) {  // x[4k + j]: rows 4k..4k+3 of column 4·lane + j
        __m512d a0 = _mm512_castps_pd(t[4 * k]), a1 = _mm512_castps_pd(t[4 * k + 1]);
        __m512d a2 = _mm512_castps_pd(t[4 * k + 2]), a3 = _mm512_castps_pd(t[4 * k + 3]);
        x[4 * k] = _mm512_castpd_ps(_mm512_unpacklo_pd(a0, a2));
        x[4 * k + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a0, a2));
        x[4 * k + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(a1, a3));
        x[4 * k + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(a1, a3));
      }
      for (int j = 0; j < 4; ++j) {  // gather lane L of the four row groups: column 4L + j
        __m512 v = _mm512_shuffle_f32x4(x[j], x[4 + j], 0x88), w = _mm512_shuffle_f32x4(x[j], x[4 + j], 0xDD);
        __m512 v2 = _mm512_shuffle_f32x4(x[8 + j], x[12 + j], 0x88), w2 = _mm512_shuffle_f32x4(x[8 + j], x[12 + j], 0xDD);
        __m512 col[4] = {_mm512_shuffle_f32x4(v, v2, 0x88), _mm512_shuffle_f32x4(w, w2, 0x88),
                         _mm512_shuffle_f32x4(v, v2, 0xDD), _mm512_shuffle_f32x4(w, w2, 0xDD)};
        for (int lane = 0; lane < 4; ++lane) {
          int64_t c = 4 * lane + j;
          if (c < nc) _mm512_mask_storeu_ps(dst + (c0 + c) * ldd + r0, rmask, col[lane]);
        }
      }
    }
  }
}

inline void scale_row_f32(const float* x, int64_t n, float a, float* dst) {
  __m512 av = _mm512_set1_ps(a);
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) _mm512_storeu_ps(dst + j, _mm512_mul_ps(av, _mm512_loadu_ps(x + j)));
  if (j < n) {
    __mmask16 mk = static_cast<__mmask16>((1u << (n - j)) - 1u);
    _mm512_mask_storeu_ps(dst + j, mk, _mm512_mul_ps(av, _mm512_maskz_loadu_ps(mk, x + j)));
  }
}

#elif defined(STRATA_ISA_AVX2)

inline __m256 add_prior(__m256 sum, __m256 prior, const float* rs, int i) {
  return rs ? _mm256_fmadd_ps(prior, _mm256_set1_ps(rs[i]), sum) : _mm256_add_ps(sum, prior);
}

// R rows × 16 columns (two ymm per row): 2R accumulators; R <= 6 keeps the
// 12 accumulators, two B vectors and the broadcast in the 16 registers.
template <int R, bool TA>
inline void mk16(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                 const float* rs, float* cmax) {
  __m256 c0[R], c1[R];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) c0[i] = c1[i] = _mm256_setzero_ps();
  for (int64_t p = 0; p < k; ++p) {
    __m256 b0 = _mm256_loadu_ps(b + p * ldb), b1 = _mm256_loadu_ps(b + p * ldb + 8);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      __m256 av = _mm256_broadcast_ss(TA ? a + p * lda + i : a + i * lda + p);
      c0[i] = _mm256_fmadd_ps(av, b0, c0[i]);
      c1[i] = _mm256_fmadd_ps(av, b1, c1[i]);
    }
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (acc) {
      c0[i] = add_prior(c0[i], _mm256_loadu_ps(ci), rs, i);
      c1[i] = add_prior(c1[i], _mm256_loadu_ps(ci + 8), rs, i);
    }
    _mm256_storeu_ps(ci, c0[i]);
    _mm256_storeu_ps(ci + 8, c1[i]);
  }
  if (cmax) {
    __m256 m0 = _mm256_loadu_ps(cmax), m1 = _mm256_loadu_ps(cmax + 8);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      m0 = _mm256_max_ps(m0, c0[i]);
      m1 = _mm256_max_ps(m1, c1[i]);
    }
    _mm256_storeu_ps(cmax, m0);
    _mm256_storeu_ps(cmax + 8, m1);
  }
}

inline __m256i lane_mask8(int w) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(w), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// R rows × 8 columns, masked to `w` <= 8 columns.
template <int R, bool TA>
inline void mk8m(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                 const float* rs, float* cmax, int w) {
  __m256i mk = lane_mask8(w);
  __m256 c0[R];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) c0[i] = _mm256_setzero_ps();
  for (int64_t p = 0; p < k; ++p) {
    __m256 b0 = _mm256_maskload_ps(b + p * ldb, mk);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) c0[i] = _mm256_fmadd_ps(_mm256_broadcast_ss(TA ? a + p * lda + i : a + i * lda + p), b0, c0[i]);
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
    if (acc) c0[i] = add_prior(c0[i], _mm256_maskload_ps(ci, mk), rs, i);
    _mm256_maskstore_ps(ci, mk, c0[i]);
  }
  if (cmax) {
    __m256 m0 = _mm256_maskload_ps(cmax, mk);
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) m0 = _mm256_max_ps(m0, c0[i]);
    _mm256_maskstore_ps(cmax, mk, m0);
  }
}

template <int R, bool TA>
inline void gemm_rows(int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* cm,
                      int64_t ldc, bool acc, const float* rs, float* cmax) {
  auto mx = [cmax](int64_t j) { return cmax ? cmax + j : nullptr; };
  int64_t j = 0;
  for (; j + 16 <= c; j += 16) mk16<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, rs, mx(j));
  for (; j < c; j += 8)
    mk8m<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, rs, mx(j), static_cast<int>(std::min<int64_t>(8, c - j)));
}

inline void scale_row_f32(const float* x, int64_t n, float a, float* dst) {
  __m256 av = _mm256_set1_ps(a);
  int64_t j = 0;
  for (; j + 8 <= n; j += 8) _mm256_storeu_ps(dst + j, _mm256_mul_ps(av, _mm256_loadu_ps(x + j)));
  for (; j < n; ++j) dst[j] = x[j] * a;
}

#endif

#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
// C[r,c] (+)= op(A)·B in row blocks (for_row_blocks), each through the ISA's
// gemm_rows.
template <bool TA>
inline void gemm_tile_f32(int64_t r, int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb,
                          float* cm, int64_t ldc, bool accumulate, const float* rs, float* cmax) {
  // Row block i starts at A row i: a + i·lda, or with TA column i: a + i.
  auto at = [&](int64_t i) { return TA ? a + i : a + i * lda; };
  auto scales = [&](int64_t i) { return rs ? rs + i : nullptr; };
  for_row_blocks(r, [&](int64_t i, auto rows) {
    gemm_rows<decltype(rows)::value, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate, scales(i), cmax);
  });
}
#endif

// C[r×c] (+)= A[r×k]·B[k×c]; accumulating with row scales rs (or null),
// C[i] = rs[i]·C[i] + (A·B)[i]. With cmax, also cmax[j] = max(cmax[j],
// max_i C[i][j]), from the registers that hold C (the forward's scores).
template <class T>
inline void gemm_tile(int64_t r, int64_t c, int64_t k, const T* a, int64_t lda, const T* b, int64_t ldb, T* cm,
                      int64_t ldc, bool accumulate, const T* rs = nullptr, T* cmax = nullptr) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>)
    return gemm_tile_f32<false>(r, c, k, a, lda, b, ldb, cm, ldc, accumulate, rs, cmax);
#endif
  gemm_tile_portable(false, r, c, k, a, lda, b, ldb, cm, ldc, accumulate, rs, cmax);
}

// C[r×c] (+)= Aᵀ·B with A stored k×r (row stride lda): the dK, dV products
// without transposing the tile first; rs as for gemm_tile.
template <class T>
inline void gemm_tile_tn(int64_t r, int64_t c, int64_t k, const T* a, int64_t lda, const T* b, int64_t ldb, T* cm,
                         int64_t ldc, bool accumulate, const T* rs = nullptr) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>)
    return gemm_tile_f32<true>(r, c, k, a, lda, b, ldb, cm, ldc, accumulate, rs, nullptr);
#endif
  gemm_tile_portable(true, r, c, k, a, lda, b, ldb, cm, ldc, accumulate, rs, static_cast<T*>(nullptr));
}

template <class T>
inline void transpose_rows(const T* src, int64_t lds, int64_t rows, int64_t cols, T* dst, int64_t ldd, T mul) {
#if defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return transpose_rows_f32(src, lds, rows, cols, dst, ldd, mul);
#endif
  transpose_rows_portable(src, lds, rows, cols, dst, ldd, mul);
}

template <class T>
inline void scale_row(const T* x, int64_t n, T a, T* dst) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return scale_row_f32(x, n, a, dst);
#endif
  scale_row_portable(x, n, a, dst);
}

// Σ_j a[j]·b[j] (the backward's rowsum(dO ∘ O)): in order for any T, on
// AVX-512 for float one vector of partial sums, then its lanes.
template <class T>
inline T dot_row(const T* a, const T* b, int64_t n) {
#if defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) {
    __m512 s = _mm512_setzero_ps();
    for (int64_t j = 0; j < n; j += 16) {
      const __mmask16 mk = static_cast<__mmask16>(n - j >= 16 ? 0xFFFFu : (1u << (n - j)) - 1u);
      s = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(mk, a + j), _mm512_maskz_loadu_ps(mk, b + j), s);
    }
    return _mm512_reduce_add_ps(s);
  }
#endif
  T sum = 0;
  for (int64_t j = 0; j < n; ++j) sum += a[j] * b[j];
  return sum;
}

}  // namespace strata::detail::attn

#if defined(STRATA_TILE_KERNELS_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_TILE_KERNELS_DIAG_PUSHED
#endif
