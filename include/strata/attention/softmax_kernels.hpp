#pragma once
/// @file
/// The softmax's kernels of the flash attention passes, on one tile of
/// scores (the passes work in base 2: log2(e) is folded into the scores):
/// @verbatim
///   exp_shift: x[j] = 2^(x[j] - m) over a row (2^-inf = 0), returning the row
///   sum; exp2_shift the same without the sum (the backward's recomputed P);
///   softmax_columns: the forward's online-softmax update over a tile of
///   scores stored keys × queries, one query per vector lane;
///   lse_rows: the log-sum-exp m + log2(l) of each row from its statistics.
/// @endverbatim
/// A portable version for any T, and AVX2/FMA and AVX-512 versions for float
/// (chosen at compile time by core/isa.hpp), each the same instruction
/// sequence whatever the thread count. The products that feed them are in
/// tile_kernels.hpp.
#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>

#include "../core/isa.hpp"

// GCC 12's -Wmaybe-uninitialized inside its own AVX-512 intrinsics: see
// tile_kernels.hpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#define STRATA_SOFTMAX_KERNELS_DIAG_PUSHED 1
#endif
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
#include <immintrin.h>
#endif

namespace strata::detail::attn {

// The online-softmax update over a tile of scores stored transposed,
// st[j·ld + i] = score of query i and key j (i < w, j < nk), one query per
// column: with m_i, l_i the query's running max and sum,
//   m_new = max(m_i, max_j st), shift = m_new (0 while it is -inf: a query
//   with nothing readable yet gets 2^-inf = 0, never -inf - -inf),
//   alpha_i = 2^(m_i - shift), st := 2^(st - shift), l_i = l_i·alpha_i + Σ_j st.
// With tile_max (max_j st of each query, taken by the score product that
// wrote st: gemm_tile's cmax in tile_kernels.hpp), the pass over st for the
// maximum is skipped; the maximum is exact either way, so the bits are the
// same.
// The AVX-512/AVX2 versions do the same per vector of 16 / 8 queries.
template <class T>
inline void softmax_columns_portable(T* st, int64_t ld, int64_t nk, int64_t w, T* m, T* l, T* alpha,
                                     const T* tile_max) {
  const T ninf = -std::numeric_limits<T>::infinity();
  for (int64_t i = 0; i < w; ++i) {
    T mx = m[i];
    if (tile_max) mx = tile_max[i] > mx ? tile_max[i] : mx;
    else
      for (int64_t j = 0; j < nk; ++j) mx = st[j * ld + i] > mx ? st[j * ld + i] : mx;
    T shift = mx == ninf ? T(0) : mx;
    T sum = 0;
    for (int64_t j = 0; j < nk; ++j) {
      T e = std::exp2(st[j * ld + i] - shift);
      st[j * ld + i] = e;
      sum += e;
    }
    alpha[i] = std::exp2(m[i] - shift);
    l[i] = l[i] * alpha[i] + sum;
    m[i] = mx;
  }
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

// 2^x on 16 lanes: 2^n · p(f), n = round(x), |f| <= 1/2, p of degree 6
// (relative error ~2e-7), scaled by 2^n with one vscalefps instead of
// building the exponent field by hand. x <= -125 (so -inf too) gives exactly
// 0 through the zero-mask, which also keeps the results normal: no
// denormals reach the following products. Inputs are <= ~0 here (scores
// minus their max or their log-sum-exp), so there is no upper clamp.
inline __m512 exp2_512(__m512 x) {
  __mmask16 live = _mm512_cmp_ps_mask(x, _mm512_set1_ps(-125.0f), _CMP_GT_OQ);
  __m512 n = _mm512_roundscale_ps(x, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 f = _mm512_sub_ps(x, n);
  __m512 p = _mm512_set1_ps(1.535336188319500e-4f);
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.339887440266574e-3f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(9.618437357674640e-3f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(5.550332471162809e-2f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(2.402264791363012e-1f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(6.931472028550421e-1f));
  p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(1.0f));
  return _mm512_maskz_scalef_ps(live, p, n);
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
  for (float lane : lanes) sum += lane;
  return sum;
}

inline void softmax_columns_f32(float* st, int64_t ld, int64_t nk, int64_t w, float* m, float* l, float* alpha,
                                const float* tile_max) {
  const __m512 ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  for (int64_t i = 0; i < w; i += 16) {
    __mmask16 mk = static_cast<__mmask16>(w - i >= 16 ? 0xFFFFu : (1u << (w - i)) - 1u);
    __m512 mold = _mm512_mask_loadu_ps(ninf, mk, m + i);
    // Two running maxima (max is exact, any order gives the same bits) to
    // halve the dependency chain.
    __m512 mx0 = mold, mx1 = ninf;
    int64_t j = 0;
    if (tile_max) {
      mx1 = _mm512_mask_loadu_ps(ninf, mk, tile_max + i);
      j = nk;
    }
    for (; j + 2 <= nk; j += 2) {
      mx0 = _mm512_max_ps(mx0, _mm512_maskz_loadu_ps(mk, st + j * ld + i));
      mx1 = _mm512_max_ps(mx1, _mm512_maskz_loadu_ps(mk, st + (j + 1) * ld + i));
    }
    if (j < nk) mx0 = _mm512_max_ps(mx0, _mm512_maskz_loadu_ps(mk, st + j * ld + i));
    __m512 mnew = _mm512_max_ps(mx0, mx1);
    __m512 shift = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(mnew, ninf, _CMP_NEQ_OQ), mnew);
    // Four partial sums over j mod 4, combined in a fixed order.
    __m512 s0 = _mm512_setzero_ps(), s1 = s0, s2 = s0, s3 = s0;
    for (j = 0; j + 4 <= nk; j += 4) {
      float* p = st + j * ld + i;
      __m512 e0 = exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, p), shift));
      __m512 e1 = exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, p + ld), shift));
      __m512 e2 = exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, p + 2 * ld), shift));
      __m512 e3 = exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, p + 3 * ld), shift));
      _mm512_mask_storeu_ps(p, mk, e0);
      _mm512_mask_storeu_ps(p + ld, mk, e1);
      _mm512_mask_storeu_ps(p + 2 * ld, mk, e2);
      _mm512_mask_storeu_ps(p + 3 * ld, mk, e3);
      s0 = _mm512_add_ps(s0, e0);
      s1 = _mm512_add_ps(s1, e1);
      s2 = _mm512_add_ps(s2, e2);
      s3 = _mm512_add_ps(s3, e3);
    }
    for (; j < nk; ++j) {
      float* p = st + j * ld + i;
      __m512 e = exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, p), shift));
      _mm512_mask_storeu_ps(p, mk, e);
      s0 = _mm512_add_ps(s0, e);
    }
    __m512 a = exp2_512(_mm512_sub_ps(mold, shift));
    __m512 sum = _mm512_add_ps(_mm512_add_ps(s0, s1), _mm512_add_ps(s2, s3));
    _mm512_mask_storeu_ps(l + i, mk, _mm512_fmadd_ps(_mm512_maskz_loadu_ps(mk, l + i), a, sum));
    _mm512_mask_storeu_ps(m + i, mk, mnew);
    _mm512_mask_storeu_ps(alpha + i, mk, a);
  }
}

// log2 x on 16 lanes for finite x > 0: x = 2^e·m with m in [0.75, 1.5)
// (vgetmantps; vgetexpps gives floor(log2 x), one more where the mantissa
// was halved), then log2 m = 2/ln 2 · atanh t, t = (m - 1)/(m + 1) in
// [-1/7, 1/5], by the odd series of atanh to t^11 (its remainder below 1e-9
// of the result): a few ulp, against libm's scalar call per row.
inline __m512 log2_512(__m512 x) {
  const __m512 one = _mm512_set1_ps(1.0f);
  __m512 m = _mm512_getmant_ps(x, _MM_MANT_NORM_p75_1p5, _MM_MANT_SIGN_src);
  __m512 e = _mm512_getexp_ps(x);
  e = _mm512_mask_add_ps(e, _mm512_cmp_ps_mask(m, one, _CMP_LT_OQ), e, one);
  __m512 t = _mm512_div_ps(_mm512_sub_ps(m, one), _mm512_add_ps(m, one));
  __m512 t2 = _mm512_mul_ps(t, t);
  __m512 p = _mm512_set1_ps(1.0f / 11.0f);  // atanh(t)/t = Σ t^2k / (2k + 1)
  p = _mm512_fmadd_ps(p, t2, _mm512_set1_ps(1.0f / 9.0f));
  p = _mm512_fmadd_ps(p, t2, _mm512_set1_ps(1.0f / 7.0f));
  p = _mm512_fmadd_ps(p, t2, _mm512_set1_ps(1.0f / 5.0f));
  p = _mm512_fmadd_ps(p, t2, _mm512_set1_ps(1.0f / 3.0f));
  p = _mm512_fmadd_ps(p, t2, one);
  return _mm512_fmadd_ps(_mm512_mul_ps(t, p), _mm512_set1_ps(2.8853900817779268f), e);  // 2/ln 2
}

inline void lse_rows_f32(const float* m, const float* l, int64_t n, float* lse) {
  for (int64_t r = 0; r < n; r += 16) {
    __mmask16 mk = static_cast<__mmask16>(n - r >= 16 ? 0xFFFFu : (1u << (n - r)) - 1u);
    __m512 lv = _mm512_mask_loadu_ps(_mm512_set1_ps(1.0f), mk, l + r);
    _mm512_mask_storeu_ps(lse + r, mk, _mm512_add_ps(_mm512_maskz_loadu_ps(mk, m + r), log2_512(lv)));
  }
}

#elif defined(STRATA_ISA_AVX2)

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

// As the AVX-512 version on 8 queries per vector; a tail of fewer than 8
// queries takes the portable loop (the columns are independent).
inline void softmax_columns_f32(float* st, int64_t ld, int64_t nk, int64_t w, float* m, float* l, float* alpha,
                                const float* tile_max) {
  const __m256 ninf = _mm256_set1_ps(-std::numeric_limits<float>::infinity());
  int64_t i = 0;
  for (; i + 8 <= w; i += 8) {
    __m256 mold = _mm256_loadu_ps(m + i), mx0 = mold, mx1 = ninf;
    int64_t j = 0;
    if (tile_max) {
      mx1 = _mm256_loadu_ps(tile_max + i);
      j = nk;
    }
    for (; j + 2 <= nk; j += 2) {
      mx0 = _mm256_max_ps(mx0, _mm256_loadu_ps(st + j * ld + i));
      mx1 = _mm256_max_ps(mx1, _mm256_loadu_ps(st + (j + 1) * ld + i));
    }
    if (j < nk) mx0 = _mm256_max_ps(mx0, _mm256_loadu_ps(st + j * ld + i));
    __m256 mnew = _mm256_max_ps(mx0, mx1);
    __m256 shift = _mm256_and_ps(mnew, _mm256_cmp_ps(mnew, ninf, _CMP_NEQ_OQ));
    __m256 s0 = _mm256_setzero_ps(), s1 = s0;
    for (j = 0; j + 2 <= nk; j += 2) {
      float* p = st + j * ld + i;
      __m256 e0 = exp2_256(_mm256_sub_ps(_mm256_loadu_ps(p), shift));
      __m256 e1 = exp2_256(_mm256_sub_ps(_mm256_loadu_ps(p + ld), shift));
      _mm256_storeu_ps(p, e0);
      _mm256_storeu_ps(p + ld, e1);
      s0 = _mm256_add_ps(s0, e0);
      s1 = _mm256_add_ps(s1, e1);
    }
    if (j < nk) {
      float* p = st + j * ld + i;
      __m256 e = exp2_256(_mm256_sub_ps(_mm256_loadu_ps(p), shift));
      _mm256_storeu_ps(p, e);
      s0 = _mm256_add_ps(s0, e);
    }
    __m256 a = exp2_256(_mm256_sub_ps(mold, shift));
    _mm256_storeu_ps(l + i, _mm256_fmadd_ps(_mm256_loadu_ps(l + i), a, _mm256_add_ps(s0, s1)));
    _mm256_storeu_ps(m + i, mnew);
    _mm256_storeu_ps(alpha + i, a);
  }
  if (i < w) softmax_columns_portable(st + i, ld, nk, w - i, m + i, l + i, alpha + i, tile_max ? tile_max + i : nullptr);
}

#endif

template <class T>
inline void softmax_columns(T* st, int64_t ld, int64_t nk, int64_t w, T* m, T* l, T* alpha,
                            const T* tile_max = nullptr) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return softmax_columns_f32(st, ld, nk, w, m, l, alpha, tile_max);
#endif
  softmax_columns_portable(st, ld, nk, w, m, l, alpha, tile_max);
}

// lse[r] = m[r] + log2(l[r]) for n rows (l > 0): the forward's base-2
// log-sum-exp, which the backward subtracts from its scores.
template <class T>
inline void lse_rows(const T* m, const T* l, int64_t n, T* lse) {
#if defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return lse_rows_f32(m, l, n, lse);
#endif
  for (int64_t r = 0; r < n; ++r) lse[r] = m[r] + std::log2(l[r]);
}

template <class T>
inline T exp_shift(T* x, int64_t n, T m) {
#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) return exp_shift_f32(x, n, m);
#endif
  return exp_shift_portable(x, n, m);
}

// x[j] = 2^(x[j] - m) without the row sum (the backward's recomputed P).
template <class T>
inline void exp2_shift(T* x, int64_t n, T m) {
#if defined(STRATA_ISA_AVX512)
  if constexpr (std::is_same_v<T, float>) {
    __m512 mv = _mm512_set1_ps(m);
    for (int64_t j = 0; j < n; j += 16) {
      __mmask16 mk = static_cast<__mmask16>(n - j >= 16 ? 0xFFFFu : (1u << (n - j)) - 1u);
      _mm512_mask_storeu_ps(x + j, mk, exp2_512(_mm512_sub_ps(_mm512_maskz_loadu_ps(mk, x + j), mv)));
    }
    return;
  }
#endif
  exp_shift(x, n, m);
}

}  // namespace strata::detail::attn

#if defined(STRATA_SOFTMAX_KERNELS_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_SOFTMAX_KERNELS_DIAG_PUSHED
#endif
