#pragma once
/// @file
/// The tile kernels of bf16 flash attention on AVX512-BF16: operands as bf16
/// pairs (gemm_bf16_kernels.hpp's 32-bit words holding the elements k and
/// k+1 of a product's inner dimension, rounded to nearest even), made once
/// per operand and read by every tile that needs them, and a tile product
/// C[r×c] (+)= A·B on `vdpbf16ps` with fp32 accumulation.
///
/// The GEMM's own task would pack both operands of every tile product again,
/// as much work as the product itself at flash's 64 × 64 × D tiles; here K
/// and V are packed once per head by each thread that reads it (forward) or
/// per key tile of a task (backward), the queries once per task, and only the
/// probabilities and dS, which change with every tile, are packed per tile
/// (the passes' tile policies in flash_tiles.hpp).
///
/// A is read as pairs at a[i·ri + p·pi] (row i, pair-step p), so one kernel
/// reads rows of adjacent pairs (ri = pairs per row, pi = 1) and columns of
/// row pairs (ri = 1, pi = the row length) alike; B is row-pair major,
/// b[p·ldb + j]. Each element of C is one chain of `vdpbf16ps` over p in
/// order from zero, then added to C when accumulating: the same bits for any
/// tile, block or thread, and for Sᵀ = K·Qᵀ and S = Q·Kᵀ alike (a pair's two
/// products are exact in fp32, so swapping the operands changes nothing).
#include <algorithm>
#include <cstdint>
#include <cstring>

#include "../ops/gemm_bf16_kernels.hpp"
#include "tile_kernels.hpp"

#if defined(STRATA_GEMM_PACKED_BF16)

#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ < 13
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#define STRATA_BF16_TILES_DIAG_PUSHED 1
#endif

namespace strata::detail::attn::bf16 {

using gemm_pairs::Pair;
using gemm_pairs::mask16;
using gemm_pairs::pairs_of;

// dst[i·ldd + p] = (mul·x[i, 2p], mul·x[i, 2p+1]) for i < rows, p < pairs_of(n),
// the element past an odd n zero: each row as pairs of adjacent elements.
inline void row_pairs(const float* x, int64_t ld, int64_t rows, int64_t n, float mul, Pair* dst, int64_t ldd) {
  const __m512 mv = _mm512_set1_ps(mul);
  for (int64_t i = 0; i < rows; ++i) {
    const float* xi = x + i * ld;
    for (int64_t e = 0; e < n; e += 32) {
      const int ne = static_cast<int>(std::min<int64_t>(32, n - e));
      const __m512 x0 = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask16(ne), xi + e), mv);
      const __m512 x1 = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask16(ne - 16), xi + e + 16), mv);
      gemm_pairs::store_pairs_n(dst + i * ldd + e / 2, gemm_pairs::round_two(x0, x1), (ne + 1) / 2);
    }
  }
}

// dst[p·ldd + j] = (x[2p, j], x[2p+1, j]) for p < pairs_of(rows), j < cols,
// the row past an odd `rows` zero: pairs of adjacent rows, column by column.
inline void column_pairs(const float* x, int64_t ld, int64_t rows, int64_t cols, Pair* dst, int64_t ldd) {
  for (int64_t p = 0; 2 * p < rows; ++p) {
    const float* r0 = x + 2 * p * ld;
    const float* r1 = 2 * p + 1 < rows ? r0 + ld : nullptr;
    for (int64_t j = 0; j < cols; j += 16) {
      const int n = static_cast<int>(std::min<int64_t>(16, cols - j));
      gemm_pairs::store_pairs_n(dst + p * ldd + j, gemm_pairs::interleave(r0 + j, r1 ? r1 + j : nullptr, n), n);
    }
  }
}

// dst[p·ldd + j] = (x[j, 2p], x[j, 2p+1]) for j < rows (zero up to ldd's
// 64), p < pairs_of(n): rows of adjacent pairs, transposed. The B operand of
// S = Q·Kᵀ and dP = dO·Vᵀ from one key tile of K or V.
inline void transposed_pairs(const float* x, int64_t ld, int64_t rows, int64_t n, Pair* dst) {
  gemm_pairs::pack_transpose<64>(x, ld, static_cast<int>(rows), n, dst);
}

inline uint32_t load_pair(const Pair* p) {
  uint32_t w;
  std::memcpy(&w, p, sizeof w);
  return w;
}

// C[R × 16·NV] (+)= A·B over `steps` pair-steps, the last vector of each row
// masked to `last`; with cmax, C's column maxima folded into it.
template <int R, int NV>
inline void tile_block(int64_t steps, const Pair* a, int64_t ri, int64_t pi, const Pair* b, int64_t ldb, float* c,
                       int64_t ldc, bool acc, const float* rs, float* cmax, __mmask16 last) {
  __m512 s[R][NV];
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) s[i][v] = _mm512_setzero_ps();
  for (int64_t p = 0; p < steps; ++p) {
    const Pair* bp = b + p * ldb;
    __m512bh bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v)
      bv[v] = reinterpret_cast<__m512bh>(_mm512_maskz_loadu_epi32(v == NV - 1 ? last : __mmask16(0xFFFF), bp + 16 * v));
#pragma GCC unroll 8
    for (int i = 0; i < R; ++i) {
      const __m512bh av = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(load_pair(a + i * ri + p * pi))));
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) s[i][v] = _mm512_dpbf16_ps(s[i][v], av, bv[v]);
    }
  }
#pragma GCC unroll 8
  for (int i = 0; i < R; ++i)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      const __mmask16 m = v == NV - 1 ? last : __mmask16(0xFFFF);
      float* ci = c + i * ldc + 16 * v;
      __m512 x = s[i][v];
      if (acc) {
        const __m512 prior = _mm512_maskz_loadu_ps(m, ci);
        x = rs ? _mm512_fmadd_ps(prior, _mm512_set1_ps(rs[i]), x) : _mm512_add_ps(x, prior);
      }
      _mm512_mask_storeu_ps(ci, m, x);
      s[i][v] = x;
    }
  if (cmax)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      const __mmask16 m = v == NV - 1 ? last : __mmask16(0xFFFF);
      __m512 mx = _mm512_maskz_loadu_ps(m, cmax + 16 * v);
#pragma GCC unroll 8
      for (int i = 0; i < R; ++i) mx = _mm512_max_ps(mx, s[i][v]);
      _mm512_mask_storeu_ps(cmax + 16 * v, m, mx);
    }
}

// R rows of C, all c columns: blocks of 64 (24 accumulators with R = 6, four
// B vectors and the broadcast: 29 of the 32 registers), then one narrower.
template <int R>
inline void tile_rows(int64_t c, int64_t steps, const Pair* a, int64_t ri, int64_t pi, const Pair* b, int64_t ldb,
                      float* cm, int64_t ldc, bool acc, const float* rs, float* cmax) {
  auto mx = [cmax](int64_t j) { return cmax ? cmax + j : nullptr; };
  int64_t j = 0;
  for (; j + 64 <= c; j += 64)
    tile_block<R, 4>(steps, a, ri, pi, b + j, ldb, cm + j, ldc, acc, rs, mx(j), __mmask16(0xFFFF));
  const int64_t rest = c - j;
  if (rest == 0) return;
  const __mmask16 last = mask16(static_cast<int>(rest - 16 * ((rest - 1) / 16)));
  switch ((rest + 15) / 16) {
    case 1: tile_block<R, 1>(steps, a, ri, pi, b + j, ldb, cm + j, ldc, acc, rs, mx(j), last); break;
    case 2: tile_block<R, 2>(steps, a, ri, pi, b + j, ldb, cm + j, ldc, acc, rs, mx(j), last); break;
    case 3: tile_block<R, 3>(steps, a, ri, pi, b + j, ldb, cm + j, ldc, acc, rs, mx(j), last); break;
    default: tile_block<R, 4>(steps, a, ri, pi, b + j, ldb, cm + j, ldc, acc, rs, mx(j), last); break;
  }
}

/// C[r×c] (+)= A·B: A's pair (i, p) at a[i·ri + p·pi], B's pair (p, j) at
/// b[p·ldb + j], `steps` pair-steps, C fp32 with row stride ldc; accumulating
/// with row scales rs (or null), C[i] = rs[i]·C[i] + (A·B)[i] in one rounding;
/// with cmax, cmax[j] = max(cmax[j], max_i C[i][j]) (the forward's scores).
inline void product(int64_t r, int64_t c, int64_t steps, const Pair* a, int64_t ri, int64_t pi, const Pair* b,
                    int64_t ldb, float* cm, int64_t ldc, bool acc, const float* rs = nullptr,
                    float* cmax = nullptr) {
  for_row_blocks(r, [&](int64_t i, auto rows) {
    tile_rows<decltype(rows)::value>(c, steps, a + i * ri, ri, pi, b, ldb, cm + i * ldc, ldc, acc, rs ? rs + i : nullptr,
                                     cmax);
  });
}

}  // namespace strata::detail::attn::bf16

#if defined(STRATA_BF16_TILES_DIAG_PUSHED)
#pragma GCC diagnostic pop
#undef STRATA_BF16_TILES_DIAG_PUSHED
#endif

#endif  // STRATA_GEMM_PACKED_BF16
