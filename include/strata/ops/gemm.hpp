#pragma once
/// @file
/// GEMM, the kernel under matmul, bmm, linear and their backward passes:
/// row-major C[m,n] = alpha·op(A)·op(B) + beta·C.
///
/// fp32 on AVX2/AVX-512 builds runs Strata's own packed, register-blocked
/// micro-kernel (gemm_kernels.hpp) in the BLIS/GotoBLAS loop nest; double,
/// the portable build and matrix-vector shapes run Eigen. gemm_bf16 (bf16
/// operands, fp32 accumulation) runs the same loop nest with the
/// `vdpbf16ps` micro-kernel of gemm_bf16_kernels.hpp on AVX512-BF16. Either
/// way C is cut into blocks whose sizes depend on (m, n, k) only, spread over
/// the threads, and K is never split across threads, so results are bitwise
/// the same for any thread count.
#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <new>
#include <type_traits>
#include <vector>

#include "../core/parallel.hpp"
#include "gemm_bf16_kernels.hpp"
#include "gemm_kernels.hpp"

namespace strata::detail {

// One block of C = alpha·op(A)·op(B) + beta·C, computed by Eigen on the
// calling thread. Pointers are already offset to the block.
template <class T>
void gemm_block(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, T alpha, const T* a, int64_t lda,
                const T* b, int64_t ldb, T beta, T* c, int64_t ldc) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Stride = Eigen::OuterStride<>;
  using ConstMap = Eigen::Map<const Mat, 0, Stride>;
  Eigen::Map<Mat, 0, Stride> C(c, m, n, Stride(ldc));
  // beta == 0 must not read C (it may be uninitialized, even NaN), as in BLAS.
  if (beta == T(0)) C.setZero();
  else if (beta != T(1)) C *= beta;
  if (k == 0 || alpha == T(0)) return;
  if (!trans_a && !trans_b)
    C.noalias() += alpha * ConstMap(a, m, k, Stride(lda)) * ConstMap(b, k, n, Stride(ldb));
  else if (trans_a && !trans_b)
    C.noalias() += alpha * ConstMap(a, k, m, Stride(lda)).transpose() * ConstMap(b, k, n, Stride(ldb));
  else if (!trans_a && trans_b)
    C.noalias() += alpha * ConstMap(a, m, k, Stride(lda)) * ConstMap(b, n, k, Stride(ldb)).transpose();
  else
    C.noalias() +=
        alpha * ConstMap(a, k, m, Stride(lda)).transpose() * ConstMap(b, n, k, Stride(ldb)).transpose();
}

// The M/N split of C into blocks that the threads share.
struct GemmBlocks {
  int64_t bm, bn;
};

inline int64_t gemm_ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }
inline int64_t gemm_round_up(int64_t a, int64_t b) { return gemm_ceil_div(a, b) * b; }

// Blocks of the Eigen path: every element of C is computed by the same Eigen
// call, with the same rounding, whatever the thread count.
inline GemmBlocks eigen_gemm_blocks(int64_t m, int64_t n, int64_t k) {
  constexpr int64_t kSmall = 64 * 64 * 64;
  if (m * n * k < kSmall) return {std::max<int64_t>(m, 1), std::max<int64_t>(n, 1)};
  // Row panels of at most 256 rows, full width up to 1024 columns: big
  // enough that Eigen's packing of B per panel costs little. An even number
  // of panels balances two threads; small-M products are cut into column
  // panels instead, so that there are a few blocks to share.
  int64_t rb = gemm_ceil_div(m, 256);
  if (rb > 1 && rb % 2 == 1) ++rb;
  int64_t cb = n > 1024 ? gemm_ceil_div(n, 512) : 1;
  if (rb * cb < 4 && n >= 256) cb = std::max(cb, std::min(gemm_ceil_div(n, 128), gemm_ceil_div(4, rb)));
  if (rb * cb < 2 && m >= 64) rb = 2;
  int64_t bm = std::min(m, gemm_round_up(gemm_ceil_div(m, rb), 8));
  int64_t bn = std::min(n, gemm_round_up(gemm_ceil_div(n, cb), 8));
  return {std::max<int64_t>(bm, 1), std::max<int64_t>(bn, 1)};
}

#if defined(STRATA_GEMM_PACKED_F32)
namespace gemm_f32 {

// Matrix-vector shapes stay on Eigen's GEMV: a micro-tile would compute 1 of
// its kMR rows or kNR columns.
inline bool use_packed(int64_t m, int64_t n) { return m > 1 && n > 1; }

// Tasks: row blocks of at most kMC rows (whole micro-panels), full width.
// Products of at least kSplitWork multiply-adds get at least two tasks, an
// even number so that two cores share them evenly, cut along the longer
// side of C (a row split packs B once per task, a column split A).
inline GemmBlocks blocks(int64_t m, int64_t n, int64_t k) {
  constexpr int64_t kSplitWork = int64_t{1} << 20;  // ~10 µs on one core: well above a fork/join
  int64_t rb = gemm_ceil_div(m, Isa::kMC), cb = 1;
  if (rb == 1 && m * n * std::max<int64_t>(k, 1) >= kSplitWork) {
    if (m >= n && m >= 2 * kMR) rb = 2;
    else if (n >= 2 * kNR) cb = 2;
    else if (m >= 2 * kMR) rb = 2;
  }
  if (rb > 1 && rb % 2 == 1) ++rb;
  return {std::min(m, gemm_round_up(gemm_ceil_div(m, rb), kMR)), std::min(n, gemm_round_up(gemm_ceil_div(n, cb), kNR))};
}

// Equal blocks of at most `max` (a multiple of `unit`) covering `len`: for K
// the block boundaries, and so the rounding, depend on k only.
inline int64_t block_step(int64_t len, int64_t max, int64_t unit) {
  return gemm_round_up(gemm_ceil_div(len, gemm_ceil_div(len, max)), unit);
}

// Grow-only, 64-byte aligned scratch; one per thread, so packing never
// allocates (or first-touches fresh pages) in the steady state.
class PackBuffer {
 public:
  // nullptr if the memory cannot be had (the caller is inside a parallel region).
  template <class T>
  T* get(int64_t count) noexcept {
    const auto bytes = static_cast<std::size_t>(count) * sizeof(T);
    if (bytes > capacity_) {
      void* p = nullptr;
      if (posix_memalign(&p, 64, bytes) != 0) return nullptr;
      data_.reset(p);
      capacity_ = bytes;
    }
    return static_cast<T*>(data_.get());
  }

 private:
  struct Free {
    void operator()(void* p) const noexcept { std::free(p); }
  };
  std::unique_ptr<void, Free> data_;
  std::size_t capacity_ = 0;
};

struct PackBuffers {
  PackBuffer a, b, c;  // c: a K part's product (split_k)
};
inline PackBuffers& pack_buffers() {
  thread_local PackBuffers buffers;
  return buffers;
}

// What the loop nest below packs and multiplies: a panel holds one Packed
// word per k step (fp32: one float of one k; bf16: a pair of k), and K
// blocks start at multiples of kKUnit.
struct F32Kernel {
  using Packed = float;
  static constexpr int64_t kKC = Isa::kKC;
  static constexpr int64_t kKUnit = 1;
  static constexpr int64_t steps(int64_t kc) { return kc; }
  template <int width>
  static void rows(const float* src, int64_t ld, int64_t count, int64_t kc, float* dst) {
    pack_rows<width>(src, ld, count, kc, dst);
  }
  template <int width>
  static void transpose(const float* src, int64_t ld, int valid, int64_t kc, float* dst) {
    pack_transpose<width>(src, ld, valid, kc, dst);
  }
  static MicroTile tile(int rows, int cols) {
    return rows == kMR && cols == kNR ? &micro_tile<kMR, Isa::kNV> : micro_tile_for(rows, cols > kLanes ? 2 : 1);
  }
};

#if defined(STRATA_GEMM_PACKED_BF16)
struct Bf16Kernel {
  using Packed = gemm_pairs::Pair;
  static constexpr int64_t kKC = gemm_pairs::kKC;
  static constexpr int64_t kKUnit = 2;  // a pair never straddles two K blocks
  static constexpr int64_t steps(int64_t kc) { return gemm_pairs::pairs_of(kc); }
  template <int width, class T>
  static void rows(const T* src, int64_t ld, int64_t count, int64_t kc, Packed* dst) {
    gemm_pairs::pack_rows<width>(src, ld, count, kc, dst);
  }
  template <int width, class T>
  static void transpose(const T* src, int64_t ld, int valid, int64_t kc, Packed* dst) {
    gemm_pairs::pack_transpose<width>(src, ld, valid, kc, dst);
  }
  static gemm_pairs::MicroTile tile(int rows, int cols) {
    return rows == kMR && cols == kNR ? &gemm_pairs::micro_tile<kMR, 2>
                                      : gemm_pairs::micro_tile_for(rows, cols > kLanes ? 2 : 1);
  }
};
#endif

// op(B)[pc.., jc..] (kc×nc) into kNR-column panels at dst, panel j at + j·steps(kc).
template <class K, class TB>
void pack_b_block(bool trans_b, const TB* b, int64_t ldb, int64_t pc, int64_t kc, int64_t jc, int64_t nc,
                  typename K::Packed* dst) noexcept {
  if (trans_b) {
    for (int64_t j = 0; j < nc; j += kNR)
      K::template transpose<kNR>(b + (jc + j) * ldb + pc, ldb, static_cast<int>(std::min<int64_t>(kNR, nc - j)), kc,
                                 dst + j * K::steps(kc));
  } else {
    K::template rows<kNR>(b + pc * ldb + jc, ldb, nc, kc, dst);
  }
}

// One task, C[m×n] with m <= kMC, on the calling thread: the GotoBLAS loop
// nest. Per K block and column block of kNC, op(B) is packed whole (it
// stays in L2) and each A micro-panel (in L1) sweeps it. Each task packs
// its own op(B) blocks: packing a block is also what brings it into this
// core's L2 (one op(B) packed once and shared by the threads measured 5 to
// 10 % slower on 1024³, its blocks then coming from L3; each thread packing
// half of every block into a shared double buffer, with spin barriers, 3 to
// 5 % slower on 1024³ and 2048×128·128×384: half of each block then comes
// from the other core's L2). A panels are packed at the first
// column block and kept for the others; one stored plain is packed just
// before its first use, so the kernel finds it in L1. Returns false when the
// pack buffers cannot be allocated (C is then partly written).
template <class K, class TA, class TB>
bool task(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha, const TA* a, int64_t lda,
          const TB* b, int64_t ldb, float beta, float* c, int64_t ldc) noexcept {
  using P = typename K::Packed;
  const int64_t kc_step = block_step(k, K::kKC, K::kKUnit);
  const int64_t nc_step = block_step(n, Isa::kNC, kNR);
  const int64_t words = K::steps(kc_step);
  PackBuffers& bufs = pack_buffers();
  P* ap = bufs.a.get<P>(gemm_round_up(m, kMR) * words + kPackSlack);
  P* bp = bufs.b.get<P>(gemm_round_up(std::min(n, nc_step), kNR) * words + kPackSlack);
  if (!ap || !bp) return false;
  for (int64_t pc = 0; pc < k; pc += kc_step) {
    const int64_t kc = std::min(kc_step, k - pc), steps = K::steps(kc);
    const float beta_k = pc == 0 ? beta : 1.0f;  // later K blocks add to C
    for (int64_t jc = 0; jc < n; jc += nc_step) {
      const int64_t nc = std::min(nc_step, n - jc);
      pack_b_block<K>(trans_b, b, ldb, pc, kc, jc, nc, bp);
      if (jc == 0 && trans_a) K::template rows<kMR>(a + pc * lda, lda, m, kc, ap);
      for (int64_t i = 0; i < m; i += kMR) {
        const int rows = static_cast<int>(std::min<int64_t>(kMR, m - i));
        P* api = ap + i * steps;
        if (jc == 0 && !trans_a) K::template transpose<kMR>(a + i * lda + pc, lda, rows, kc, api);
        float* ci = c + i * ldc + jc;
        for (int64_t j = 0; j < nc; j += kNR) {
          const int cols = static_cast<int>(std::min<int64_t>(kNR, nc - j));
          K::tile(rows, cols)(steps, api, bp + j * steps, ci + j, ldc, cols, alpha, beta_k);
        }
      }
    }
  }
  return true;
}

// C = beta·C without reading C when beta == 0 (k == 0 or alpha == 0).
inline void scale(int64_t m, int64_t n, float beta, float* c, int64_t ldc) {
  for (int64_t i = 0; i < m; ++i)
    for (int64_t j = 0; j < n; ++j) c[i * ldc + j] = beta == 0.0f ? 0.0f : beta * c[i * ldc + j];
}

// Products much deeper than wide, C at most one task's block (a linear
// layer's weight gradient gᵀ·x: k = the batch's rows, m, n = features), are
// cut along K instead of M or N: each task then reads half of A and of B
// (the rows its core produced in the forward, every pass splitting rows the
// same way) instead of all of one of them. The cut depends on the shape only.
inline bool split_k(int64_t m, int64_t n, int64_t k) {
  constexpr int64_t kSplitWork = int64_t{1} << 21;
  return m <= Isa::kMC && n <= Isa::kNC && k >= 4 * std::max(m, n) && m * n * k >= kSplitWork;
}

// C = alpha·op(A)·op(B) + beta·C as two K parts: the first into C, the
// second into a scratch product added to C afterwards, so the sum is taken
// in the same order whatever the thread count.
template <class K, class TA, class TB>
void gemm_split_k(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha, const TA* a, int64_t lda,
                  const TB* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  const int64_t k0 = gemm_round_up(gemm_ceil_div(k, 2), kLanes);
  const TA* a1 = trans_a ? a + k0 * lda : a + k0;  // op(A) columns k0.., op(B) rows k0..
  const TB* b1 = trans_b ? b + k0 : b + k0 * ldb;
  float* upper = nullptr;  // the second part's product [m, n], in the buffer of the thread that made it
  std::atomic<bool> failed{false};
  parallel_for(2, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      bool ok;
      if (t == 0) {
        ok = task<K>(trans_a, trans_b, m, n, k0, alpha, a, lda, b, ldb, beta, c, ldc);
      } else {
        float* p = pack_buffers().c.get<float>(m * n);
        ok = p && task<K>(trans_a, trans_b, m, n, k - k0, alpha, a1, lda, b1, ldb, 0.0f, p, n);
        upper = p;
      }
      if (!ok) failed.store(true, std::memory_order_relaxed);
    }
  });
  if (failed.load()) throw std::bad_alloc();
  parallel_for(m, std::max<int64_t>(1, 16384 / n), [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i)
      for (int64_t j = 0; j < n; ++j) c[i * ldc + j] += upper[i * n + j];
  });
}

template <class K, class TA, class TB>
void gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha, const TA* a, int64_t lda,
          const TB* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  if (k == 0 || alpha == 0.0f) return scale(m, n, beta, c, ldc);
  if (split_k(m, n, k)) return gemm_split_k<K>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  GemmBlocks bl = blocks(m, n, k);
  int64_t mb = gemm_ceil_div(m, bl.bm), nb = gemm_ceil_div(n, bl.bn);
  std::atomic<bool> failed{false};
  parallel_for(mb * nb, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      int64_t i0 = (t / nb) * bl.bm, j0 = (t % nb) * bl.bn;
      int64_t bm = std::min(bl.bm, m - i0), bn = std::min(bl.bn, n - j0);
      const TA* pa = trans_a ? a + i0 : a + i0 * lda;
      const TB* pb = trans_b ? b + j0 * ldb : b + j0;
      if (!task<K>(trans_a, trans_b, bm, bn, k, alpha, pa, lda, pb, ldb, beta, c + i0 * ldc + j0, ldc))
        failed.store(true, std::memory_order_relaxed);
    }
  });
  if (failed.load()) throw std::bad_alloc();
}

}  // namespace gemm_f32
#endif

// How many tasks gemm<T> splits one product into (matmul_kernel asks, to
// choose between splitting one product and spreading a batch of them over
// the threads).
template <class T>
int64_t gemm_tasks(int64_t m, int64_t n, int64_t k) {
  auto count = [&](GemmBlocks bl) { return gemm_ceil_div(m, bl.bm) * gemm_ceil_div(n, bl.bn); };
#if defined(STRATA_GEMM_PACKED_F32)
  if constexpr (std::is_same_v<T, float>)
    if (gemm_f32::use_packed(m, n)) return gemm_f32::split_k(m, n, k) ? 2 : count(gemm_f32::blocks(m, n, k));
#endif
  return count(eigen_gemm_blocks(m, n, k));
}

// Row-major C[m,n] = alpha·op(A)·op(B) + beta·C. op(A) is m×k: A is stored
// m×k (row stride lda) or, with trans_a, k×m. Likewise op(B) is k×n.
// beta == 0 does not read C. Throws std::bad_alloc if the packing scratch
// cannot be allocated (C is then unspecified).
template <class T>
void gemm(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, T alpha, const T* a, int64_t lda,
          const T* b, int64_t ldb, T beta, T* c, int64_t ldc) {
  if (m <= 0 || n <= 0) return;
#if defined(STRATA_GEMM_PACKED_F32)
  if constexpr (std::is_same_v<T, float>)
    if (gemm_f32::use_packed(m, n))
      return gemm_f32::gemm<gemm_f32::F32Kernel>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
#endif
  GemmBlocks bl = eigen_gemm_blocks(m, n, k);
  int64_t mb = gemm_ceil_div(m, bl.bm), nb = gemm_ceil_div(n, bl.bn);
  parallel_for(mb * nb, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t t = lo; t < hi; ++t) {
      int64_t i0 = (t / nb) * bl.bm, j0 = (t % nb) * bl.bn;
      int64_t bm = std::min(bl.bm, m - i0), bn = std::min(bl.bn, n - j0);
      const T* pa = trans_a ? a + i0 : a + i0 * lda;
      const T* pb = trans_b ? b + j0 * ldb : b + j0;
      gemm_block(trans_a, trans_b, bm, bn, k, alpha, pa, lda, pb, ldb, beta, c + i0 * ldc + j0, ldc);
    }
  });
}

// rows×cols of src (row stride ld), each element rounded to the nearest
// bfloat16 (ties to even) and widened back, stored densely.
template <class T>
std::vector<float> bf16_rounded(const T* src, int64_t rows, int64_t cols, int64_t ld) {
  std::vector<float> out(static_cast<std::size_t>(rows * cols));
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j)
      out[static_cast<std::size_t>(i * cols + j)] =
          static_cast<float>(Eigen::bfloat16(static_cast<float>(src[i * ld + j])));
  return out;
}

// Row-major C[m,n] = alpha·bf16(op(A))·bf16(op(B)) + beta·C in fp32, where
// bf16() rounds each element to the nearest bfloat16, ties to even (exact
// for bfloat16 operands). TA, TB: float or bfloat16. The products of
// rounded elements are exact in fp32; they are summed in fp32.
//
// On AVX512-BF16 (STRATA_GEMM_PACKED_BF16) the operands are rounded while
// packing and multiplied by `vdpbf16ps` in the blocks and thread split of
// the fp32 GEMM (bitwise the same for any thread count). Elsewhere, and for
// matrix-vector shapes, rounded fp32 copies go through gemm<float>: the same
// products, summed one k at a time instead of in pairs, with subnormals kept
// (vdpbf16ps flushes them); both are within the bound of an fp32 sum of k
// exact products. Throws std::bad_alloc as gemm.
template <class TA, class TB>
void gemm_bf16(bool trans_a, bool trans_b, int64_t m, int64_t n, int64_t k, float alpha, const TA* a, int64_t lda,
               const TB* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  static_assert((std::is_same_v<TA, float> || std::is_same_v<TA, Eigen::bfloat16>) &&
                    (std::is_same_v<TB, float> || std::is_same_v<TB, Eigen::bfloat16>),
                "gemm_bf16: operands are float or bfloat16");
  if (m <= 0 || n <= 0) return;
#if defined(STRATA_GEMM_PACKED_BF16)
  if (gemm_f32::use_packed(m, n))
    return gemm_f32::gemm<gemm_f32::Bf16Kernel>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
#endif
  const std::vector<float> ra = trans_a ? bf16_rounded(a, k, m, lda) : bf16_rounded(a, m, k, lda);
  const std::vector<float> rb = trans_b ? bf16_rounded(b, n, k, ldb) : bf16_rounded(b, k, n, ldb);
  gemm<float>(trans_a, trans_b, m, n, k, alpha, ra.data(), trans_a ? m : k, rb.data(), trans_b ? k : n, beta, c, ldc);
}

}  // namespace strata::detail
