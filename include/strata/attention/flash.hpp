#pragma once
/// @file
/// Flash attention (FlashAttention-2 style), forward and backward side by side.
///
/// Forward: per (batch, head, query tile of kTileQ rows), an online softmax
/// over key tiles of kTileK columns: running row max m, row sum l and the
/// unnormalized output; the [N,M] scores never exist. It saves the log-sum-exp
/// L = m + log l per row, O(N) memory. Both passes work in base 2 (log2(e) is
/// folded into the scaled queries and the bias, and exp2 is cheaper than exp);
/// the probabilities are the same.
///
/// Backward: recomputes P = exp(S - L) tile by tile, with
/// dS = P ∘ (dP - rowsum(dO ∘ O)), dQ += dS·K, dK += dSᵀ·Q, dV += Pᵀ·dO.
/// Work is cut into tasks (batch, head, chunk of query tiles), the chunk count
/// depending on the shape only. A task owns its rows of dQ and accumulates dK,
/// dV into its KV head's rows (when it is the head's only task) or into
/// private partial buffers, which are then summed in a fixed order (chunks,
/// then the query heads of a KV head): results are bitwise the same for any
/// thread count.
///
/// Tiles that a mask removes entirely (causal, key padding, group) are skipped
/// in both passes; AttentionStats counts them for the forward.
///
/// Under bf16 autocast (ops/autocast.hpp) the seven tile products (Q·Kᵀ and
/// P·V forward; Q·Kᵀ, dO·Vᵀ, Pᵀ·dO, dS·K, dSᵀ·Q backward) take their operands
/// rounded to bf16 and accumulate in fp32: on AVX512-BF16 through the pair
/// kernels of bf16_tiles.hpp, each operand packed once where the fp32 pass
/// reads it in place (Bf16ForwardTiles, Bf16BackwardTiles), elsewhere through
/// rounded copies and the fp32 kernels. The softmax, its statistics, the
/// log-sum-exp, dS and every accumulator stay fp32. The two passes differ
/// only in how they multiply a tile (ForwardTiles, BackwardTiles).
///
/// Operands are read where they lie (HeadView): a head's rows need only be
/// contiguous, so the [B,H,N,D] transposes of [B,N,H,D] projections and the
/// heads inside a packed [B,N,(H+2·Hkv)·D] projection cost no copy. Two ops
/// share the passes: attention_flash on q, k, v tensors, and
/// attention_flash_packed on one packed projection, whose backward writes a
/// single gradient for it (FlashAttention's qkv-packed form): no split, no
/// head merge, no scattered slice gradients.
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/factories.hpp"
#include "../core/parallel.hpp"
#include "../ops/autocast.hpp"
#include "../ops/gemm.hpp"
#include "../ops/tensor_ops.hpp"
#include "../ops/reduce.hpp"
#include "bf16_tiles.hpp"
#include "options.hpp"
#include "tile_kernels.hpp"

namespace strata::detail::attn {

inline constexpr int64_t kTileQ = 64;  // query rows per tile
inline constexpr int64_t kTileK = 64;  // key columns per tile
inline constexpr double kLog2e = 1.4426950408889634;

inline int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }

// Query tiles in the order 0, n-1, 1, n-2, ...: under a causal mask any
// contiguous run of tasks then holds cheap and expensive tiles alike, so the
// static schedule's halves get equal work.
inline int64_t zigzag(int64_t slot, int64_t n) { return slot % 2 == 0 ? slot / 2 : n - 1 - slot / 2; }

// Tasks per parallel chunk: small problems run on the calling thread (waking
// a thread pool costs more than they do). Tasks are independent, so the
// grouping never changes a result.
inline int64_t task_grain(int64_t task_flops) {
  constexpr int64_t kSerialFlops = int64_t{1} << 21;
  return std::max<int64_t>(1, kSerialFlops / std::max<int64_t>(task_flops, 1));
}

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

// x itself when its last axis is dense (any other strides are fine), else a
// contiguous copy; detached either way.
template <class T>
Tensor<T> dense_rows(const Tensor<T>& x) {
  return x.strides()[x.ndim() - 1] == 1 || x.shape()[x.ndim() - 1] <= 1 ? x.detach() : copy_contiguous(x);
}

// x: [B, H, N, D] with dense rows (dense_rows).
template <class P, class T>
HeadView<P> head_view(const Tensor<T>& x) {
  return {x.data(), x.strides()[0], x.strides()[1], x.strides()[2]};
}

// x: [B, N, W] with dense rows, holding heads of D features from feature
// `first` on: the [B, heads, N, D] view of them.
template <class P, class T>
HeadView<P> packed_head_view(const Tensor<T>& x, int64_t first, int64_t D) {
  return {x.data() + first, x.strides()[0], D, x.strides()[1]};
}

// The query, key and value heads of a packed x [B, N, (H + 2·Hkv)·D].
template <class P, class T>
std::array<HeadView<P>, 3> packed_qkv_views(const Tensor<T>& x, const AttnDims& d) {
  return {packed_head_view<P>(x, 0, d.D), packed_head_view<P>(x, d.H * d.D, d.D),
          packed_head_view<P>(x, (d.H + d.Hkv) * d.D, d.D)};
}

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
// if given): the fp32 tile kernels, on operands rounded
// to bf16 first when a.bf16 (in builds with AVX512-BF16, bf16 passes take
// the pair kernels of bf16_tiles.hpp instead: Bf16ForwardTiles below).
template <class T>
void tile_product(const FlashArgs<T>& a, bool trans_a, int64_t r, int64_t c, int64_t k, const T* x, int64_t lda,
                  const T* y, int64_t ldb, T* cm, int64_t ldc, bool accumulate, const T* row_scale = nullptr) {
  if constexpr (std::is_same_v<T, float>) {
    if (a.bf16) {
      x = trans_a ? bf16_rounded_tile(6, x, k, r, lda) : bf16_rounded_tile(6, x, r, k, lda);
      lda = trans_a ? r : k;
      y = bf16_rounded_tile(7, y, k, c, ldb);
      ldb = c;
    }
  }
  if (trans_a) gemm_tile_tn(r, c, k, x, lda, y, ldb, cm, ldc, accumulate, row_scale);
  else gemm_tile(r, c, k, x, lda, y, ldb, cm, ldc, accumulate, row_scale);
}

// The kernel arguments shared by the forward and backward passes.
template <class T>
FlashArgs<T> flash_args(const MaskPlan& plan, double scale, HeadView<const T> q, HeadView<const T> k,
                        HeadView<const T> v, const Tensor<T>& bias, Precision precision) {
  FlashArgs<T> a;
  a.plan = &plan;
  a.bf16 = std::is_same_v<T, float> && precision == Precision::bf16;
  a.scale = static_cast<T>(scale);
  a.score_mul = static_cast<T>(scale * kLog2e);
  a.q = q;
  a.k = k;
  a.v = v;
  if (bias.defined()) {
    const AttnDims& d = plan.d;
    a.bias = bias.data();
    a.bias_st = broadcast_strides(bias.shape(), bias.strides(), Shape{d.B, d.H, d.N, d.M});
  }
  return a;
}

// Scores of one tile (base 2), in place, already scaled: add log2(e)·bias and
// set masked entries to -inf. Score (r, c) is s[r·rs + c·cs]: the backward
// keeps a tile row-major (rs = kTileK, cs = 1), the forward transposed
// (rs = 1, cs = kTileQ). With pad, the columns from nc to kTileK (past the
// last key) are set to -inf too; the forward reads only the first nc.
template <class T>
void finish_scores(const FlashArgs<T>& a, TileKind kind, int64_t b, int64_t h, int64_t i0, int64_t nr, int64_t j0,
                   int64_t nc, T* s, int64_t rs, int64_t cs, bool pad) {
  if (kind == TileKind::full && (nc == kTileK || !pad) && !a.bias) return;
  const MaskPlan& p = *a.plan;
  const T ninf = -std::numeric_limits<T>::infinity();
  // Causal and key padding alone leave each row a prefix of readable keys:
  // cut it at its bound instead of asking allowed() per score.
  const bool prefix = !p.has_group && !p.mask.defined();
  for (int64_t r = 0; r < nr; ++r) {
    T* row = s + r * rs;
    if (a.bias) {
      const T* br = a.bias + b * a.bias_st[0] + h * a.bias_st[1] + (i0 + r) * a.bias_st[2] + j0 * a.bias_st[3];
      for (int64_t c = 0; c < nc; ++c) row[c * cs] += br[c * a.bias_st[3]] * a.log2e;
    }
    if (kind == TileKind::partial && prefix) {
      int64_t lim = std::min(nc, p.key_len[static_cast<std::size_t>(b)] - j0);
      if (p.causal) lim = std::min(lim, i0 + r + p.d.M - p.d.N - j0 + 1);
      for (int64_t c = std::max<int64_t>(lim, 0); c < nc; ++c) row[c * cs] = ninf;
    } else if (kind == TileKind::partial) {
      for (int64_t c = 0; c < nc; ++c)
        if (!p.allowed(b, h, i0 + r, j0 + c)) row[c * cs] = ninf;
    }
    if (pad)
      for (int64_t c = nc; c < kTileK; ++c) row[c * cs] = ninf;
  }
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
  // st [key][query] = Sᵀ of keys j0 .. j0+nc
  void scores(int64_t b, int64_t kvh, int64_t j0, int64_t nc, int64_t nr, T* st) {
    tile_product(a, false, nc, nr, D, a.k.row(b, kvh, j0), a.k.sn, qtr, kTileQ, st, kTileQ, false);
  }
  // acc [query][D] = alpha ∘ acc + P·V, P = stᵀ (alpha: the online softmax's rescale of each row)
  void add_pv(int64_t b, int64_t kvh, int64_t j0, int64_t nc, int64_t nr, const T* st, const T* alpha, T* acc) {
    tile_product(a, true, nr, D, nc, st, kTileQ, a.v.row(b, kvh, j0), a.v.sn, acc, D, true, alpha);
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
  void scores(int64_t, int64_t, int64_t j0, int64_t nc, int64_t nr, float* st) {
    bf16::product(nc, nr, Dp, k_rows + j0 * Dp, Dp, 1, qtp, kTileQ, st, kTileQ, false);
  }
  void add_pv(int64_t, int64_t, int64_t j0, int64_t nc, int64_t nr, const float* st, const float* alpha,
              float* acc) {
    bf16::column_pairs(st, kTileQ, nc, nr, pp, kTileQ);
    bf16::product(nr, D, bf16::pairs_of(nc), pp, 1, kTileQ, v_pairs + j0 / 2 * D, D, acc, D, true, alpha);
  }
};
#endif

// out [B,H,N,D] (any dense-row layout), lse [B,H,N] (base 2);
// computed[task], skipped[task]: tiles.
//
// A tile's scores are kept transposed, keys × queries (Tiles::scores), with
// the scale and log2(e) folded into the query tile once per task, so they
// cost nothing per score. The softmax statistics are then reductions down
// columns, one query per vector lane: no horizontal reduction, and one 2^x
// for a whole vector of row rescale factors. Each score is still the sum
// over d in order of the same products as in the backward's row-major tile,
// so both passes see the same bits.
template <class Tiles, class T>
void flash_forward_kernel(const FlashArgs<T>& a, HeadView<T> out, T* lse, int64_t* computed, int64_t* skipped) {
  const AttnDims& d = a.plan->d;
  const int64_t D = d.D, N = d.N, M = d.M, G = d.group();
  const int64_t nqt = ceil_div(N, kTileQ), nkt = ceil_div(M, kTileK);
  const int64_t tasks = d.B * d.H * nqt;
  const typename Tiles::Shared shared(a);
  parallel_for(tasks, task_grain(4 * std::min(kTileQ, N) * M * D), [&](int64_t lo, int64_t hi) {
    T* st = thread_scratch<T>(0, static_cast<std::size_t>(kTileK * kTileQ));  // [key][query]
    T* acc = thread_scratch<T>(1, static_cast<std::size_t>(kTileQ * D));      // [query][D], unnormalized
    T* m = thread_scratch<T>(3, static_cast<std::size_t>(kTileQ));
    T* l = thread_scratch<T>(4, static_cast<std::size_t>(kTileQ));
    T* alpha = thread_scratch<T>(5, static_cast<std::size_t>(kTileQ));
    Tiles tiles(a, shared);
    for (int64_t t = lo; t < hi; ++t) {
      int64_t bh = t / nqt, b = bh / d.H, h = bh % d.H, kvh = h / G;
      int64_t qt = zigzag(t % nqt, nqt);
      int64_t i0 = qt * kTileQ, nr = std::min(kTileQ, N - i0);
      tiles.begin(b, h, i0, nr);
      std::fill(acc, acc + nr * D, T(0));
      std::fill(m, m + nr, -std::numeric_limits<T>::infinity());
      std::fill(l, l + nr, T(0));
      int64_t done = 0, skip = 0;
      for (int64_t kt = 0; kt < nkt; ++kt) {
        int64_t j0 = kt * kTileK, nc = std::min(kTileK, M - j0);
        TileKind kind = a.plan->classify(b, i0, i0 + nr, j0, j0 + nc);
        if (kind == TileKind::skip) {
          ++skip;
          continue;
        }
        ++done;
        tiles.scores(b, kvh, j0, nc, nr, st);
        finish_scores(a, kind, b, h, i0, nr, j0, nc, st, 1, kTileQ, false);
        softmax_columns(st, kTileQ, nc, nr, m, l, alpha);
        tiles.add_pv(b, kvh, j0, nc, nr, st, alpha, acc);
      }
      T* o = out.row(b, h, i0);
      for (int64_t r = 0; r < nr; ++r) {
        // l > 0: make_mask_plan rejected rows that read no key.
        scale_row(acc + r * D, D, T(1) / l[r], o + r * out.sn);
        lse[bh * N + i0 + r] = m[r] + std::log2(l[r]);
      }
      computed[t] = done;
      skipped[t] = skip;
    }
  });
}

// Query-tile chunks per (batch, head) in the backward: enough tasks to share
// (at least 8) when B·H is small. A function of the shape only.
inline int64_t backward_chunks(int64_t BH, int64_t nqt) {
  if (BH <= 0 || nqt <= 0) return 1;
  return std::clamp<int64_t>(ceil_div(8, BH), 1, nqt);
}

// Where the backward writes: dq [B,H,N,D], dk, dv [B,Hkv,M,D] in any
// dense-row layout (every element is written: no need to zero them first);
// dsb the full [B,H,N,M] dS for a bias gradient (zeroed: masked tiles are
// skipped), or null.
template <class T>
struct FlashGradViews {
  HeadView<T> dq, dk, dv;
  T* dsb = nullptr;
};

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

// o, go: [B,H,N,D] (any dense-row layout), lse [B,H,N].
template <class Tiles, class T>
void flash_backward_kernel(const FlashArgs<T>& a, HeadView<const T> o, HeadView<const T> go, const T* lse,
                           const FlashGradViews<T>& out) {
  const AttnDims& d = a.plan->d;
  const int64_t D = d.D, N = d.N, M = d.M, G = d.group(), BH = d.B * d.H;
  const int64_t nqt = ceil_div(N, kTileQ), nkt = ceil_div(M, kTileK);
  const int64_t chunks = backward_chunks(BH, nqt), per = ceil_div(std::max<int64_t>(nqt, 1), chunks);
  // Chunk c owns the query tiles qt with qt mod 2·chunks in {c, 2·chunks-1-c}:
  // early (cheap under causal) and late (expensive) tiles in every chunk.
  auto owns = [chunks](int64_t c, int64_t qt) {
    int64_t r = qt % (2 * chunks);
    return r == c || r == 2 * chunks - 1 - c;
  };
  const int64_t tasks = BH * chunks;
  // One task per (b, h) writing its own KV head: the result is written in
  // place. Otherwise each task has private dK, dV partials [M, D]. Each task
  // zeroes what it accumulates into, on its own thread: the lines then stay
  // in that core's cache for the accumulation (a serial memset first would
  // pull them all to the calling core and back).
  const bool direct = chunks == 1 && G == 1;
  Tensor<T> pk = direct ? Tensor<T>() : empty<T>(Shape{tasks, M, D});
  Tensor<T> pv = direct ? Tensor<T>() : empty<T>(Shape{tasks, M, D});
  T* dsb = out.dsb;
  std::vector<T> delta(static_cast<std::size_t>(BH * N));  // rowsum(dO ∘ O), written by the task owning the row
  const typename Tiles::Shared shared(a);
  parallel_for(tasks, task_grain(10 * std::min(per * kTileQ, N) * M * D), [&](int64_t lo, int64_t hi) {
    T* p = thread_scratch<T>(0, static_cast<std::size_t>(kTileQ * kTileK));
    T* dp = thread_scratch<T>(1, static_cast<std::size_t>(kTileQ * kTileK));
    Tiles tiles(a, shared, go);
    for (int64_t t = lo; t < hi; ++t) {
      int64_t bh = t / chunks, c = t % chunks, b = bh / d.H, h = bh % d.H, kvh = h / G;
      T* dk_t = direct ? out.dk.row(b, kvh, 0) : pk.data() + t * M * D;
      T* dv_t = direct ? out.dv.row(b, kvh, 0) : pv.data() + t * M * D;
      const int64_t ldk = direct ? out.dk.sn : D, ldv = direct ? out.dv.sn : D;
      for (int64_t j = 0; j < M; ++j) {
        std::fill(dk_t + j * ldk, dk_t + j * ldk + D, T(0));
        std::fill(dv_t + j * ldv, dv_t + j * ldv + D, T(0));
      }
      for (int64_t qt = 0; qt < nqt; ++qt) {
        if (!owns(c, qt)) continue;
        for (int64_t i = qt * kTileQ; i < std::min(N, (qt + 1) * kTileQ); ++i) {
          delta[static_cast<std::size_t>(bh * N + i)] = dot_row(go.row(b, h, i), o.row(b, h, i), D);
          std::fill(out.dq.row(b, h, i), out.dq.row(b, h, i) + D, T(0));
        }
      }
      tiles.begin_task(b, h, nqt, [&](int64_t qt) { return owns(c, qt); });
      for (int64_t kt = 0; kt < nkt; ++kt) {
        int64_t j0 = kt * kTileK, nc = std::min(kTileK, M - j0);
        bool packed = false;
        for (int64_t qt = 0; qt < nqt; ++qt) {
          if (!owns(c, qt)) continue;
          int64_t i0 = qt * kTileQ, nr = std::min(kTileQ, N - i0);
          TileKind kind = a.plan->classify(b, i0, i0 + nr, j0, j0 + nc);
          if (kind == TileKind::skip) continue;
          if (!packed) {  // the first query tile that reads this key tile
            tiles.keys(b, kvh, j0, nc);
            packed = true;
          }
          tiles.scores(b, h, i0, nr, p);
          finish_scores(a, kind, b, h, i0, nr, j0, nc, p, kTileK, 1, true);
          for (int64_t rr = 0; rr < nr; ++rr) exp2_shift(p + rr * kTileK, kTileK, lse[bh * N + i0 + rr]);
          tiles.grad_probs(b, h, i0, nr, dp);
          tiles.add_dv(b, h, i0, nr, nc, p, dv_t + j0 * ldv, ldv);
          // dS = P ∘ (dP - delta), the gradient of the scaled, biased scores
          // (saved for dbias), then times the softmax scale, in one pass.
          for (int64_t rr = 0; rr < nr; ++rr) {
            T dl = delta[static_cast<std::size_t>(bh * N + i0 + rr)];
            T* pr = p + rr * kTileK;
            const T* dpr = dp + rr * kTileK;
            if (dsb) {
              T* dr = dsb + (bh * N + i0 + rr) * M + j0;
              for (int64_t cc = 0; cc < nc; ++cc) dr[cc] = pr[cc] * (dpr[cc] - dl);
            }
            for (int64_t cc = 0; cc < kTileK; ++cc) pr[cc] = pr[cc] * (dpr[cc] - dl) * a.scale;
          }
          tiles.add_dq_dk(b, h, i0, nr, nc, p, out.dq.row(b, h, i0), out.dq.sn, dk_t + j0 * ldk, ldk);
        }
      }
    }
  });
  if (!direct) {
    // dK[b, kvh] = Σ over its G query heads and their chunks, in that fixed order.
    const T* dkp = pk.data();
    const T* dvp = pv.data();
    int64_t rows = d.B * d.Hkv * M, per_head = G * chunks;
    parallel_for(rows, std::max<int64_t>(1, 8192 / std::max<int64_t>(D, 1)), [&](int64_t lo, int64_t hi) {
      for (int64_t row = lo; row < hi; ++row) {
        int64_t bk = row / M, j = row % M, b = bk / d.Hkv, kvh = bk % d.Hkv;
        int64_t first = (b * d.H + kvh * G) * chunks;  // tasks of this KV head are consecutive
        T* dk = out.dk.row(b, kvh, j);
        T* dv = out.dv.row(b, kvh, j);
        std::fill(dk, dk + D, T(0));
        std::fill(dv, dv + D, T(0));
        for (int64_t u = 0; u < per_head; ++u) {
          const T* sk = dkp + ((first + u) * M + j) * D;
          const T* sv = dvp + ((first + u) * M + j) * D;
          for (int64_t dd = 0; dd < D; ++dd) {
            dk[dd] += sk[dd];
            dv[dd] += sv[dd];
          }
        }
      }
    });
  }
}

// The forward of both ops: fills out and returns the log-sum-exp [B,H,N].
template <class T>
Tensor<T> flash_forward(const FlashArgs<T>& a, HeadView<T> out, AttentionStats* stats) {
  const AttnDims& d = a.plan->d;
  Tensor<T> lse(Shape{d.B, d.H, d.N});
  std::vector<int64_t> computed(static_cast<std::size_t>(d.B * d.H * ceil_div(d.N, kTileQ)), 0),
      skipped(computed.size(), 0);
  if (lse.numel() > 0 && d.D > 0) {
    bool done = false;
#if defined(STRATA_GEMM_PACKED_BF16)
    if constexpr (std::is_same_v<T, float>)
      if (a.bf16) {
        flash_forward_kernel<Bf16ForwardTiles>(a, out, lse.data(), computed.data(), skipped.data());
        done = true;
      }
#endif
    if (!done) flash_forward_kernel<ForwardTiles<T>>(a, out, lse.data(), computed.data(), skipped.data());
  }
  if (stats) {
    stats->ran = AttentionImpl::flash;
    stats->tiles_computed = stats->tiles_skipped = 0;
    for (std::size_t i = 0; i < computed.size(); ++i) {
      stats->tiles_computed += computed[i];
      stats->tiles_skipped += skipped[i];
    }
  }
  return lse;
}

// The backward of both ops: writes the gradients into out, and returns the
// bias gradient (of the bias's shape) when want_dbias.
template <class T>
Tensor<T> flash_backward(const FlashArgs<T>& a, const Tensor<T>& bias, HeadView<const T> o, HeadView<const T> go,
                         const Tensor<T>& lse, FlashGradViews<T> out, bool want_dbias) {
  const AttnDims& d = a.plan->d;
  Tensor<T> ds = want_dbias ? zeros<T>(Shape{d.B, d.H, d.N, d.M}) : Tensor<T>();
  out.dsb = want_dbias ? ds.data() : nullptr;
  bool done = false;
#if defined(STRATA_GEMM_PACKED_BF16)
  if constexpr (std::is_same_v<T, float>)
    if (a.bf16) {
      flash_backward_kernel<Bf16BackwardTiles>(a, o, go, lse.data(), out);
      done = true;
    }
#endif
  if (!done) flash_backward_kernel<BackwardTiles<T>>(a, o, go, lse.data(), out);
  return want_dbias ? sum_to(ds, bias.shape()) : Tensor<T>();
}

// The op: q [B,H,N,D], k, v [B,Hkv,M,D] -> [B,H,N,D], any of them strided
// (a copy only when a head's rows are not dense). Differentiable once (the
// backward is a raw kernel): create_graph through it raises.
template <class T>
Tensor<T> attention_flash(const Tensor<T>& q, const Tensor<T>& k, const Tensor<T>& v, const AttentionOptions<T>& opt,
                          const MaskPlan& plan, double scale, AttentionStats* stats) {
  profiler::Scope scope("attention_flash");
  const AttnDims& d = plan.d;
  Tensor<T> qc = dense_rows(q), kc = dense_rows(k), vc = dense_rows(v);
  Tensor<T> out(Shape{d.B, d.H, d.N, d.D});
  const Precision precision = autocast_precision();  // the backward's too
  FlashArgs<T> a = flash_args<T>(plan, scale, head_view<const T>(qc), head_view<const T>(kc), head_view<const T>(vc),
                                 opt.bias, precision);
  Tensor<T> lse = flash_forward(a, head_view<T>(out), stats);
  Tensor<T> bias = opt.bias;
  return autograd::record<T>(
      "scaled_dot_product_attention(flash)", out, {q, k, v, bias},
      [sq = autograd::SavedTensor<T>(q), sk = autograd::SavedTensor<T>(k), sv = autograd::SavedTensor<T>(v),
       sb = autograd::SavedTensor<T>(bias), so = autograd::SavedTensor<T>(out.detach()), lse, plan, scale,
       precision](const Tensor<T>& g, autograd::Needs need) {
        const char* name = "scaled_dot_product_attention(flash)";
        const Tensor<T>& saved_bias = sb.get(name);
        const Tensor<T>& o = so.get(name);  // the output, which its backward reads: an in-place write to it is caught
        Tensor<T> q_dense = dense_rows(sq.get(name)), k_dense = dense_rows(sk.get(name)),
                  v_dense = dense_rows(sv.get(name));
        Tensor<T> gc = dense_rows(g);
        const AttnDims& dims = plan.d;
        const bool want_db = saved_bias.defined() && need[3], run = o.numel() > 0 && dims.M > 0 && dims.D > 0;
        auto grad = [run](const Shape& s) { return run ? empty<T>(s) : zeros<T>(s); };  // the kernel writes all
        Tensor<T> dq = grad(q_dense.shape()), dk = grad(k_dense.shape()), dv = grad(v_dense.shape()), db;
        if (run) {
          FlashArgs<T> args = flash_args<T>(plan, scale, head_view<const T>(q_dense), head_view<const T>(k_dense),
                                            head_view<const T>(v_dense), saved_bias, precision);
          FlashGradViews<T> gv{head_view<T>(dq), head_view<T>(dk), head_view<T>(dv)};
          db = flash_backward(args, saved_bias, head_view<const T>(o), head_view<const T>(gc), lse, gv, want_db);
        } else if (want_db) {
          db = zeros<T>(saved_bias.shape());
        }
        return autograd::Grads<T>{need[0] ? dq : Tensor<T>(), need[1] ? dk : Tensor<T>(), need[2] ? dv : Tensor<T>(),
                                  db};
      },
      false);
}

// The packed op: qkv [B, N, (H + 2·Hkv)·D], the H query heads, then the Hkv
// key heads, then the Hkv value heads, each head's D features together ->
// [B, N, H·D], the heads side by side. Its backward returns one [B, N,
// (H + 2·Hkv)·D] gradient. Differentiable once, as attention_flash.
template <class T>
Tensor<T> attention_flash_packed(const Tensor<T>& qkv, const AttentionOptions<T>& opt, const MaskPlan& plan,
                                 double scale, AttentionStats* stats) {
  profiler::Scope scope("attention_flash");
  const AttnDims& d = plan.d;
  Tensor<T> x = dense_rows(qkv);
  Tensor<T> out(Shape{d.B, d.N, d.H * d.D});
  auto [q, k, v] = packed_qkv_views<const T>(x, d);
  const Precision precision = autocast_precision();  // the backward's too
  Tensor<T> lse = flash_forward(flash_args<T>(plan, scale, q, k, v, opt.bias, precision),
                                packed_head_view<T>(out, 0, d.D), stats);
  Tensor<T> bias = opt.bias;
  return autograd::record<T>(
      "scaled_dot_product_attention(flash, packed)", out, {qkv, bias},
      [sx = autograd::SavedTensor<T>(qkv), sb = autograd::SavedTensor<T>(bias),
       so = autograd::SavedTensor<T>(out.detach()), lse, plan, scale, precision](const Tensor<T>& g,
                                                                                autograd::Needs need) {
        const char* name = "scaled_dot_product_attention(flash, packed)";
        const Tensor<T>& saved_bias = sb.get(name);
        const Tensor<T>& o = so.get(name);  // the output, which its backward reads: an in-place write to it is caught
        Tensor<T> qkv_dense = dense_rows(sx.get(name)), gc = dense_rows(g);
        const AttnDims& dims = plan.d;
        const bool want_db = saved_bias.defined() && need[1], run = o.numel() > 0 && dims.D > 0;
        // The kernel writes all of dx.
        Tensor<T> dx = run ? empty<T>(qkv_dense.shape()) : zeros<T>(qkv_dense.shape()), db;
        if (run) {
          auto [qh, kh, vh] = packed_qkv_views<const T>(qkv_dense, dims);
          auto [dq, dk, dv] = packed_qkv_views<T>(dx, dims);
          db = flash_backward(flash_args<T>(plan, scale, qh, kh, vh, saved_bias, precision), saved_bias,
                              packed_head_view<const T>(o, 0, dims.D), packed_head_view<const T>(gc, 0, dims.D), lse,
                              FlashGradViews<T>{dq, dk, dv}, want_db);
        } else if (want_db) {
          db = zeros<T>(saved_bias.shape());
        }
        return autograd::Grads<T>{need[0] ? dx : Tensor<T>(), db};
      },
      false);
}

}  // namespace strata::detail::attn
