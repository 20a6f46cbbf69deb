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
/// log-sum-exp, dS and every accumulator stay fp32. The passes are written
/// once over how they multiply a tile (the tile policies of flash_tiles.hpp).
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
#include "../ops/tensor_ops.hpp"
#include "../ops/reduce.hpp"
#include "flash_tiles.hpp"
#include "options.hpp"
#include "softmax_kernels.hpp"
#include "tile_kernels.hpp"

namespace strata::detail::attn {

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
    T* tile_max = thread_scratch<T>(8, static_cast<std::size_t>(kTileQ));
    Tiles tiles(a, shared);
    for (int64_t t = lo; t < hi; ++t) {
      int64_t bh = t / nqt, b = bh / d.H, h = bh % d.H, kvh = h / G;
      int64_t qt = zigzag(t % nqt, nqt);
      int64_t i0 = qt * kTileQ, nr = std::min(kTileQ, N - i0);
      tiles.begin(b, h, i0, nr);
      const T ninf = -std::numeric_limits<T>::infinity();
      std::fill(m, m + nr, ninf);
      std::fill(l, l + nr, T(0));
      int64_t done = 0, skip = 0;
      for (int64_t kt = 0; kt < nkt; ++kt) {
        int64_t j0 = kt * kTileK, nc = std::min(kTileK, M - j0);
        TileKind kind = a.plan->classify(b, i0, i0 + nr, j0, j0 + nc);
        if (kind == TileKind::skip) {
          ++skip;
          continue;
        }
        // Where nothing changes the scores after their product (a full
        // tile, no bias), the product also takes each query's maximum
        // from its registers, and the softmax skips that pass over st.
        const bool fused_max = kind == TileKind::full && !a.bias;
        if (fused_max) std::fill(tile_max, tile_max + nr, ninf);
        tiles.scores(b, kvh, j0, nc, nr, st, fused_max ? tile_max : nullptr);
        finish_scores(a, kind, b, h, i0, nr, j0, nc, st, 1, kTileQ, false);
        softmax_columns(st, kTileQ, nc, nr, m, l, alpha, fused_max ? tile_max : nullptr);
        tiles.add_pv(b, kvh, j0, nc, nr, st, alpha, acc, /*accumulate=*/done > 0);
        ++done;
      }
      // l > 0: make_mask_plan rejected rows that read no key, so some tile
      // of the query tile was read, and acc was written.
      T* o = out.row(b, h, i0);
      for (int64_t r = 0; r < nr; ++r) scale_row(acc + r * D, D, T(1) / l[r], o + r * out.sn);
      lse_rows(m, l, nr, lse + bh * N + i0);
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
