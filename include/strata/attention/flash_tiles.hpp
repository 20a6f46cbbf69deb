#pragma once
/// @file
/// The tile level of flash attention (flash.hpp): what a pass reads
/// (FlashArgs, operands where they lie as HeadView), the per-thread scratch
/// tiles live in, and how each pass multiplies its tiles. ForwardTiles and
/// BackwardTiles run the fp32 tile kernels of tile_kernels.hpp (for bf16
/// without AVX512-BF16, on rounded copies of each tile's operands);
/// Bf16ForwardTiles and Bf16BackwardTiles run the pair kernels of
/// bf16_tiles.hpp, each operand packed into bf16 pairs once. The passes in
/// flash.hpp are written once over these policies.
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "../core/dtype.hpp"
#include "../core/factories.hpp"
#include "../core/parallel.hpp"
#include "../ops/autocast.hpp"
#include "bf16_tiles.hpp"
#include "options.hpp"
#include "tile_kernels.hpp"

namespace strata::detail::attn {

inline constexpr int64_t kTileQ = 64;  // query rows per tile
inline constexpr int64_t kTileK = 64;  // key columns per tile
inline constexpr double kLog2e = 1.4426950408889634;

// Per-thread scratch that outlives the call: tile buffers are reused instead
// of allocated per task, whose fresh pages would cost more on first touch
// than the tile's arithmetic. slot tells apart buffers live at the same time.
template <class T>
T* thread_scratch(int slot, std::size_t n) {
  thread_local std::vector<T> bufs[10];
  std::vector<T>& b = bufs[slot];
  if (b.size() < n) b.resize(n);
  return b.data();
}

// Row n of head (b, h) of a [B, H, N, D] operand starts at
// p + b·sb + h·sh + n·sn, its D features contiguous.
template <class P>
struct HeadView {
  P* p = nullptr;
  int64_t sb = 0, sh = 0, sn = 0;
  P* row(int64_t b, int64_t h, int64_t n) const { return p + b * sb + h * sh + n * sn; }
};

// Keys j0.. (nc <= kTileK of them) of x [.., M, D], row stride ldx, as a
// [D, kTileK] block, zero past nc: the backward's B operand of S = Q·Kᵀ
// and dP = dO·Vᵀ at full vector width. Each task packs the tile it is
// about to use, so the block is made in, and read from, that core's L1.
template <class T>
void pack_key_tile(const T* x, int64_t ldx, int64_t nc, int64_t D, T* dst) {
  transpose_rows(x, ldx, nc, D, dst, kTileK, T(1));
  if (nc < kTileK)
    for (int64_t dd = 0; dd < D; ++dd) std::fill(dst + dd * kTileK + nc, dst + (dd + 1) * kTileK, T(0));
}

// mul·X as a contiguous [B, H, N, D]: the backward's query operand for the
// scores, with the softmax scale and log2(e) folded in as the forward folds
// them into its transposed query tile (the same products, so both passes
// compute the same scores).
template <class T>
Tensor<T> scaled_copy(HeadView<const T> x, const AttnDims& d, T mul) {
  Tensor<T> out = empty<T>(Shape{d.B, d.H, d.N, d.D});
  T* dst = out.data();
  const int64_t N = d.N, D = d.D;
  parallel_for(d.B * d.H, std::max<int64_t>(1, elementwise_grain(out.numel()) / std::max<int64_t>(N * D, 1)),
               [&](int64_t lo, int64_t hi) {
                 for (int64_t bh = lo; bh < hi; ++bh) {
                   const T* src = x.row(bh / d.H, bh % d.H, 0);
                   T* o = dst + bh * N * D;
                   for (int64_t n = 0; n < N; ++n)
                     for (int64_t dd = 0; dd < D; ++dd) o[n * D + dd] = src[n * x.sn + dd] * mul;
                 }
               });
  return out;
}

// Everything a pass reads: the operands where they lie, the bias through
// broadcast strides, the mask plan.
template <class T>
struct FlashArgs {
  const MaskPlan* plan = nullptr;
  T scale = 1;               // the softmax scale (natural units, for dQ and dK)
  T log2e = T(1.4426950408889634);
  T score_mul = 1;           // scale·log2(e), folded into the queries of the scores
  HeadView<const T> q;       // [B,H,N,D]
  HeadView<const T> k;       // [B,Hkv,M,D]
  HeadView<const T> v;
  const T* bias = nullptr;   // null when there is none
  Strides bias_st;
  bool bf16 = false;         // tile products in bf16 with fp32 accumulation (float only)
};

// Operands of one tile product rounded to bf16 and widened back, in this
// thread's scratch (slot 6 or 7): bf16 where the build has no AVX512-BF16
// kernel. rows×cols of src, row stride ld, stored densely.
inline const float* bf16_rounded_tile(int slot, const float* src, int64_t rows, int64_t cols, int64_t ld) {
  float* dst = thread_scratch<float>(slot, static_cast<std::size_t>(std::max<int64_t>(rows * cols, 1)));
  for (int64_t i = 0; i < rows; ++i)
    for (int64_t j = 0; j < cols; ++j) dst[i * cols + j] = static_cast<float>(Eigen::bfloat16(src[i * ld + j]));
  return dst;
}

// C[r×c] (+)= op(A)·B on one tile, A [r×k] (stored k×r with trans_a), B
// [k×c], all with row strides (accumulating into C's rows times row_scale,
// if given; folding C's column maxima into col_max, if given, without
// trans_a): the fp32 tile kernels, on operands rounded
// to bf16 first when a.bf16 (in builds with AVX512-BF16, bf16 passes take
// the pair kernels of bf16_tiles.hpp instead: Bf16ForwardTiles below).
template <class T>
void tile_product(const FlashArgs<T>& a, bool trans_a, int64_t r, int64_t c, int64_t k, const T* x, int64_t lda,
                  const T* y, int64_t ldb, T* cm, int64_t ldc, bool accumulate, const T* row_scale = nullptr,
                  T* col_max = nullptr) {
  if constexpr (std::is_same_v<T, float>) {
    if (a.bf16) {
      x = trans_a ? bf16_rounded_tile(6, x, k, r, lda) : bf16_rounded_tile(6, x, r, k, lda);
      lda = trans_a ? r : k;
      y = bf16_rounded_tile(7, y, k, c, ldb);
      ldb = c;
    }
  }
  if (trans_a) gemm_tile_tn(r, c, k, x, lda, y, ldb, cm, ldc, accumulate, row_scale);
  else gemm_tile(r, c, k, x, lda, y, ldb, cm, ldc, accumulate, row_scale, col_max);
}

// How the forward multiplies a tile, in fp32 (or through rounded copies, in
// bf16 without AVX512-BF16): the query tile is scaled and transposed once
// per task, Sᵀ = K·(scale·log2e·Q)ᵀ reads K where it lies, and O += P·V
// reads Pᵀ through the Aᵀ·B kernel, so nothing is transposed back.
template <class T>
struct ForwardTiles {
  struct Shared {
    explicit Shared(const FlashArgs<T>&) {}
  };
  const FlashArgs<T>& a;
  const int64_t D;
  T* qtr;  // [D][query]

  ForwardTiles(const FlashArgs<T>& args, const Shared&)
      : a(args), D(args.plan->d.D), qtr(thread_scratch<T>(2, static_cast<std::size_t>(D * kTileQ))) {}
  void begin(int64_t b, int64_t h, int64_t i0, int64_t nr) {
    transpose_rows(a.q.row(b, h, i0), a.q.sn, nr, D, qtr, kTileQ, a.score_mul);
  }
  // st [key][query] = Sᵀ of keys j0 .. j0+nc; with tile_max (-inf on
  // entry), also each query's maximum over them
  void scores(int64_t b, int64_t kvh, int64_t j0, int64_t nc, int64_t nr, T* st, T* tile_max) {
    tile_product(a, false, nc, nr, D, a.k.row(b, kvh, j0), a.k.sn, qtr, kTileQ, st, kTileQ, false,
                 static_cast<const T*>(nullptr), tile_max);
  }
  // acc [query][D] = alpha ∘ acc + P·V, P = stᵀ (alpha: the online softmax's
  // rescale of each row), or P·V alone for the task's first tile
  void add_pv(int64_t b, int64_t kvh, int64_t j0, int64_t nc, int64_t nr, const T* st, const T* alpha, T* acc,
              bool accumulate) {
    tile_product(a, true, nr, D, nc, st, kTileQ, a.v.row(b, kvh, j0), a.v.sn, acc, D, accumulate, alpha);
  }
};

#if defined(STRATA_GEMM_PACKED_BF16)
// The forward's tiles in bf16 on AVX512-BF16: per task the scaled query tile
// as feature pairs (the B operand of Sᵀ = K·Qᵀ), per tile the probabilities
// as key pairs (the A operand of O += P·V), and K as rows of feature pairs
// and V as key pairs for the task's KV head, packed by each thread once per
// head it reads in a call (consecutive tasks read the same head). No
// separate packing pass: at GeoLAM's short sequences its barrier would cost
// more than packing a head twice.
struct Bf16ForwardTiles {
  using Pair = bf16::Pair;
  struct Shared {
    uint64_t call;  // tells this call's packed heads from an earlier call's
    explicit Shared(const FlashArgs<float>&) : call(next_call()) {}
  };
  struct PackedHead {
    uint64_t call = 0;
    int64_t head = -1;  // b·Hkv + kvh
  };
  static uint64_t next_call() {
    static std::atomic<uint64_t> calls{0};
    return calls.fetch_add(1, std::memory_order_relaxed) + 1;
  }
  static PackedHead& packed_head() {
    thread_local PackedHead h;
    return h;
  }

  const FlashArgs<float>& a;
  const Shared& s;
  const int64_t D, Dp, M, G, Hkv;
  float* qtr;     // [D][query], fp32
  Pair* qtp;      // [Dp][query]
  Pair* pp;       // [key pair][query]
  Pair* k_rows;   // [M][Dp] of the packed head
  Pair* v_pairs;  // [key pair][D]

  Bf16ForwardTiles(const FlashArgs<float>& args, const Shared& shared)
      : a(args), s(shared), D(args.plan->d.D), Dp(bf16::pairs_of(D)), M(args.plan->d.M), G(args.plan->d.group()),
        Hkv(args.plan->d.Hkv), qtr(thread_scratch<float>(2, static_cast<std::size_t>(D * kTileQ))),
        qtp(thread_scratch<Pair>(0, static_cast<std::size_t>(Dp * kTileQ))),
        pp(thread_scratch<Pair>(1, static_cast<std::size_t>(kTileK / 2 * kTileQ))),
        k_rows(thread_scratch<Pair>(2, static_cast<std::size_t>(M * Dp))),
        v_pairs(thread_scratch<Pair>(3, static_cast<std::size_t>(bf16::pairs_of(M) * D))) {}
  void begin(int64_t b, int64_t h, int64_t i0, int64_t nr) {
    PackedHead& ph = packed_head();
    const int64_t kvh = h / G;
    if (ph.call != s.call || ph.head != b * Hkv + kvh) {
      bf16::row_pairs(a.k.row(b, kvh, 0), a.k.sn, M, D, 1.0f, k_rows, Dp);
      bf16::column_pairs(a.v.row(b, kvh, 0), a.v.sn, M, D, v_pairs, D);
      ph = {s.call, b * Hkv + kvh};
    }
    transpose_rows(a.q.row(b, h, i0), a.q.sn, nr, D, qtr, kTileQ, a.score_mul);
    bf16::column_pairs(qtr, kTileQ, D, nr, qtp, kTileQ);
  }
  void scores(int64_t, int64_t, int64_t j0, int64_t nc, int64_t nr, float* st, float* tile_max) {
    bf16::product(nc, nr, Dp, k_rows + j0 * Dp, Dp, 1, qtp, kTileQ, st, kTileQ, false, nullptr, tile_max);
  }
  void add_pv(int64_t, int64_t, int64_t j0, int64_t nc, int64_t nr, const float* st, const float* alpha, float* acc,
              bool accumulate) {
    bf16::column_pairs(st, kTileQ, nc, nr, pp, kTileQ);
    bf16::product(nr, D, bf16::pairs_of(nc), pp, 1, kTileQ, v_pairs + j0 / 2 * D, D, acc, D, accumulate, alpha);
  }
};
#endif

// How the backward multiplies a (query tile, key tile) pair in fp32 (or
// through rounded copies, in bf16 without AVX512-BF16): the scaled queries
// as one contiguous copy per call, K and V transposed per key tile of a task,
// at the first query tile that reads it (so the blocks are made in, and read
// from, that core's L1), everything else where it lies.
template <class T>
struct BackwardTiles {
  struct Shared {
    Tensor<T> qs;  // scale·log2(e)·Q [B,H,N,D]: the same products as the forward's scores
    explicit Shared(const FlashArgs<T>& a) : qs(scaled_copy(a.q, a.plan->d, a.score_mul)) {}
  };
  const FlashArgs<T>& a;
  const Shared& s;
  const HeadView<const T> go;
  const int64_t D, N;
  T* kt_tile;  // [D][key]
  T* vt_tile;
  const T* k_tile = nullptr;  // the key tile's rows of K, where they lie

  BackwardTiles(const FlashArgs<T>& args, const Shared& shared, HeadView<const T> g)
      : a(args), s(shared), go(g), D(args.plan->d.D), N(args.plan->d.N),
        kt_tile(thread_scratch<T>(2, static_cast<std::size_t>(D * kTileK))),
        vt_tile(thread_scratch<T>(3, static_cast<std::size_t>(D * kTileK))) {}
  template <class Owns>
  void begin_task(int64_t, int64_t, int64_t, const Owns&) {}
  void keys(int64_t b, int64_t kvh, int64_t j0, int64_t nc) {
    k_tile = a.k.row(b, kvh, j0);
    pack_key_tile(k_tile, a.k.sn, nc, D, kt_tile);
    pack_key_tile(a.v.row(b, kvh, j0), a.v.sn, nc, D, vt_tile);
  }
  // p [query][key] = S, dp = dO·Vᵀ, all kTileK columns
  void scores(int64_t b, int64_t h, int64_t i0, int64_t nr, T* p) {
    tile_product(a, false, nr, kTileK, D, s.qs.data() + ((b * a.plan->d.H + h) * N + i0) * D, D, kt_tile, kTileK, p,
                 kTileK, false);
  }
  void grad_probs(int64_t b, int64_t h, int64_t i0, int64_t nr, T* dp) {
    tile_product(a, false, nr, kTileK, D, go.row(b, h, i0), go.sn, vt_tile, kTileK, dp, kTileK, false);
  }
  // dv [key][D] += Pᵀ·dO
  void add_dv(int64_t b, int64_t h, int64_t i0, int64_t nr, int64_t nc, const T* p, T* dv, int64_t ldv) {
    tile_product(a, true, nc, D, nr, p, kTileK, go.row(b, h, i0), go.sn, dv, ldv, true);
  }
  // dq += dS·K, dk += dSᵀ·Q (ds already times the softmax scale)
  void add_dq_dk(int64_t b, int64_t h, int64_t i0, int64_t nr, int64_t nc, const T* ds, T* dq, int64_t ldq, T* dk,
                 int64_t ldk) {
    tile_product(a, false, nr, D, nc, ds, kTileK, k_tile, a.k.sn, dq, ldq, true);
    tile_product(a, true, nc, D, nr, ds, kTileK, a.q.row(b, h, i0), a.q.sn, dk, ldk, true);
  }
};

#if defined(STRATA_GEMM_PACKED_BF16)
// The backward's tiles in bf16 on AVX512-BF16. Per task, for each query tile
// it owns: the scaled queries and dO as rows of feature pairs (the A
// operands of S and dP), dO and Q as query pairs (the B operands of dV and
// dK). Per key tile: Kᵀ and Vᵀ as feature pairs (the B operands of S and
// dP), K as key pairs (dQ's B). Per tile: Pᵀ and dSᵀ as query pairs, dS as
// rows of key pairs.
struct Bf16BackwardTiles {
  using Pair = bf16::Pair;
  struct Shared {
    explicit Shared(const FlashArgs<float>&) {}
  };
  const FlashArgs<float>& a;
  const HeadView<const float> go;
  const int64_t D, Dp;
  Pair *qs_rows, *go_rows, *go_pairs, *q_pairs;  // [N][Dp], [N][Dp], [Np][D], [Np][D]
  Pair *kt_pairs, *vt_pairs, *k_pairs;           // [Dp][key], [Dp][key], [key pair][D]
  Pair *t_pairs, *ds_rows;                       // [query pair][key], [query][key pair]

  Bf16BackwardTiles(const FlashArgs<float>& args, const Shared&, HeadView<const float> g)
      : a(args), go(g), D(args.plan->d.D), Dp(bf16::pairs_of(args.plan->d.D)) {
    const auto n = static_cast<std::size_t>(args.plan->d.N);
    const auto rows = n * static_cast<std::size_t>(Dp), pairs = (n / 2 + 1) * static_cast<std::size_t>(D);
    qs_rows = thread_scratch<Pair>(0, rows);
    go_rows = thread_scratch<Pair>(1, rows);
    go_pairs = thread_scratch<Pair>(2, pairs);
    q_pairs = thread_scratch<Pair>(3, pairs);
    kt_pairs = thread_scratch<Pair>(4, static_cast<std::size_t>(Dp * kTileK));
    vt_pairs = thread_scratch<Pair>(5, static_cast<std::size_t>(Dp * kTileK));
    k_pairs = thread_scratch<Pair>(6, static_cast<std::size_t>(kTileK / 2 * D));
    t_pairs = thread_scratch<Pair>(7, static_cast<std::size_t>(kTileQ / 2 * kTileK));
    ds_rows = thread_scratch<Pair>(8, static_cast<std::size_t>(kTileQ * kTileK / 2));
  }
  template <class Owns>
  void begin_task(int64_t b, int64_t h, int64_t nqt, const Owns& owns) {
    const int64_t N = a.plan->d.N;
    for (int64_t qt = 0; qt < nqt; ++qt) {
      if (!owns(qt)) continue;
      const int64_t i0 = qt * kTileQ, nr = std::min(kTileQ, N - i0);
      bf16::row_pairs(a.q.row(b, h, i0), a.q.sn, nr, D, a.score_mul, qs_rows + i0 * Dp, Dp);
      bf16::row_pairs(go.row(b, h, i0), go.sn, nr, D, 1.0f, go_rows + i0 * Dp, Dp);
      bf16::column_pairs(go.row(b, h, i0), go.sn, nr, D, go_pairs + i0 / 2 * D, D);
      bf16::column_pairs(a.q.row(b, h, i0), a.q.sn, nr, D, q_pairs + i0 / 2 * D, D);
    }
  }
  void keys(int64_t b, int64_t kvh, int64_t j0, int64_t nc) {
    bf16::transposed_pairs(a.k.row(b, kvh, j0), a.k.sn, nc, D, kt_pairs);
    bf16::transposed_pairs(a.v.row(b, kvh, j0), a.v.sn, nc, D, vt_pairs);
    bf16::column_pairs(a.k.row(b, kvh, j0), a.k.sn, nc, D, k_pairs, D);
  }
  void scores(int64_t, int64_t, int64_t i0, int64_t nr, float* p) {
    bf16::product(nr, kTileK, Dp, qs_rows + i0 * Dp, Dp, 1, kt_pairs, kTileK, p, kTileK, false);
  }
  void grad_probs(int64_t, int64_t, int64_t i0, int64_t nr, float* dp) {
    bf16::product(nr, kTileK, Dp, go_rows + i0 * Dp, Dp, 1, vt_pairs, kTileK, dp, kTileK, false);
  }
  void add_dv(int64_t, int64_t, int64_t i0, int64_t nr, int64_t nc, const float* p, float* dv, int64_t ldv) {
    bf16::column_pairs(p, kTileK, nr, nc, t_pairs, kTileK);
    bf16::product(nc, D, bf16::pairs_of(nr), t_pairs, 1, kTileK, go_pairs + i0 / 2 * D, D, dv, ldv, true);
  }
  void add_dq_dk(int64_t, int64_t, int64_t i0, int64_t nr, int64_t nc, const float* ds, float* dq, int64_t ldq,
                 float* dk, int64_t ldk) {
    bf16::row_pairs(ds, kTileK, nr, nc, 1.0f, ds_rows, kTileK / 2);
    bf16::product(nr, D, bf16::pairs_of(nc), ds_rows, kTileK / 2, 1, k_pairs, D, dq, ldq, true);
    bf16::column_pairs(ds, kTileK, nr, nc, t_pairs, kTileK);
    bf16::product(nc, D, bf16::pairs_of(nr), t_pairs, 1, kTileK, q_pairs + i0 / 2 * D, D, dk, ldk, true);
  }
};
#endif

}  // namespace strata::detail::attn
