#pragma once
/// @file
/// Options of scaled_dot_product_attention and the mask logic every
/// implementation shares: shape validation, the per-element "may query i read
/// key j" predicate, the check that no query row is left without a key, and
/// the classification of a (query tile, key tile) pair as skipped, fully
/// allowed or partially masked.
///
/// Causal masks are aligned bottom-right: with N queries and M keys, query i
/// may read key j iff j <= i + M - N. This is FlashAttention-2's and KV-cache
/// decoding's convention (the last query sees every key); PyTorch's is_causal
/// aligns top-left (j <= i) instead. The two agree when N == M.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include "../core/error.hpp"
#include "../ops/tensor_ops.hpp"

namespace strata {

enum class AttentionImpl { automatic, reference, flash };

inline const char* attention_impl_name(AttentionImpl i) {
  switch (i) {
    case AttentionImpl::reference: return "reference";
    case AttentionImpl::flash: return "flash";
    default: return "automatic";
  }
}

/// Queries and keys are each cut into contiguous groups; allowed[gq, gk] says
/// whether query group gq may read key group gk. Block-causal video masks and
/// the world-action model's token-type mask are both of this form.
struct GroupMask {
  std::vector<int64_t> query_group_sizes{};  // sums to N
  std::vector<int64_t> key_group_sizes{};    // sums to M
  Tensor<bool> allowed{};                    // [Gq, Gk]
};

/// Every mask given is combined with AND: a key is read only if each of them allows it.
/// Every member has an initializer (`{}` at least), here and in the other option
/// structs, so that a designated initializer naming only some of them compiles
/// without -Wmissing-field-initializers (-Wextra) in g++.
template <class T>
struct AttentionOptions {
  bool causal = false;                 // bottom-right aligned: query i reads key j iff j <= i + M - N
  std::optional<double> scale{};       // default 1/sqrt(D)
  Tensor<T> bias{};                    // additive, broadcastable to [B,H,N,M], added after scaling; differentiable
  Tensor<bool> mask{};                 // broadcastable to [B,H,N,M]; true = may attend
  std::vector<int64_t> key_lengths{};  // per batch element: keys j >= key_lengths[b] are masked
  std::optional<GroupMask> group{};
  AttentionImpl impl = AttentionImpl::automatic;
};

/// What ran. Tiles are (query tile, key tile) pairs per (batch, head) of the
/// flash forward; the reference implementation leaves both counters at 0.
struct AttentionStats {
  AttentionImpl ran = AttentionImpl::automatic;
  int64_t tiles_computed = 0, tiles_skipped = 0;
};

namespace detail {

// Sizes of one attention call, validated.
struct AttnDims {
  int64_t B = 0, H = 0, Hkv = 0, N = 0, M = 0, D = 0;
  int64_t group() const { return H / Hkv; }  // query heads per KV head
};

enum class TileKind { skip, full, partial };

// The structural masks (causal, key padding, groups) as flat arrays, plus the
// boolean mask read through broadcast strides. Cheap to copy into a backward.
struct MaskPlan {
  AttnDims d;
  bool causal = false;
  std::vector<int64_t> key_len;       // [B]; M when no padding was given
  bool has_group = false;
  std::vector<int32_t> qg, kg;        // group index of each query / key
  std::vector<uint8_t> gallowed;      // [Gq * Gk]
  int64_t Gk = 0;
  Tensor<bool> mask;                  // undefined when there is none
  Strides mask_st;                    // broadcast strides into [B,H,N,M]

  bool any() const {
    if (causal || has_group || mask.defined()) return true;
    for (int64_t l : key_len)
      if (l < d.M) return true;
    return false;
  }
  // Causal, padding and groups (everything but the boolean tensor).
  bool structural(int64_t b, int64_t i, int64_t j) const {
    if (j >= key_len[static_cast<std::size_t>(b)]) return false;
    if (causal && j > i + d.M - d.N) return false;
    if (has_group && !gallowed[static_cast<std::size_t>(qg[static_cast<std::size_t>(i)]) * static_cast<std::size_t>(Gk) +
                               static_cast<std::size_t>(kg[static_cast<std::size_t>(j)])])
      return false;
    return true;
  }
  const bool* mask_row(int64_t b, int64_t h, int64_t i) const {
    return mask.data() + b * mask_st[0] + h * mask_st[1] + i * mask_st[2];
  }
  bool allowed(int64_t b, int64_t h, int64_t i, int64_t j) const {
    return structural(b, i, j) && (!mask.defined() || mask_row(b, h, i)[j * mask_st[3]]);
  }

  // Rows [i0, i1) against keys [j0, j1): skip when some mask removes the
  // whole tile, full when none removes anything, partial otherwise (the
  // boolean tensor always makes a tile partial: scanning it costs as much as
  // applying it).
  TileKind classify(int64_t b, int64_t i0, int64_t i1, int64_t j0, int64_t j1) const {
    bool full = !mask.defined();
    int64_t len = key_len[static_cast<std::size_t>(b)];
    if (j0 >= len) return TileKind::skip;
    if (j1 > len) full = false;
    if (causal) {
      int64_t off = d.M - d.N;
      if (j0 > i1 - 1 + off) return TileKind::skip;
      if (j1 - 1 > i0 + off) full = false;
    }
    if (has_group) {
      // Groups are contiguous, so the tile meets the group ranges [qa, qb] x [ka, kb].
      int32_t qa = qg[static_cast<std::size_t>(i0)], qb = qg[static_cast<std::size_t>(i1 - 1)];
      int32_t ka = kg[static_cast<std::size_t>(j0)], kb = kg[static_cast<std::size_t>(j1 - 1)];
      bool some = false, all = true;
      for (int32_t a = qa; a <= qb; ++a)
        for (int32_t c = ka; c <= kb; ++c) {
          bool ok = gallowed[static_cast<std::size_t>(a) * static_cast<std::size_t>(Gk) + static_cast<std::size_t>(c)] != 0;
          some |= ok;
          all &= ok;
        }
      if (!some) return TileKind::skip;
      if (!all) full = false;
    }
    return full ? TileKind::full : TileKind::partial;
  }
};

inline void check_broadcastable_to(const Shape& s, const Shape& target, const char* what) {
  bool ok = s.ndim() <= target.ndim();
  for (int i = 0; ok && i < s.ndim(); ++i) {
    int64_t a = s[s.ndim() - 1 - i], t = target[target.ndim() - 1 - i];
    ok = a == t || a == 1;
  }
  check<ShapeError>(ok, "scaled_dot_product_attention: ", what, " of shape ", s, " does not broadcast to [B,H,N,M] = ",
                    target);
}

template <class T>
AttnDims attention_dims(const Tensor<T>& q, const Tensor<T>& k, const Tensor<T>& v) {
  const char* op = "scaled_dot_product_attention";
  check<ShapeError>(q.ndim() == 4 && k.ndim() == 4 && v.ndim() == 4, op,
                    ": expected q [B,H,N,D] and k, v [B,Hkv,M,D], got q ", q.shape(), ", k ", k.shape(), ", v ",
                    v.shape());
  check<ShapeError>(k.shape() == v.shape(), op, ": k and v differ in shape: k is ", k.shape(), ", v is ", v.shape());
  AttnDims d{q.shape()[0], q.shape()[1], k.shape()[1], q.shape()[2], k.shape()[2], q.shape()[3]};
  check<ShapeError>(k.shape()[0] == d.B && k.shape()[3] == d.D, op,
                    ": q and k disagree on batch or head dimension: q is ", q.shape(), ", k is ", k.shape());
  check<ShapeError>(d.Hkv > 0 && d.H % d.Hkv == 0, op, ": the ", d.H,
                    " query heads are not a multiple of the key/value heads (q is ", q.shape(), ", k is ", k.shape(),
                    ")");
  return d;
}

// Validates the options against the shapes and builds the plan. Throws
// ValueError naming the first query row that may read no key (such a row
// would be a 0/0 in softmax).
template <class T>
MaskPlan make_mask_plan(const AttnDims& d, const AttentionOptions<T>& opt) {
  const char* op = "scaled_dot_product_attention";
  MaskPlan p;
  p.d = d;
  p.causal = opt.causal;
  Shape full{d.B, d.H, d.N, d.M};
  if (opt.bias.defined()) check_broadcastable_to(opt.bias.shape(), full, "bias");
  if (opt.mask.defined()) {
    check_broadcastable_to(opt.mask.shape(), full, "mask");
    p.mask = opt.mask;
    p.mask_st = broadcast_strides(opt.mask.shape(), opt.mask.strides(), full);
  }
  p.key_len.assign(static_cast<std::size_t>(d.B), d.M);
  if (!opt.key_lengths.empty()) {
    check<ShapeError>(static_cast<int64_t>(opt.key_lengths.size()) == d.B, op, ": key_lengths has ",
                      opt.key_lengths.size(), " entries for a batch of ", d.B);
    for (std::size_t b = 0; b < opt.key_lengths.size(); ++b) {
      int64_t l = opt.key_lengths[b];
      check<ValueError>(l >= 0 && l <= d.M, op, ": key_lengths[", b, "] = ", l, " is outside [0, M = ", d.M, "]");
      p.key_len[b] = l;
    }
  }
  if (opt.group) {
    const GroupMask& g = *opt.group;
    int64_t Gq = static_cast<int64_t>(g.query_group_sizes.size()), Gk = static_cast<int64_t>(g.key_group_sizes.size());
    check<ShapeError>(g.allowed.defined() && g.allowed.ndim() == 2 && g.allowed.shape()[0] == Gq &&
                          g.allowed.shape()[1] == Gk,
                      op, ": group mask: allowed must be [", Gq, ",", Gk, "] for ", Gq, " query and ", Gk,
                      " key groups, got ", g.allowed.defined() ? g.allowed.shape().str() : std::string("undefined"));
    auto fill = [&](const std::vector<int64_t>& sizes, int64_t total, const char* what, std::vector<int32_t>& idx) {
      int64_t sum = 0;
      for (int64_t s : sizes) {
        check<ValueError>(s >= 0, op, ": group mask: negative ", what, " group size ", s);
        sum += s;
      }
      check<ValueError>(sum == total, op, ": group mask: ", what, " group sizes sum to ", sum, ", expected ", total);
      idx.reserve(static_cast<std::size_t>(total));
      for (std::size_t gi = 0; gi < sizes.size(); ++gi)
        for (int64_t t = 0; t < sizes[gi]; ++t) idx.push_back(static_cast<int32_t>(gi));
    };
    fill(g.query_group_sizes, d.N, "query", p.qg);
    fill(g.key_group_sizes, d.M, "key", p.kg);
    p.has_group = true;
    p.Gk = Gk;
    p.gallowed.resize(static_cast<std::size_t>(Gq * Gk));
    for (int64_t a = 0; a < Gq; ++a)
      for (int64_t c = 0; c < Gk; ++c) p.gallowed[static_cast<std::size_t>(a * Gk + c)] = g.allowed.at({a, c}) ? 1 : 0;
  }
  // Every row must read at least one key. Serial and before any kernel, so the
  // error is thrown on the calling thread.
  if (p.any() && d.M > 0) {
    int64_t hs = p.mask.defined() ? d.H : 1;
    for (int64_t b = 0; b < d.B; ++b)
      for (int64_t h = 0; h < hs; ++h)
        for (int64_t i = 0; i < d.N; ++i) {
          bool found = false;
          int64_t jmax = std::min(p.key_len[static_cast<std::size_t>(b)], p.causal ? i + d.M - d.N + 1 : d.M);
          for (int64_t j = 0; j < jmax && !found; ++j) found = p.allowed(b, h, i, j);
          check<ValueError>(found, op, ": query ", i, " (batch ", b, p.mask.defined() ? ", head " : "",
                            p.mask.defined() ? std::to_string(h) : std::string(),
                            ") may attend to no key: the combined masks (", p.causal ? "causal, " : "",
                            opt.key_lengths.empty() ? "" : "key_lengths, ", p.has_group ? "group, " : "",
                            p.mask.defined() ? "mask, " : "", "N = ", d.N, ", M = ", d.M,
                            ") remove every key of this row");
        }
  }
  check<ValueError>(d.M > 0 || d.N == 0, op, ": no keys (M = 0) for ", d.N, " queries");
  return p;
}

template <class T>
double attention_scale(const AttnDims& d, const AttentionOptions<T>& opt) {
  if (opt.scale) return *opt.scale;
  return d.D > 0 ? 1.0 / std::sqrt(static_cast<double>(d.D)) : 1.0;
}

}  // namespace detail
}  // namespace strata
