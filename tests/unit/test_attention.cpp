// scaled_dot_product_attention: flash against the reference (output and every
// gradient) over shapes, head sizes, masks and GQA; mask semantics; tile
// skipping by count; all-masked rows; thread-count independence; KV cache;
// the tile kernels' column maxima and log-sum-exp, which the forward uses.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <strata/strata.hpp>
#include <string>
#include <vector>

#include "attention_test_helpers.hpp"

using namespace strata;
using namespace attention_test;

namespace {

struct Result {
  Tensor<float> out, dq, dk, dv, dbias;
  AttentionStats stats;
};

// Output and gradients of sum(out * g) for fresh leaves copied from q, k, v, bias.
Result run(AttentionImpl impl, const Tensor<float>& q, const Tensor<float>& k, const Tensor<float>& v,
           AttentionOptions<float> opt, const Tensor<float>& g) {
  Tensor<float> ql = q.detach().requires_grad_(), kl = k.detach().requires_grad_(), vl = v.detach().requires_grad_();
  if (opt.bias.defined()) opt.bias = opt.bias.detach().requires_grad_();
  opt.impl = impl;
  Result r;
  r.out = scaled_dot_product_attention(ql, kl, vl, opt, &r.stats);
  sum(mul(r.out, g)).backward();
  r.dq = ql.grad();
  r.dk = kl.grad();
  r.dv = vl.grad();
  if (opt.bias.defined()) r.dbias = opt.bias.grad();
  return r;
}

struct Case {
  std::string name;
  int64_t B, H, Hkv, N, M, D;
  AttentionOptions<float> opt;
};

GroupMask block_causal(int64_t n, int64_t m, int64_t blocks) {
  // `blocks` query and key groups of near-equal size, lower triangular.
  GroupMask g;
  for (int64_t i = 0; i < blocks; ++i) {
    g.query_group_sizes.push_back(n / blocks + (i < n % blocks ? 1 : 0));
    g.key_group_sizes.push_back(m / blocks + (i < m % blocks ? 1 : 0));
  }
  g.allowed = Tensor<bool>(Shape{blocks, blocks});
  for (int64_t i = 0; i < blocks; ++i)
    for (int64_t j = 0; j < blocks; ++j) g.allowed.set({i, j}, j <= i);
  return g;
}

Tensor<bool> random_mask(const Shape& s, Generator& gen, double keep) {
  Tensor<float> u = rand<float>(s, gen);
  return lt(u, static_cast<float>(keep));
}

void compare_case(const Case& c, Generator& gen) {
  SCOPED_TRACE(c.name);
  Tensor<float> q = randn<float>(Shape{c.B, c.H, c.N, c.D}, gen);
  Tensor<float> k = randn<float>(Shape{c.B, c.Hkv, c.M, c.D}, gen);
  Tensor<float> v = randn<float>(Shape{c.B, c.Hkv, c.M, c.D}, gen);
  Tensor<float> g = randn<float>(Shape{c.B, c.H, c.N, c.D}, gen);
  Result ref = run(AttentionImpl::reference, q, k, v, c.opt, g);
  Result fl = run(AttentionImpl::flash, q, k, v, c.opt, g);
  EXPECT_EQ(ref.stats.ran, AttentionImpl::reference);
  EXPECT_EQ(fl.stats.ran, AttentionImpl::flash);
  expect_close(fl.out, ref.out, "out");
  expect_close(fl.dq, ref.dq, "dq");
  expect_close(fl.dk, ref.dk, "dk");
  expect_close(fl.dv, ref.dv, "dv");
  if (c.opt.bias.defined()) expect_close(fl.dbias, ref.dbias, "dbias");
}

}  // namespace

TEST(Attention, FlashMatchesReferenceAcrossHeadSizes) {
  Generator gen(11);
  for (int64_t D : {16, 32, 64, 128}) {
    compare_case({"none D=" + std::to_string(D), 1, 2, 2, 65, 70, D, {}}, gen);
    AttentionOptions<float> o;
    o.causal = true;
    compare_case({"causal D=" + std::to_string(D), 1, 2, 1, 67, 67, D, o}, gen);
  }
}

TEST(Attention, FlashMatchesReferenceForEveryMaskKind) {
  Generator gen(12);
  const int64_t B = 2, H = 2, Hkv = 1, N = 61, M = 100, D = 24;
  std::vector<Case> cases;
  cases.push_back({"none, GQA", B, H, Hkv, N, M, D, {}});
  {
    AttentionOptions<float> o;
    o.causal = true;  // bottom-right: every row reads M - N + i + 1 keys
    cases.push_back({"causal, cross N<M", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    o.key_lengths = {100, 41};
    cases.push_back({"key padding", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    o.group = block_causal(N, M, 3);
    cases.push_back({"group (block causal)", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    GroupMask g;  // world-action-model style: latent actions skip action tokens, actions read all
    g.query_group_sizes = {30, 20, 11};
    g.key_group_sizes = {50, 30, 20};
    g.allowed = Tensor<bool>(Shape{3, 3});
    for (int64_t i = 0; i < 3; ++i)
      for (int64_t j = 0; j < 3; ++j) g.allowed.set({i, j}, !(j == 2 && i < 2));
    o.group = g;
    cases.push_back({"group (token types)", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    o.mask = random_mask(Shape{B, 1, N, M}, gen, 0.6);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < N; ++i) o.mask.set({b, 0, i, 0}, true);  // every row keeps a key
    cases.push_back({"bool mask [B,1,N,M]", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    o.bias = randn<float>(Shape{B, H, N, M}, gen);
    cases.push_back({"bias [B,H,N,M]", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;
    o.bias = randn<float>(Shape{1, H, 1, M}, gen);  // broadcast: dbias is summed over B and N
    o.scale = 0.3;
    cases.push_back({"broadcast bias [1,H,1,M], explicit scale", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;  // key padding AND causal AND bool mask, with bias
    o.causal = true;
    o.key_lengths = {90, 80};
    o.mask = random_mask(Shape{N, M}, gen, 0.7);
    for (int64_t i = 0; i < N; ++i) o.mask.set({i, 0}, true);
    o.bias = randn<float>(Shape{N, M}, gen);
    cases.push_back({"padding+causal+mask+bias", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;  // key padding AND group
    o.key_lengths = {95, 70};
    o.group = block_causal(N, M, 2);
    cases.push_back({"padding+group", B, H, Hkv, N, M, D, o});
  }
  {
    AttentionOptions<float> o;  // multi-query attention, causal self-attention
    o.causal = true;
    cases.push_back({"MQA causal", 1, 4, 1, 90, 90, 32, o});
  }
  for (const Case& c : cases) compare_case(c, gen);
}

TEST(Attention, RandomShapesMatch) {
  Generator gen(13);
  Generator pick(99);
  for (int trial = 0; trial < 6; ++trial) {
    auto r = [&](int64_t lo, int64_t hi) {
      int64_t x = lo + static_cast<int64_t>(rand<double>(Shape{}, pick).item() * static_cast<double>(hi - lo + 1));
      return std::min(x, hi);
    };
    int64_t Hkv = r(1, 2), H = Hkv * r(1, 3), N = r(1, 100), M = r(1, 100), D = r(1, 40);
    AttentionOptions<float> o;
    o.causal = trial % 2 == 1 && M >= N;
    compare_case({"random " + std::to_string(trial), r(1, 2), H, Hkv, N, M, D, o}, gen);
  }
}

TEST(Attention, NonContiguousInputsMatch) {
  Generator gen(14);
  // [B,N,H,D] projections viewed as [B,H,N,D], as a multi-head layer produces them.
  Tensor<float> q = randn<float>(Shape{2, 70, 2, 16}, gen).transpose(1, 2);
  Tensor<float> k = randn<float>(Shape{2, 90, 2, 16}, gen).transpose(1, 2);
  Tensor<float> v = randn<float>(Shape{2, 90, 2, 16}, gen).transpose(1, 2);
  ASSERT_FALSE(q.is_contiguous());
  ASSERT_FALSE(k.is_contiguous());
  Tensor<float> g = randn<float>(Shape{2, 2, 70, 16}, gen);
  AttentionOptions<float> o;
  o.causal = true;
  Result ref = run(AttentionImpl::reference, q, k, v, o, g);
  Result fl = run(AttentionImpl::flash, q, k, v, o, g);
  expect_close(fl.out, ref.out, "out");
  expect_close(fl.dq, ref.dq, "dq");
  expect_close(fl.dk, ref.dk, "dk");
  expect_close(fl.dv, ref.dv, "dv");
}

TEST(Attention, MatchesHandComputedSoftmax) {
  // One query, two keys: out = softmax([q·k0, q·k1] / sqrt(2)) · v.
  Tensor<float> q = from_vector<float>({1, 2}, Shape{1, 1, 1, 2});
  Tensor<float> k = from_vector<float>({1, 0, 0, 1}, Shape{1, 1, 2, 2});
  Tensor<float> v = from_vector<float>({10, 0, 0, 20}, Shape{1, 1, 2, 2});
  double s0 = 1 / std::sqrt(2.0), s1 = 2 / std::sqrt(2.0);
  double p0 = std::exp(s0) / (std::exp(s0) + std::exp(s1)), p1 = 1 - p0;
  for (AttentionImpl impl : {AttentionImpl::reference, AttentionImpl::flash}) {
    AttentionOptions<float> o;
    o.impl = impl;
    Tensor<float> out = scaled_dot_product_attention(q, k, v, o);
    EXPECT_NEAR(out.at({0, 0, 0, 0}), 10 * p0, 1e-5);
    EXPECT_NEAR(out.at({0, 0, 0, 1}), 20 * p1, 1e-5);
  }
}

TEST(Attention, AutomaticRunsFlash) {
  Generator gen(15);
  Tensor<float> q = randn<float>(Shape{1, 2, 8, 16}, gen), k = randn<float>(Shape{1, 2, 8, 16}, gen);
  AttentionStats st;
  AttentionOptions<float> o;
  o.causal = true;
  o.bias = randn<float>(Shape{8, 8}, gen);
  scaled_dot_product_attention(q, k, k, o, &st);
  EXPECT_EQ(st.ran, AttentionImpl::flash);
}

// Mask semantics both ways: changing a key the mask removes leaves the output
// row unchanged (bitwise); changing an allowed key changes it.
TEST(Attention, MaskedKeysDoNotMatterAllowedKeysDo) {
  Generator gen(16);
  const int64_t N = 9, M = 12, D = 8;
  auto check_kind = [&](const std::string& name, AttentionOptions<float> o, int64_t row, int64_t masked_key,
                        int64_t allowed_key) {
    for (AttentionImpl impl : {AttentionImpl::reference, AttentionImpl::flash}) {
      SCOPED_TRACE(name + (impl == AttentionImpl::flash ? " flash" : " reference"));
      o.impl = impl;
      Tensor<float> q = randn<float>(Shape{2, 2, N, D}, gen), k = randn<float>(Shape{2, 2, M, D}, gen),
                    v = randn<float>(Shape{2, 2, M, D}, gen);
      Tensor<float> base = scaled_dot_product_attention(q, k, v, o);
      auto changed = [&](int64_t key) {
        Tensor<float> k2 = k.clone(), v2 = v.clone();
        for (int64_t dd = 0; dd < D; ++dd) {
          k2.set({1, 1, key, dd}, 5.0f + static_cast<float>(dd));
          v2.set({1, 1, key, dd}, -7.0f);
        }
        return scaled_dot_product_attention(q, k2, v2, o).select(0, 1).select(0, 1).select(0, row);
      };
      Tensor<float> ref_row = base.select(0, 1).select(0, 1).select(0, row);
      EXPECT_TRUE(bitwise_equal(changed(masked_key), ref_row)) << "a masked key changed the output";
      EXPECT_GT(max_abs_diff(changed(allowed_key), ref_row), 1e-3) << "an allowed key did not change the output";
    }
  };
  AttentionOptions<float> causal;
  causal.causal = true;  // row 2 reads keys j <= 2 + 3 = 5
  check_kind("causal", causal, 2, 6, 5);
  AttentionOptions<float> pad;
  pad.key_lengths = {12, 7};
  check_kind("key padding", pad, 4, 7, 6);
  AttentionOptions<float> grp;
  grp.group = GroupMask{{4, 5}, {6, 6}, Tensor<bool>(Shape{2, 2})};
  grp.group->allowed.set({0, 0}, false);
  grp.group->allowed.set({0, 1}, true);
  grp.group->allowed.set({1, 0}, true);
  grp.group->allowed.set({1, 1}, false);
  check_kind("group", grp, 1, 2, 8);  // query group 0 reads key group 1 only
  AttentionOptions<float> bm;
  bm.mask = full<bool>(Shape{N, M}, true);
  bm.mask.set({3, 10}, false);
  check_kind("bool mask", bm, 3, 10, 11);
}

TEST(Attention, CausalTileSkippingCountsExactly) {
  using detail::attn::kTileK;
  using detail::attn::kTileQ;
  static_assert(kTileQ == kTileK, "the counts below assume square tiles");
  Generator gen(17);
  const int64_t N = 256, M = 256, H = 2, D = 16;
  Tensor<float> q = randn<float>(Shape{1, H, N, D}, gen), k = randn<float>(Shape{1, H, M, D}, gen);
  const int64_t t = N / kTileQ;  // 4 tiles per side
  AttentionOptions<float> o;
  o.impl = AttentionImpl::flash;
  AttentionStats st;
  scaled_dot_product_attention(q, k, k, o, &st);
  EXPECT_EQ(st.tiles_computed, H * t * t);
  EXPECT_EQ(st.tiles_skipped, 0);
  o.causal = true;  // the lower triangle with its diagonal: t(t+1)/2 of t² tiles
  scaled_dot_product_attention(q, k, k, o, &st);
  EXPECT_EQ(st.tiles_computed, H * t * (t + 1) / 2);
  EXPECT_EQ(st.tiles_skipped, H * t * (t - 1) / 2);
  AttentionOptions<float> pad;  // keys >= 100 masked: key tiles 2, 3 are skipped for every query tile
  pad.impl = AttentionImpl::flash;
  pad.key_lengths = {100};
  scaled_dot_product_attention(q, k, k, pad, &st);
  EXPECT_EQ(st.tiles_computed, H * t * 2);
  EXPECT_EQ(st.tiles_skipped, H * t * 2);
  AttentionOptions<float> grp;  // two halves, block causal: query tiles 0,1 read key tiles 0,1 only
  grp.impl = AttentionImpl::flash;
  grp.group = block_causal(N, M, 2);
  scaled_dot_product_attention(q, k, k, grp, &st);
  EXPECT_EQ(st.tiles_computed, H * (2 * 2 + 2 * 4));
  EXPECT_EQ(st.tiles_skipped, H * 2 * 2);
}

TEST(Attention, RowWithNoKeyIsAValueError) {
  Generator gen(18);
  Tensor<float> q = randn<float>(Shape{1, 1, 5, 4}, gen), k = randn<float>(Shape{1, 1, 3, 4}, gen);
  for (AttentionImpl impl : {AttentionImpl::reference, AttentionImpl::flash}) {
    AttentionOptions<float> causal;  // N > M: queries 0 and 1 precede every key
    causal.impl = impl;
    causal.causal = true;
    EXPECT_THROW(scaled_dot_product_attention(q, k, k, causal), ValueError);
    AttentionOptions<float> pad;
    pad.impl = impl;
    pad.key_lengths = {0};
    EXPECT_THROW(scaled_dot_product_attention(q, k, k, pad), ValueError);
    AttentionOptions<float> grp;
    grp.impl = impl;
    grp.group = GroupMask{{2, 3}, {1, 2}, full<bool>(Shape{2, 2}, true)};
    grp.group->allowed.set({1, 0}, false);
    grp.group->allowed.set({1, 1}, false);
    EXPECT_THROW(scaled_dot_product_attention(q, k, k, grp), ValueError);
    AttentionOptions<float> bm;
    bm.impl = impl;
    bm.mask = full<bool>(Shape{5, 3}, true);
    for (int64_t j = 0; j < 3; ++j) bm.mask.set({4, j}, false);
    try {
      scaled_dot_product_attention(q, k, k, bm);
      ADD_FAILURE() << "no error for an all-masked row";
    } catch (const ValueError& e) {
      EXPECT_NE(std::string(e.what()).find("query 4"), std::string::npos) << e.what();
    }
    // Padding AND causal can empty a row neither empties alone.
    Tensor<float> q3 = randn<float>(Shape{1, 1, 3, 4}, gen);
    AttentionOptions<float> both;
    both.impl = impl;
    both.causal = true;
    both.key_lengths = {1};
    EXPECT_NO_THROW(scaled_dot_product_attention(q3, k, k, both));  // row 0 reads key 0
    AttentionOptions<float> grp2;
    grp2.impl = impl;
    grp2.key_lengths = {1};
    grp2.group = GroupMask{{1, 2}, {1, 2}, full<bool>(Shape{2, 2}, true)};
    grp2.group->allowed.set({1, 0}, false);  // rows 1, 2 read only keys 1, 2, which padding removes
    EXPECT_THROW(scaled_dot_product_attention(q3, k, k, grp2), ValueError);
  }
}

TEST(Attention, BadShapesAreShapeErrors) {
  Tensor<float> q = zeros<float>(Shape{1, 3, 4, 8}), k = zeros<float>(Shape{1, 2, 4, 8});
  EXPECT_THROW(scaled_dot_product_attention(q, k, k), ShapeError);  // 3 heads, 2 KV heads
  Tensor<float> k2 = zeros<float>(Shape{1, 3, 4, 7});
  EXPECT_THROW(scaled_dot_product_attention(q, k2, k2), ShapeError);
  AttentionOptions<float> o;
  o.bias = zeros<float>(Shape{5, 4});
  Tensor<float> k3 = zeros<float>(Shape{1, 3, 4, 8});
  EXPECT_THROW(scaled_dot_product_attention(q, k3, k3, o), ShapeError);
}

TEST(Attention, ThreadCountDoesNotChangeABit) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs 2 processors";
  Generator gen(19);
  int before = get_num_threads();
  // B·H = 2 (query-tile chunks and a fixed-order dK/dV sum over chunks and
  // GQA heads) and B·H = 8 (one task per head, direct).
  struct S {
    int64_t B, H, Hkv, N, M;
  };
  for (S s : {S{1, 2, 1, 200, 210}, S{2, 4, 4, 70, 90}}) {
    Tensor<float> q = randn<float>(Shape{s.B, s.H, s.N, 32}, gen), k = randn<float>(Shape{s.B, s.Hkv, s.M, 32}, gen),
                  v = randn<float>(Shape{s.B, s.Hkv, s.M, 32}, gen), g = randn<float>(Shape{s.B, s.H, s.N, 32}, gen);
    AttentionOptions<float> o;
    o.causal = true;
    o.bias = randn<float>(Shape{s.N, s.M}, gen);
    set_num_threads(1);
    Result one = run(AttentionImpl::flash, q, k, v, o, g);
    set_num_threads(2);
    Result two = run(AttentionImpl::flash, q, k, v, o, g);
    EXPECT_TRUE(bitwise_equal(one.out, two.out));
    EXPECT_TRUE(bitwise_equal(one.dq, two.dq));
    EXPECT_TRUE(bitwise_equal(one.dk, two.dk));
    EXPECT_TRUE(bitwise_equal(one.dv, two.dv));
    EXPECT_TRUE(bitwise_equal(one.dbias, two.dbias));
  }
  set_num_threads(before);
}

TEST(Attention, FlashRejectsCreateGraph) {
  Generator gen(20);
  Tensor<float> q = randn<float>(Shape{1, 1, 4, 4}, gen).requires_grad_();
  AttentionOptions<float> o;
  o.impl = AttentionImpl::flash;
  Tensor<float> out = scaled_dot_product_attention(q, q, q, o);
  EXPECT_THROW(sum(out).backward({false, true}), Error);
}

// Decoding with the cache: prefill P tokens, then one token at a time, equals
// causal attention over the whole sequence at once.
TEST(Attention, KVCacheDecodeMatchesFullSequence) {
  Generator gen(21);
  const int64_t B = 2, H = 4, Hkv = 2, L = 19, P = 7, D = 16, layers = 2;
  for (AttentionImpl impl : {AttentionImpl::reference, AttentionImpl::flash}) {
    KVCache<float> cache(layers);
    for (int64_t layer = 0; layer < layers; ++layer) {
      Tensor<float> q = randn<float>(Shape{B, H, L, D}, gen), k = randn<float>(Shape{B, Hkv, L, D}, gen),
                    v = randn<float>(Shape{B, Hkv, L, D}, gen);
      AttentionOptions<float> o;
      o.causal = true;
      o.impl = impl;
      Tensor<float> whole = scaled_dot_product_attention(q, k, v, o);
      std::vector<Tensor<float>> steps;
      cache.append(layer, k.slice(2, 0, P), v.slice(2, 0, P));
      steps.push_back(cache.attend(layer, q.slice(2, 0, P), o));
      for (int64_t t = P; t < L; ++t) {
        Tensor<float> before = cache.keys(layer);
        cache.append(layer, k.slice(2, t, t + 1), v.slice(2, t, t + 1));
        EXPECT_TRUE(bitwise_equal(before, k.slice(2, 0, t)));  // appends never change an earlier view
        steps.push_back(cache.attend(layer, q.slice(2, t, t + 1), o));
      }
      EXPECT_EQ(cache.length(layer), L);
      EXPECT_TRUE(bitwise_equal(cache.keys(layer), k));
      EXPECT_TRUE(bitwise_equal(cache.values(layer), v));
      expect_close(cat(steps, 2), whole, "decode vs full");
    }
    cache.clear();
    EXPECT_EQ(cache.length(0), 0);
  }
  KVCache<float> c(1);
  EXPECT_THROW(c.append(1, zeros<float>(Shape{1, 1, 1, 4}), zeros<float>(Shape{1, 1, 1, 4})), ValueError);
  c.append(0, zeros<float>(Shape{1, 1, 1, 4}), zeros<float>(Shape{1, 1, 1, 4}));
  EXPECT_THROW(c.append(0, zeros<float>(Shape{1, 2, 1, 4}), zeros<float>(Shape{1, 2, 1, 4})), ShapeError);
}

// The flash backward reads the forward's output; writing that output in place
// before backward (under NoGradGuard, where autograd does not refuse the
// write) would silently change the gradients. It is caught, as a saved input is.
TEST(Attention, FlashBackwardCatchesAnInPlaceWriteToItsOutput) {
  Generator gen(23);
  const int64_t H = 2, N = 32, D = 16;
  Tensor<float> q = randn<float>(Shape{1, H, N, D}, gen).requires_grad_();
  Tensor<float> qkv = randn<float>(Shape{1, N, 3 * H * D}, gen).requires_grad_();
  AttentionOptions<float> o;
  o.impl = AttentionImpl::flash;
  Tensor<float> out = scaled_dot_product_attention(q, q, q, o);
  Tensor<float> packed = scaled_dot_product_attention_packed(qkv, H, H, o);
  {
    NoGradGuard no_grad;
    out.mul_(2.0f);
    packed.mul_(2.0f);
  }
  for (Tensor<float>* t : {&out, &packed}) {
    try {
      sum(*t).backward();
      ADD_FAILURE() << "an in-place write to the attention output went unnoticed";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("modified in place"), std::string::npos) << e.what();
    }
  }
}

// The forward's softmax takes each query's maximum over a tile of scores from
// the score product's registers (gemm_tile's cmax): those maxima must be
// bitwise the product's column maxima, folded into the prior maximum, with
// the columns past c untouched, for every row blocking (6 rows, 5 + 5 for a
// remainder of 4, the rest) and every column kernel (64, 32, masked 16; the
// portable loop for double). A kernel that skipped a row block or a column
// vector would still give the right attention output (the softmax does not
// depend on its shift), so only this direct check can see it.
template <class T>
void expect_column_maxima_of_the_product() {
  Generator gen(7);
  for (int64_t r : {1, 2, 3, 4, 5, 6, 7, 10, 11, 16, 63, 64, 65})
    for (int64_t c : {1, 7, 16, 17, 32, 33, 48, 64, 65, 100})
      for (int64_t k : {1, 32}) {
        SCOPED_TRACE("r " + std::to_string(r) + " c " + std::to_string(c) + " k " + std::to_string(k));
        const std::vector<T> a = randn<T>(Shape{r, k}, gen).to_vector(), b = randn<T>(Shape{k, c}, gen).to_vector();
        std::vector<T> plain(static_cast<std::size_t>(r * c)), with(plain.size());
        const std::vector<T> prior = attention_test::column_maxima_prior<T>(c);
        std::vector<T> cmax = prior;
        detail::attn::gemm_tile<T>(r, c, k, a.data(), k, b.data(), c, plain.data(), c, false);
        detail::attn::gemm_tile<T>(r, c, k, a.data(), k, b.data(), c, with.data(), c, false, nullptr, cmax.data());
        EXPECT_EQ(std::memcmp(plain.data(), with.data(), plain.size() * sizeof(T)), 0) << "the product changed";
        EXPECT_EQ(attention_test::wrong_column_maxima(plain, r, c, prior, cmax), 0);
      }
}

TEST(TileKernels, ColumnMaximaAreThoseOfTheProduct) {
  expect_column_maxima_of_the_product<float>();
  expect_column_maxima_of_the_product<double>();
}

// lse_rows, the forward's base-2 log-sum-exp m + log2(l): log2 within 4·2^-24
// of its value relative (the AVX-512 series measures 2.7·2^-24 against
// log2 in double), exactly 0 at l = 1, over every binade of normal floats,
// l in [1, 4097] (what a softmax row sum can be) and just above 1; then the
// sum with m within one more rounding. n = 17,213 leaves a masked tail.
TEST(TileKernels, LogSumExpRowsMatchLog2) {
  std::vector<float> l;
  for (int e = -126; e < 127; ++e)
    for (int s = 0; s < 32; ++s) l.push_back(std::ldexp(1.0f + static_cast<float>(s) / 32.0f, e));
  Generator gen(3);
  for (float u : rand<float>(Shape{8000}, gen).to_vector()) l.push_back(1.0f + 4096.0f * u);
  for (int i = 0; i < 1117; ++i) l.push_back(1.0f + static_cast<float>(i) * 1.2e-7f);
  const int64_t n = static_cast<int64_t>(l.size());
  std::vector<float> zero(l.size(), 0.0f), lse(l.size());
  detail::attn::lse_rows(zero.data(), l.data(), n, lse.data());
  int64_t bad = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double want = std::log2(static_cast<double>(l[i]));
    bad += want == 0 ? lse[i] != 0.0f : std::abs(lse[i] - want) > 4 * std::ldexp(std::abs(want), -24);
  }
  EXPECT_EQ(bad, 0) << "of " << n;
  const std::vector<float> m = randn<float>(Shape{n}, gen).to_vector();
  std::vector<float> shifted(l.size());
  detail::attn::lse_rows(m.data(), l.data(), n, shifted.data());
  bad = 0;
  for (int64_t i = 0; i < n; ++i) {
    const double lg = std::log2(static_cast<double>(l[i])), want = m[i] + lg;
    bad += std::abs(shifted[i] - want) > std::ldexp(std::abs(want), -24) + 4 * std::ldexp(std::abs(lg), -24);
  }
  EXPECT_EQ(bad, 0) << "of " << n;
}
