#pragma once
/// @file
/// The SIMD pieces of Strata's packed fp32 GEMM (the blocking and threading
/// around them is in gemm.hpp):
///   - an ISA description (vector type, lanes, micro-tile MR×NR, cache blocks);
///   - packing of op(A) into MR-row panels and of op(B) into NR-column panels,
///     for both storage orders and any leading dimension, zero-padded, so the
///     micro-kernel reads one layout;
///   - the register-blocked micro-kernel C[R×NR] = alpha·Ap·Bp + beta·C.
/// Compiled for AVX-512 or AVX2+FMA, as core/isa.hpp selects; the portable
/// build has none of this and runs Eigen instead.
///
/// Every element of C is computed by the same instruction sequence whatever
/// tile, block or thread it falls in: one FMA chain over each K block, in
/// order, then one rounding into C. Edge tiles run the same chain with fewer
/// rows or a masked write-back, never a different summation.
#include <cstdint>
#include <utility>

#include "../core/isa.hpp"

#if defined(STRATA_ISA_AVX2) || defined(STRATA_ISA_AVX512)
#define STRATA_GEMM_PACKED_F32 1
#include <immintrin.h>

// GCC 12 reports -W(maybe-)uninitialized inside its own AVX-512 intrinsics
// (the `__Y = __Y` of _mm512_undefined_ps, GCC bug 105593, fixed in GCC 13).
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#define STRATA_GEMM_KERNELS_DIAG_PUSHED 1
#endif

namespace strata::detail::gemm_f32 {

#if defined(STRATA_ISA_AVX512)

// 14×32 micro-tile: 14 rows × 2 zmm = 28 accumulators, plus 2 registers for
// the B row and 1 for the broadcast A element: 31 of the 32 zmm. Per k step
// that is 16 loads (2 vectors, 14 broadcasts) for 28 FMAs. Measured alone
// (A panel in L1, B streaming from L2) on the Xeon here: 14×32 89–90 % of the
// FMA peak, 8×48 87–89 %, 12×32 85 %, 6×64 83–87 %. NR = 32 also divides the
// widths that matter (64, 128, 384, 1024); 48 would not.
struct Isa {
  using V = __m512;
  static constexpr int kLanes = 16;
  static constexpr int kMR = 14;
  static constexpr int kNV = 2;  // vectors per micro-tile row
  // Cache blocks, for 48 KiB L1D / 2 MiB L2 per core. The A micro-panel
  // (kMR×kKC floats = 21 KiB) stays in L1 while it sweeps the B block; B
  // micro-panels (kKC×32 floats = 48 KiB) stream from L2, where the packed B
  // block (kKC×kNC = 768 KiB) stays for all A panels, next to the A panels
  // kept for the next column block. kMC bounds a task's rows (its A panels,
  // 1.5 MiB at most, come back from L2/L3 once per column block). Of KC 192
  // to 1024 and NC 256 to 1024, 384×512 measured best (by a few %) on 1024³.
  static constexpr int64_t kKC = 384;
  static constexpr int64_t kNC = 512;
  static constexpr int64_t kMC = 1008;

  static V zero() { return _mm512_setzero_ps(); }
  static V load(const float* p) { return _mm512_load_ps(p); }  // packed buffers: 64-byte aligned
  static V broadcast(const float* p) { return _mm512_set1_ps(*p); }
  static V set1(float x) { return _mm512_set1_ps(x); }
  static V fma(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  static V mul(V a, V b) { return _mm512_mul_ps(a, b); }
  static __mmask16 mask(int n) { return n >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << n) - 1u); }
  // First n lanes from p (0 <= n <= 16), zeros after; lanes past n are not read.
  static V load_n(const float* p, int n) { return _mm512_maskz_loadu_ps(mask(n), p); }
  static V loadu(const float* p) { return _mm512_loadu_ps(p); }
  static void storeu(float* p, V v) { _mm512_storeu_ps(p, v); }
  static void store_n(float* p, V v, int n) { _mm512_mask_storeu_ps(p, mask(n), v); }

  // r[i] lane j <- r[j] lane i. Unpacks interleave pairs of rows within each
  // 128-bit lane, then whole 128-bit lanes are moved into place.
  static void transpose(V (&r)[16]) {
    V t[16], u[16];
    for (int i = 0; i < 8; ++i) {
      t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);      // a0 b0 a1 b1 per lane
      t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);  // a2 b2 a3 b3
    }
    // u[4g + c], lane L = rows 4g..4g+3 of column 4L + c.
    for (int g = 0; g < 4; ++g) {
      __m512d lo0 = _mm512_castps_pd(t[4 * g]), hi0 = _mm512_castps_pd(t[4 * g + 1]);
      __m512d lo1 = _mm512_castps_pd(t[4 * g + 2]), hi1 = _mm512_castps_pd(t[4 * g + 3]);
      u[4 * g + 0] = _mm512_castpd_ps(_mm512_unpacklo_pd(lo0, lo1));
      u[4 * g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(lo0, lo1));
      u[4 * g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(hi0, hi1));
      u[4 * g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(hi0, hi1));
    }
    for (int c = 0; c < 4; ++c) {
      V p0 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0x88);       // X0 X2 Y0 Y2
      V p1 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0xDD);       // X1 X3 Y1 Y3
      V p2 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0x88);  // Z0 Z2 Q0 Q2
      V p3 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0xDD);  // Z1 Z3 Q1 Q3
      r[c] = _mm512_shuffle_f32x4(p0, p2, 0x88);
      r[4 + c] = _mm512_shuffle_f32x4(p1, p3, 0x88);
      r[8 + c] = _mm512_shuffle_f32x4(p0, p2, 0xDD);
      r[12 + c] = _mm512_shuffle_f32x4(p1, p3, 0xDD);
    }
  }
};

#else  // AVX2 + FMA

// 6×16 micro-tile: 6 rows × 2 ymm = 12 accumulators, plus 2 for the B row and
// 1 broadcast: 15 of the 16 ymm (the classic Haswell shape).
struct Isa {
  using V = __m256;
  static constexpr int kLanes = 8;
  static constexpr int kMR = 6;
  static constexpr int kNV = 2;
  // For 32 KiB L1D and 256–512 KiB L2: A micro-panel 6×256 floats = 6 KiB in
  // L1, B micro-panel 256×16 = 16 KiB streaming, B block 256×256 = 256 KiB in L2.
  static constexpr int64_t kKC = 256;
  static constexpr int64_t kNC = 256;
  static constexpr int64_t kMC = 1008;

  static V zero() { return _mm256_setzero_ps(); }
  static V load(const float* p) { return _mm256_load_ps(p); }
  static V broadcast(const float* p) { return _mm256_broadcast_ss(p); }
  static V set1(float x) { return _mm256_set1_ps(x); }
  static V fma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  static __m256i mask(int n) {
    alignas(32) static constexpr int32_t ramp[8] = {0, 1, 2, 3, 4, 5, 6, 7};
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_load_si256(reinterpret_cast<const __m256i*>(ramp)));
  }
  static V load_n(const float* p, int n) { return _mm256_maskload_ps(p, mask(n)); }
  static V loadu(const float* p) { return _mm256_loadu_ps(p); }
  static void storeu(float* p, V v) { _mm256_storeu_ps(p, v); }
  static void store_n(float* p, V v, int n) { _mm256_maskstore_ps(p, mask(n), v); }

  static void transpose(V (&r)[8]) {
    V t[8], s[8];
    for (int i = 0; i < 4; ++i) {
      t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);      // a0 b0 a1 b1 | a4 b4 a5 b5
      t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);  // a2 b2 a3 b3 | a6 b6 a7 b7
    }
    for (int h = 0; h < 2; ++h) {  // rows 4h..4h+3
      V* q = t + 4 * h;
      s[4 * h + 0] = _mm256_shuffle_ps(q[0], q[2], 0x44);  // columns 0 | 4
      s[4 * h + 1] = _mm256_shuffle_ps(q[0], q[2], 0xEE);  // 1 | 5
      s[4 * h + 2] = _mm256_shuffle_ps(q[1], q[3], 0x44);  // 2 | 6
      s[4 * h + 3] = _mm256_shuffle_ps(q[1], q[3], 0xEE);  // 3 | 7
    }
    for (int c = 0; c < 4; ++c) {
      r[c] = _mm256_permute2f128_ps(s[c], s[4 + c], 0x20);
      r[4 + c] = _mm256_permute2f128_ps(s[c], s[4 + c], 0x31);
    }
  }
};

#endif

inline constexpr int kMR = Isa::kMR;
inline constexpr int kLanes = Isa::kLanes;
inline constexpr int kNR = Isa::kLanes * Isa::kNV;
// Packing writes whole vectors; a panel narrower than a vector (kMR < kLanes)
// spills into the next one, which is packed after it. Buffers end with this
// much slack for the last panel.
inline constexpr int64_t kPackSlack = kLanes;

// Panels of `width` columns from rows of contiguous runs: column j < count
// of source row p is src[p·ld + j]; panel q (columns q·width ..) goes to
// dst + q·width·kc, its row p at + p·width, zero-padded to a whole panel.
// (op(B) stored plain, op(A) stored transposed.) The source is swept row by
// row, so each read is a sequential run the hardware prefetcher follows;
// a panel per source row would touch a new page (ld apart) every k step.
template <int width>
inline void pack_rows(const float* src, int64_t ld, int64_t count, int64_t kc, float* dst) {
  constexpr int nv = (width + kLanes - 1) / kLanes;
  const int64_t panels = (count + width - 1) / width;
  for (int64_t p = 0; p < kc; ++p, src += ld) {
    for (int64_t q = 0; q < panels; ++q) {
      const float* s = src + q * width;
      float* d = dst + q * width * kc + p * width;
      const int64_t valid = count - q * width;
#pragma GCC unroll 4
      for (int v = 0; v < nv; ++v) {
        int64_t n = valid - v * kLanes;
        n = n < 0 ? 0 : n;
        const float* sv = s + v * kLanes;
        typename Isa::V x = n >= kLanes ? Isa::loadu(sv) : Isa::load_n(sv, static_cast<int>(n));
        // Rows of one panel are adjacent: a whole-vector store past `width`
        // would overwrite the next row, already packed for the last panel row.
        if constexpr (width % kLanes == 0) Isa::storeu(d + v * kLanes, x);
        else Isa::store_n(d + v * kLanes, x, width - v * kLanes < kLanes ? width - v * kLanes : kLanes);
      }
    }
  }
}

// Panel of `width` floats per k step from strided runs (a transpose):
// dst[p·width + j] = src[j·ld + p] for j < valid, 0 for valid <= j < width.
// (op(A) stored plain, op(B) stored transposed.) Square kLanes×kLanes
// blocks of the source are transposed in registers.
template <int width>
inline void pack_transpose(const float* src, int64_t ld, int valid, int64_t kc, float* dst) {
  constexpr int groups = (width + kLanes - 1) / kLanes;
  for (int64_t p0 = 0; p0 < kc; p0 += kLanes) {
    int np = kc - p0 < kLanes ? static_cast<int>(kc - p0) : kLanes;
    for (int g = 0; g < groups; ++g) {
      typename Isa::V r[kLanes];
      for (int j = 0; j < kLanes; ++j) {
        int row = g * kLanes + j;
        if (row >= valid) {
          r[j] = Isa::zero();
        } else {
          const float* s = src + row * ld + p0;
          r[j] = np == kLanes ? Isa::loadu(s) : Isa::load_n(s, np);
        }
      }
      Isa::transpose(r);
      // Ascending p: a store that spills past `width` is overwritten by the next.
      for (int q = 0; q < np; ++q) Isa::storeu(dst + (p0 + q) * width + g * kLanes, r[q]);
    }
  }
}

// C[R×nr] = alpha·acc + beta·C, one rounding per element (beta·C is exact for
// beta = 1); nr <= NV·kLanes columns are written. beta == 0 does not read C.
// The write-back of every packed micro-kernel (fp32 and bf16).
template <int R, int NV>
inline void store_tile(typename Isa::V (&acc)[R][NV], float* c, int64_t ldc, int nr, float alpha, float beta) {
  using V = typename Isa::V;
  const V va = Isa::set1(alpha), vb = Isa::set1(beta);
  const bool full = nr == NV * kLanes;
#pragma GCC unroll 16
  for (int i = 0; i < R; ++i) {
    float* ci = c + i * ldc;
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      float* cv = ci + v * kLanes;
      int n = nr - v * kLanes;
      if (beta == 0.0f) {
        V out = Isa::mul(va, acc[i][v]);
        if (full) Isa::storeu(cv, out);
        else Isa::store_n(cv, out, n);
      } else {
        V old = full ? Isa::loadu(cv) : Isa::load_n(cv, n);
        V out = Isa::fma(va, acc[i][v], Isa::mul(vb, old));
        if (full) Isa::storeu(cv, out);
        else Isa::store_n(cv, out, n);
      }
    }
  }
}

// C is read (or written) only after the k steps: fetching its lines first
// hides the miss behind the FMAs (measured +3 % on 1024³).
template <int R>
inline void prefetch_tile(const float* c, int64_t ldc, int nr) {
#pragma GCC unroll 16
  for (int i = 0; i < R; ++i) {
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(c + i * ldc + nr - 1), _MM_HINT_T0);
  }
}

// C[R×nr] = alpha·Ap·Bp + beta·C, with Ap an kMR-row panel (its first R rows
// used) and Bp an kNR-column panel, kc steps each; nr <= NV·kLanes columns
// are written. beta == 0 does not read C.
template <int R, int NV>
inline void micro_tile(int64_t kc, const float* ap, const float* bp, float* c, int64_t ldc, int nr, float alpha,
                       float beta) {
  using V = typename Isa::V;
  prefetch_tile<R>(c, ldc, nr);
  V acc[R][NV];
#pragma GCC unroll 16
  for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[i][v] = Isa::zero();
  // Unrolled twice: measured 5 % faster than once or four times (14×32, GCC 12).
#pragma GCC unroll 2
  for (int64_t p = 0; p < kc; ++p) {
    V b[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) b[v] = Isa::load(bp + v * kLanes);
#pragma GCC unroll 16
    for (int i = 0; i < R; ++i) {
      V a = Isa::broadcast(ap + i);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[i][v] = Isa::fma(a, b[v], acc[i][v]);
    }
    ap += kMR;
    bp += kNR;
  }
  store_tile<R, NV>(acc, c, ldc, nr, alpha, beta);
}

using MicroTile = void (*)(int64_t, const float*, const float*, float*, int64_t, int, float, float);

// The micro-tile for R rows (1..kMR) and NV vectors per row (1..Isa::kNV).
template <int... Rs>
inline MicroTile micro_tile_for(int r, int nv, std::integer_sequence<int, Rs...>) {
  static constexpr MicroTile one[] = {&micro_tile<Rs + 1, 1>...};
  static constexpr MicroTile two[] = {&micro_tile<Rs + 1, 2>...};
  return nv == 1 ? one[r - 1] : two[r - 1];
}
inline MicroTile micro_tile_for(int r, int nv) {
  return micro_tile_for(r, nv, std::make_integer_sequence<int, kMR>{});
}

}  // namespace strata::detail::gemm_f32

#if defined(STRATA_GEMM_KERNELS_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_GEMM_KERNELS_DIAG_PUSHED
#endif

#endif  // AVX2 || AVX512
