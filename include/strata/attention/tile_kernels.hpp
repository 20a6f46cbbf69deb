#pragma once
// The two inner kernels of the flash attention passes, on one tile:
//   gemm_tile: C[r×c] (+)= A[r×k]·B[k×c], all row-major, r, c, k <= a few hundred;
//   exp_shift: x[j] = 2^(x[j] - m) over a row (2^-inf = 0), returning the row sum
//   (the passes work in base 2: log2(e) is folded into the scores).
// A portable version for any T, and register-blocked AVX2/FMA and AVX-512
// versions for float (chosen at compile time by core/isa.hpp). Each output
// element is computed by the same instruction sequence whatever the thread
// count, so results only depend on the build.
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
                               int64_t ldb, T* cm, int64_t ldc, bool accumulate) {
  for (int64_t i = 0; i < r; ++i) {
    T* ci = cm + i * ldc;
    if (!accumulate)
      for (int64_t j = 0; j < c; ++j) ci[j] = T(0);
    for (int64_t p = 0; p < k; ++p) {
      T av = trans_a ? a[p * lda + i] : a[i * lda + p];
      const T* bp = b + p * ldb;
      for (int64_t j = 0; j < c; ++j) ci[j] += av * bp[j];
    }
  }
}

template <class T>
inline T row_max_portable(const T* x, int64_t n) {
  T m = -std::numeric_limits<T>::infinity();
  for (int64_t j = 0; j < n; ++j) m = x[j] > m ? x[j] : m;
  return m;
}

template <class T>
inline T exp_shift_portable(T* x, int64_t n, T m) {
  T sum = 0;
  for (int64_t j = 0; j < n; ++j) {
    x[j] = std::exp2(x[j] - m);
    sum += x[j];
  }
  return sum;
}

#if defined(STRATA_ISA_AVX512)

// R rows × 32 columns (two zmm per row): 2R accumulators, R <= 6 leaves room
// for the B loads and the broadcast.
template <int R, bool TA>
inline void mk32(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc) {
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
      c0[i] = _mm512_add_ps(c0[i], _mm512_loadu_ps(ci));
      c1[i] = _mm512_add_ps(c1[i], _mm512_loadu_ps(ci + 16));
    }
    _mm512_storeu_ps(ci, c0[i]);
    _mm512_storeu_ps(ci + 16, c1[i]);
  }
}

// R rows × 16 columns, masked to `w` <= 16 columns.
template <int R, bool TA>
inline void mk16m(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                  int w) {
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
    if (acc) c0[i] = _mm512_add_ps(c0[i], _mm512_maskz_loadu_ps(mk, ci));
    _mm512_mask_storeu_ps(ci, mk, c0[i]);
  }
}

template <int R, bool TA>
inline void gemm_rows(int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* cm,
                      int64_t ldc, bool acc) {
  int64_t j = 0;
  for (; j + 32 <= c; j += 32) mk32<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc);
  for (; j < c; j += 16) mk16m<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, static_cast<int>(std::min<int64_t>(16, c - j)));
}


// 2^x on 16 lanes: 2^n · p(f), n = round(x), |f| <= 1/2, p of degree 6
// (relative error ~2e-7). x <= -127, -inf and NaN give exactly 0: n = -127
// makes the exponent field 0. Inputs are <= ~0 here (scores minus their max
// or their log-sum-exp), so there is no upper clamp.
inline __m512 exp2_512(__m512 x) {
  x = _mm512_max_ps(x, _mm512_set1_ps(-127.0f));
  __m512 n = _mm512_roundscale_ps(x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 f = _mm512_sub_ps(x, n);
  __m512 p = _mm512_set1_ps(1.535336188319500e-4f);
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.339887440266574e-3f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(9.618437357674640e-3f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(5.550332471162809e-2f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(2.402264791363012e-1f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(6.931472028550421e-1f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.0f));
  __m512i e = _mm512_slli_epi32(_mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127)), 23);
  return _mm512_mul_ps(p, _mm512_castsi512_ps(e));
}

inline float row_max_f32(const float* x, int64_t n) {
  __m512 m = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) m = _mm512_max_ps(m, _mm512_loadu_ps(x + j));
  // Through memory: GCC 12's _mm512_reduce_max_ps trips -Wuninitialized.
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, m);
  float r = lanes[0];
  for (int i = 1; i < 16; ++i) r = lanes[i] > r ? lanes[i] : r;
  for (; j < n; ++j) r = x[j] > r ? x[j] : r;
  return r;
}

inline float exp_shift_f32(float* x, int64_t n, float m) {
  __m512 mv = _mm512_set1_ps(m), s = _mm512_setzero_ps();
  int64_t j = 0;
  for (; j + 16 <= n; j += 16) {
    __m512 e = exp2_512(_mm512_sub_ps(_mm512_loadu_ps(x + j), mv));
    _mm512_storeu_ps(x + j, e);
    s = _mm512_add_ps(s, e);
  }
  if (j < n) {
    __mmask16 mk = static_cast<__mmask16>((1u << (n - j)) - 1u);
    __m512 e = _mm512_maskz_mov_ps(mk, exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, x + j), mv)));
    _mm512_mask_storeu_ps(x + j, mk, e);
    s = _mm512_add_ps(s, e);
  }
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, s);
  float sum = 0;
  for (float x : lanes) sum += x;
  return sum;
}

#elif defined(STRATA_ISA_AVX2)

// R rows × 16 columns (two ymm per row): 2R accumulators; R <= 6 keeps the
// 12 accumulators, two B vectors and the broadcast in the 16 registers.
template <int R, bool TA>
inline void mk16(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc) {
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
      c0[i] = _mm256_add_ps(c0[i], _mm256_loadu_ps(ci));
      c1[i] = _mm256_add_ps(c1[i], _mm256_loadu_ps(ci + 8));
    }
    _mm256_storeu_ps(ci, c0[i]);
    _mm256_storeu_ps(ci + 8, c1[i]);
  }
}

inline __m256i lane_mask8(int w) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(w), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// R rows × 8 columns, masked to `w` <= 8 columns.
template <int R, bool TA>
inline void mk8m(int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* c, int64_t ldc, bool acc,
                 int w) {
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
    if (acc) c0[i] = _mm256_add_ps(c0[i], _mm256_maskload_ps(ci, mk));
    _mm256_maskstore_ps(ci, mk, c0[i]);
  }
}

template <int R, bool TA>
inline void gemm_rows(int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb, float* cm,
                      int64_t ldc, bool acc) {
  int64_t j = 0;
  for (; j + 16 <= c; j += 16) mk16<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc);
  for (; j < c; j += 8) mk8m<R, TA>(k, a, lda, b + j, ldb, cm + j, ldc, acc, static_cast<int>(std::min<int64_t>(8, c - j)));
}


// 2^x on 8 lanes, as exp2_512.
inline __m256 exp2_256(__m256 x) {
  x = _mm256_max_ps(x, _mm256_set1_ps(-127.0f));
  __m256 n = _mm256_round_ps(x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m256 f = _mm256_sub_ps(x, n);
  __m256 p = _mm256_set1_ps(1.535336188319500e-4f);
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(1.339887440266574e-3f));
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(9.618437357674640e-3f));
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(5.550332471162809e-2f));
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(2.402264791363012e-1f));
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(6.931472028550421e-1f));
  p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(1.0f));
  __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(e));
}

inline float row_max_f32(const float* x, int64_t n) {
  __m256 m = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
  int64_t j = 0;
  for (; j + 8 <= n; j += 8) m = _mm256_max_ps(m, _mm256_loadu_ps(x + j));
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, m);
  float r = lanes[0];
  for (int i = 1; i < 8; ++i) r = lanes[i] > r ? lanes[i] : r;
  for (; j < n; ++j) r = x[j] > r ? x[j] : r;
  return r;
}

inline float exp_shift_f32(float* x, int64_t n, float m) {
  __m256 mv = _mm256_set1_ps(m), s = _mm256_setzero_ps();
  int64_t j = 0;
  for (; j + 8 <= n; j += 8) {
    __m256 e = exp2_256(_mm256_sub_ps(_mm256_loadu_ps(x + j), mv));
    _mm256_storeu_ps(x + j, e);
    s = _mm256_add_ps(s, e);
  }
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, s);
  float sum = ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]));
  for (; j < n; ++j) {
    x[j] = std::exp2(x[j] - m);
    sum += x[j];
  }
  return sum;
}

#endif

#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
// C[r,c] (+)= op(A)·B in blocks of 6 rows, each through the ISA's gemm_rows.
template <bool TA>
inline void gemm_tile_f32(int64_t r, int64_t c, int64_t k, const float* a, int64_t lda, const float* b, int64_t ldb,
                          float* cm, int64_t ldc, bool accumulate) {
  // Row block i starts at A row i: a + i·lda, or with TA column i: a + i.
  auto at = [&](int64_t i) { return TA ? a + i : a + i * lda; };
  int64_t i = 0;
  for (; i + 6 <= r; i += 6) gemm_rows<6, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate);
  switch (r - i) {
    case 5: gemm_rows<5, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate); break;
    case 4: gemm_rows<4, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate); break;
    case 3: gemm_rows<3, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate); break;
    case 2: gemm_rows<2, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate); break;
    case 1: gemm_rows<1, TA>(c, k, at(i), lda, b, ldb, cm + i * ldc, ldc, accumulate); break;
    default: break;
  }
}
#endif

// C[r×c] (+)= A[r×k]·B[k×c]
template <class T>
inline void gemm_tile(int64_t r, int64_t c, int64_t k, const T* a, int64_t lda, const T* b, int64_t ldb, T* cm,
                      int64_t ldc, bool accumulate) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return gemm_tile_f32<false>(r, c, k, a, lda, b, ldb, cm, ldc, accumulate);
#endif
  gemm_tile_portable(false, r, c, k, a, lda, b, ldb, cm, ldc, accumulate);
}

// C[r×c] (+)= Aᵀ·B with A stored k×r (row stride lda): the dK, dV products
// without transposing the tile first.
template <class T>
inline void gemm_tile_tn(int64_t r, int64_t c, int64_t k, const T* a, int64_t lda, const T* b, int64_t ldb, T* cm,
                         int64_t ldc, bool accumulate) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return gemm_tile_f32<true>(r, c, k, a, lda, b, ldb, cm, ldc, accumulate);
#endif
  gemm_tile_portable(true, r, c, k, a, lda, b, ldb, cm, ldc, accumulate);
}

template <class T>
inline T row_max(const T* x, int64_t n) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return row_max_f32(x, n);
#endif
  return row_max_portable(x, n);
}

template <class T>
inline T exp_shift(T* x, int64_t n, T m) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return exp_shift_f32(x, n, m);
#endif
  return exp_shift_portable(x, n, m);
}

}  // namespace strata::detail::attn

#if defined(STRATA_TILE_KERNELS_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_TILE_KERNELS_DIAG_PUSHED
#endif
