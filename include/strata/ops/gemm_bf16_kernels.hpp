#pragma once
/// @file
/// The SIMD pieces of Strata's bf16 GEMM on AVX512-BF16 (the loop nest and
/// the threads are gemm.hpp's, shared with fp32):
///   - packing of op(A) and op(B), stored as float or bfloat16, into the
///     micro-kernel's panels of bf16 pairs: one 32-bit word holds the
///     elements k and k+1 of one row of op(A) (or column of op(B)), even k in
///     the low half, rounded to nearest even while packing;
///   - the micro-kernel C[R×NR] = alpha·Ap·Bp + beta·C on `vdpbf16ps`, which
///     adds the two products of a pair into an fp32 lane: twice the
///     multiply-adds of an fp32 FMA per instruction.
/// The micro-tile (14×32 on AVX-512) and the write-back are those of
/// gemm_kernels.hpp: the same registers, accumulators and block structure,
/// with K consumed two at a time.
///
/// Each element of C is one chain of `vdpbf16ps` over each K block, in pair
/// order, whatever tile, block or thread it falls in. The instruction treats
/// bf16 subnormal inputs as zero and flushes subnormal results (it ignores
/// MXCSR); the rounding of fp32 operands to bf16 does not flush.
#include <cstdint>
#include <utility>

#include "gemm_kernels.hpp"

#if defined(STRATA_GEMM_PACKED_F32) && defined(STRATA_ISA_AVX512) && defined(__AVX512BF16__)
#define STRATA_GEMM_PACKED_BF16 1
#include <Eigen/Core>

#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#define STRATA_GEMM_BF16_DIAG_PUSHED 1
#endif

namespace strata::detail::gemm_pairs {

using gemm_f32::Isa;
using gemm_f32::kLanes;
using gemm_f32::kMR;
using gemm_f32::kNR;

/// Two bf16 of consecutive k, the even one in the low half.
using Pair = uint32_t;

// K elements per block: twice fp32's, so that a panel takes the same bytes
// (an A micro-panel 14 × 384 pairs = 21 KiB in L1, a B block 768 KiB in L2).
inline constexpr int64_t kKC = 2 * Isa::kKC;

inline __mmask16 mask16(int n) { return n >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << (n < 0 ? 0 : n)) - 1u); }
inline __mmask32 mask32(int n) { return n >= 32 ? __mmask32(0xFFFFFFFFu) : __mmask32((1u << (n < 0 ? 0 : n)) - 1u); }

// 32 bf16: x0's 16 floats, rounded to nearest even, in the low half, x1's in the high half.
inline __m512i round_two(__m512 x0, __m512 x1) { return reinterpret_cast<__m512i>(_mm512_cvtne2ps_pbh(x1, x0)); }

// 16 pairs (r0[j], r1[j]) for j < n (n <= 16), zeros after; r1 == nullptr
// (past the end of K) pairs r0 with zeros. Lanes past n are not read.
inline __m512i interleave(const float* r0, const float* r1, int n) {
  const __mmask16 m = mask16(n);
  const __m512 x0 = _mm512_maskz_loadu_ps(m, r0);
  const __m512 x1 = r1 ? _mm512_maskz_loadu_ps(m, r1) : _mm512_setzero_ps();
  // Word 2j from word j (x0's half), word 2j+1 from word 16+j (x1's).
  const __m512i idx = _mm512_set_epi16(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21,
                                       5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  return _mm512_permutexvar_epi16(idx, round_two(x0, x1));
}
inline __m512i interleave(const Eigen::bfloat16* r0, const Eigen::bfloat16* r1, int n) {
  const __mmask16 m = mask16(n);
  const __m256i x0 = _mm256_maskz_loadu_epi16(m, r0);
  const __m256i x1 = r1 ? _mm256_maskz_loadu_epi16(m, r1) : _mm256_setzero_si256();
  const __m512i idx = _mm512_set_epi16(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21,
                                       5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  return _mm512_permutexvar_epi16(idx, _mm512_inserti64x4(_mm512_castsi256_si512(x0), x1, 1));
}

// 16 pairs (s[2j], s[2j+1]) from the first n <= 32 elements of s, zeros after.
inline __m512i adjacent(const float* s, int n) {
  const __m512 x0 = _mm512_maskz_loadu_ps(mask16(n), s);
  const __m512 x1 = _mm512_maskz_loadu_ps(mask16(n - 16), s + 16);
  return round_two(x0, x1);
}
inline __m512i adjacent(const Eigen::bfloat16* s, int n) { return _mm512_maskz_loadu_epi16(mask32(n), s); }

inline void store_pairs(Pair* d, __m512i x) { _mm512_storeu_si512(d, x); }
inline void store_pairs_n(Pair* d, __m512i x, int n) { _mm512_mask_storeu_epi32(d, mask16(n), x); }

/// Pair-steps of a K block of kc elements.
inline constexpr int64_t pairs_of(int64_t kc) { return (kc + 1) / 2; }

// Panels of `width` columns from rows of contiguous runs, as
// gemm_f32::pack_rows, two source rows (k, k+1) per pair-step: column j <
// count of rows 2p and 2p+1 goes to pair p; panel q at dst + q·width·P (P =
// pairs_of(kc)), its pair-step p at + p·width, zero-padded. (op(B) stored
// plain, op(A) stored transposed.)
template <int width, class T>
inline void pack_rows(const T* src, int64_t ld, int64_t count, int64_t kc, Pair* dst) {
  constexpr int nv = (width + kLanes - 1) / kLanes;
  const int64_t panels = (count + width - 1) / width, P = pairs_of(kc);
  for (int64_t p = 0; p < P; ++p) {
    const T* r0 = src + 2 * p * ld;
    const T* r1 = 2 * p + 1 < kc ? r0 + ld : nullptr;
    for (int64_t q = 0; q < panels; ++q) {
      Pair* d = dst + q * width * P + p * width;
      const int64_t valid = count - q * width;
#pragma GCC unroll 4
      for (int v = 0; v < nv; ++v) {
        int64_t n = valid - v * kLanes;
        n = n < 0 ? 0 : (n > kLanes ? kLanes : n);
        const int64_t off = q * width + v * kLanes;
        __m512i x = interleave(r0 + off, r1 ? r1 + off : nullptr, static_cast<int>(n));
        if constexpr (width % kLanes == 0) store_pairs(d + v * kLanes, x);
        else store_pairs_n(d + v * kLanes, x, width - v * kLanes < kLanes ? width - v * kLanes : kLanes);
      }
    }
  }
}

// A panel of `width` pairs per pair-step from strided runs (a transpose), as
// gemm_f32::pack_transpose: dst[p·width + j] = (src[j·ld + 2p], src[j·ld +
// 2p + 1]) for j < valid, zeros for valid <= j < width and past kc. (op(A)
// stored plain, op(B) stored transposed.) A pair is one 32-bit lane, so the
// fp32 register transpose moves pairs whole.
template <int width, class T>
inline void pack_transpose(const T* src, int64_t ld, int valid, int64_t kc, Pair* dst) {
  constexpr int groups = (width + kLanes - 1) / kLanes;
  const int64_t P = pairs_of(kc);
  for (int64_t p0 = 0; p0 < P; p0 += kLanes) {
    const int np = P - p0 < kLanes ? static_cast<int>(P - p0) : kLanes;
    const int ne = kc - 2 * p0 < 2 * kLanes ? static_cast<int>(kc - 2 * p0) : 2 * kLanes;  // elements of this step
    for (int g = 0; g < groups; ++g) {
      __m512 r[kLanes];
      for (int j = 0; j < kLanes; ++j) {
        const int row = g * kLanes + j;
        r[j] = row < valid ? _mm512_castsi512_ps(adjacent(src + row * ld + 2 * p0, ne)) : _mm512_setzero_ps();
      }
      Isa::transpose(r);
      // Ascending p: a store that spills past `width` is overwritten by the next.
      for (int q = 0; q < np; ++q) store_pairs(dst + (p0 + q) * width + g * kLanes, _mm512_castps_si512(r[q]));
    }
  }
}

// C[R×nr] = alpha·Ap·Bp + beta·C over P pair-steps, with Ap a kMR-pair panel
// (its first R rows used) and Bp a kNR-pair panel; nr <= NV·kLanes columns
// are written. beta == 0 does not read C.
template <int R, int NV>
inline void micro_tile(int64_t P, const Pair* ap, const Pair* bp, float* c, int64_t ldc, int nr, float alpha,
                       float beta) {
  gemm_f32::prefetch_tile<R>(c, ldc, nr);
  __m512 acc[R][NV];
#pragma GCC unroll 16
  for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_setzero_ps();
#pragma GCC unroll 2
  for (int64_t p = 0; p < P; ++p) {
    __m512bh b[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) b[v] = reinterpret_cast<__m512bh>(_mm512_load_si512(bp + v * kLanes));
#pragma GCC unroll 16
    for (int i = 0; i < R; ++i) {
      const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(ap[i])));
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = _mm512_dpbf16_ps(acc[i][v], a, b[v]);
    }
    ap += kMR;
    bp += kNR;
  }
  gemm_f32::store_tile<R, NV>(acc, c, ldc, nr, alpha, beta);
}

using MicroTile = void (*)(int64_t, const Pair*, const Pair*, float*, int64_t, int, float, float);

template <int... Rs>
inline MicroTile micro_tile_for(int r, int nv, std::integer_sequence<int, Rs...>) {
  static constexpr MicroTile one[] = {&micro_tile<Rs + 1, 1>...};
  static constexpr MicroTile two[] = {&micro_tile<Rs + 1, 2>...};
  return nv == 1 ? one[r - 1] : two[r - 1];
}
// The micro-tile for R rows (1..kMR) and NV vectors per row (1..2).
inline MicroTile micro_tile_for(int r, int nv) {
  return micro_tile_for(r, nv, std::make_integer_sequence<int, kMR>{});
}

}  // namespace strata::detail::gemm_pairs

#if defined(STRATA_GEMM_BF16_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_GEMM_BF16_DIAG_PUSHED
#endif

#endif  // AVX512 with BF16
