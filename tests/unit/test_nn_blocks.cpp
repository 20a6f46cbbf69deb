// nn blocks: MultiHeadAttention, TransformerBlock, DiTBlock and
// AttentionPooling against naive computations and finite differences
// (double), DiT's identity start, KV-cache decoding.
#include <gtest/gtest.h>

#include "nn_test_helpers.hpp"

using namespace nn_test;

// ---------------------------------------------------------------- attention

TEST(NNAttention, SelfAttentionMatchesNaive) {
  Generator g(7);
  int64_t B = 2, N = 5, D = 8;
  auto x = rn({B, N, D}, g);
  struct Case {
    int64_t heads, kv_heads;
    std::optional<nn::NormKind> qk;
    bool causal;
  };
  for (const Case& c : {Case{2, 0, std::nullopt, false}, Case{4, 2, std::nullopt, true}, Case{4, 1, nn::NormKind::rms_norm, false},
                        Case{2, 2, nn::NormKind::layer_norm, true}}) {
    nn::MultiHeadAttention<double> a(attn_cfg(D, c.heads, c.kv_heads, false, c.qk), g);
    randomize(a, 20 + static_cast<uint64_t>(c.heads));
    strata::AttentionOptions<double> opt;
    opt.causal = c.causal;
    Vec want = naive_mha(x.to_vector(), x.to_vector(), B, N, N, a, c.causal);
    expect_near(a(x, opt).to_vector(), want, 1e-10, "self attention");
  }
  // Key padding passes through the options.
  nn::MultiHeadAttention<double> a(attn_cfg(D, 2), g);
  strata::AttentionOptions<double> opt;
  opt.key_lengths = {3, 5};
  expect_near(a(x, opt).to_vector(), naive_mha(x.to_vector(), x.to_vector(), B, N, N, a, false, {3, 5}), 1e-10,
              "key lengths");
}

TEST(NNAttention, NamesAndShapes) {
  Generator g(8);
  nn::MultiHeadAttention<double> s(attn_cfg(8, 4, 2, false, nn::NormKind::rms_norm), g);
  EXPECT_EQ(names_of(s.named_parameters()), (std::vector<std::string>{"qkv.weight", "qkv.bias", "q_norm.weight",
                                                                       "k_norm.weight", "proj.weight", "proj.bias"}));
  EXPECT_EQ(s.qkv->weight.shape(), (Shape{(4 + 2 * 2) * 2, 8}));
  nn::MultiHeadAttention<double> c(attn_cfg(8, 2, 0, true, std::nullopt, 6), g);
  EXPECT_EQ(names_of(c.named_parameters()),
            (std::vector<std::string>{"q.weight", "q.bias", "kv.weight", "kv.bias", "proj.weight", "proj.bias"}));
  EXPECT_EQ(c.kv->weight.shape(), (Shape{16, 6}));
  EXPECT_THROW(nn::MultiHeadAttention<double>(attn_cfg(8, 3), g), strata::ValueError);
  EXPECT_THROW(nn::MultiHeadAttention<double>(attn_cfg(8, 4, 3), g), strata::ValueError);
  EXPECT_THROW(s(rn({2, 3, 7}, g)), strata::ShapeError);
  EXPECT_THROW(s.forward(rn({2, 3, 8}, g), rn({2, 3, 8}, g)), strata::ValueError);  // not a cross module
  EXPECT_THROW(c.forward(rn({2, 3, 8}, g), rn({3, 4, 6}, g)), strata::ShapeError);  // batch mismatch
}

TEST(NNAttention, CrossAttentionMatchesNaive) {
  Generator g(9);
  int64_t B = 2, N = 3, M = 5, D = 8, C = 6;
  auto x = rn({B, N, D}, g), ctx = rn({B, M, C}, g);
  for (int64_t kvh : {0, 1}) {
    nn::MultiHeadAttention<double> a(attn_cfg(D, 2, kvh, true, nn::NormKind::layer_norm, C), g);
    randomize(a, 30);
    expect_near(a.forward(x, ctx).to_vector(), naive_mha(x.to_vector(), ctx.to_vector(), B, N, M, a), 1e-10, "cross");
  }
}

TEST(NNAttention, GradcheckSelfAndCross) {
  Generator g(10);
  auto x = rn_bnd_strided(2, 3, 4, g);
  ASSERT_FALSE(x.is_contiguous());
  nn::MultiHeadAttention<double> s(attn_cfg(4, 2, 1, false, nn::NormKind::rms_norm), g);
  randomize(s, 40);
  strata::AttentionOptions<double> causal;
  causal.causal = true;
  auto r = module_gradcheck(s, [&](const In& in) { return s(in[0], causal); }, {x});
  EXPECT_TRUE(r) << r;
  nn::MultiHeadAttention<double> c(attn_cfg(4, 2, 0, true, nn::NormKind::layer_norm, 3), g);
  randomize(c, 41);
  auto ctx = rn({2, 4, 3}, g);
  r = module_gradcheck(c, [&](const In& in) { return c.forward(in[0], in[1], reference_impl()); }, {x, ctx});
  EXPECT_TRUE(r) << r;
}

TEST(NNAttention, IncrementalDecodeWithKVCacheEqualsFullCausal) {
  Generator g(11);
  int64_t B = 2, N = 7, D = 8;
  auto x = rn({B, N, D}, g);
  nn::MultiHeadAttention<double> a(attn_cfg(D, 4, 2, false, nn::NormKind::rms_norm), g);
  randomize(a, 50);
  strata::AttentionOptions<double> causal;
  causal.causal = true;
  Vec full = a(x, causal).to_vector();
  strata::NoGradGuard ng;
  strata::KVCache<double> cache(2);
  std::vector<Tensor<double>> steps{a(x.narrow(1, 0, 3), causal, &cache, 1)};  // prefill 3 tokens
  EXPECT_EQ(cache.length(1), 3);
  EXPECT_EQ(cache.length(0), 0);
  for (int64_t t = 3; t < N; ++t) steps.push_back(a(x.narrow(1, t, 1), causal, &cache, 1));
  EXPECT_EQ(cache.length(1), N);
  expect_near(strata::cat(steps, 1).to_vector(), full, 1e-10, "decode");
  // Cross-attention reuses a cached context: the second call does not read it.
  nn::MultiHeadAttention<double> c(attn_cfg(D, 2, 0, true), g);
  auto ctx = rn({B, 4, D}, g);
  strata::KVCache<double> cc(1);
  Vec first = c.forward(x, ctx, {}, &cc, 0).to_vector();
  expect_near(c.forward(x, Tensor<double>(), {}, &cc, 0).to_vector(), first, 1e-12, "cached context");
  expect_near(first, naive_mha(x.to_vector(), ctx.to_vector(), B, N, 4, c), 1e-10, "cross cached naive");
}

// ---------------------------------------------------------------- transformer

TEST(NNTransformer, PreNormBlockMatchesComposition) {
  Generator g(12);
  int64_t B = 2, N = 4, D = 8;
  for (auto norm : {nn::NormKind::layer_norm, nn::NormKind::rms_norm}) {
    nn::TransformerConfig tc;
    tc.dim = D;
    tc.num_heads = 2;
    tc.mlp_hidden = 12;
    tc.norm = norm;
    tc.mlp = norm == nn::NormKind::rms_norm ? nn::MLPActivation::swiglu : nn::MLPActivation::gelu;
    nn::TransformerBlock<double> blk(tc, g);
    randomize(blk, 60);
    auto x = rn({B, N, D}, g);
    bool rms = norm == nn::NormKind::rms_norm;
    double eps = tc.norm_eps;
    Vec xv = x.to_vector();
    Vec n1 = naive_norm(xv, D, rms, eps, blk.norm1->weight, blk.norm1->bias);
    Vec a = naive_mha(n1, n1, B, N, N, *blk.attn, true);
    Vec h(xv.size());
    for (std::size_t i = 0; i < h.size(); ++i) h[i] = xv[i] + a[i];
    Vec m = naive_mlp(naive_norm(h, D, rms, eps, blk.norm2->weight, blk.norm2->bias), B * N, *blk.mlp);
    for (std::size_t i = 0; i < h.size(); ++i) h[i] += m[i];
    strata::AttentionOptions<double> causal;
    causal.causal = true;
    expect_near(blk(x, causal).to_vector(), h, 1e-10, "transformer block");
  }
}

TEST(NNTransformer, GradcheckAndKVCacheThroughBlocks) {
  Generator g(13);
  nn::TransformerConfig tc;
  tc.dim = 4;
  tc.num_heads = 2;
  tc.num_kv_heads = 1;
  tc.mlp_hidden = 6;
  tc.qk_norm = nn::NormKind::rms_norm;
  nn::TransformerBlock<double> blk(tc, g);
  randomize(blk, 61);
  auto x = rn_bnd_strided(1, 3, 4, g);
  ASSERT_FALSE(x.is_contiguous());
  auto r = module_gradcheck(blk, [&](const In& in) { return blk(in[0], reference_impl()); }, {x});
  EXPECT_TRUE(r) << r;

  // Two blocks, one cache with a layer each: decoding token by token equals
  // the full causal pass.
  nn::ModuleList<nn::TransformerBlock<double>, double> blocks;
  tc.dim = 8;
  for (int i = 0; i < 2; ++i) blocks.push_back(std::make_shared<nn::TransformerBlock<double>>(tc, g));
  strata::AttentionOptions<double> causal;
  causal.causal = true;
  auto xs = rn({2, 5, 8}, g);
  auto run = [&](Tensor<double> h, strata::KVCache<double>* cache) {
    for (std::size_t l = 0; l < blocks.size(); ++l) h = blocks[l]->forward(h, causal, cache, static_cast<int64_t>(l));
    return h;
  };
  Vec full = run(xs, nullptr).to_vector();
  strata::KVCache<double> cache(2);
  std::vector<Tensor<double>> outs;
  for (int64_t t = 0; t < 5; ++t) outs.push_back(run(xs.narrow(1, t, 1), &cache));
  expect_near(strata::cat(outs, 1).to_vector(), full, 1e-10, "decode through blocks");
}

// ---------------------------------------------------------------- DiT


TEST(NNDiT, IdentityAtInitAndNames) {
  Generator g(14);
  nn::DiTBlock<double> blk(dit_cfg(8, 2, 6), g);
  auto x = rn({2, 4, 8}, g);
  EXPECT_EQ(blk(x, rn({2, 6}, g)).to_vector(), x.to_vector());
  EXPECT_EQ(blk(x, rn({2, 2, 6}, g)).to_vector(), x.to_vector());
  EXPECT_EQ(blk(x, rn({2, 4, 6}, g)).to_vector(), x.to_vector());
  EXPECT_EQ(names_of(blk.named_parameters()),
            (std::vector<std::string>{"attn.qkv.weight", "attn.qkv.bias", "attn.proj.weight", "attn.proj.bias",
                                      "mlp.fc1.weight", "mlp.fc1.bias", "mlp.fc2.weight", "mlp.fc2.bias",
                                      "adaLN_modulation.1.weight", "adaLN_modulation.1.bias"}));
  for (double v : blk.modulation->weight.to_vector()) ASSERT_EQ(v, 0.0);
  for (double v : blk.attn->qkv->bias.to_vector()) ASSERT_EQ(v, 0.0);  // DiT's zero biases
  EXPECT_THROW(blk(x, rn({2, 3, 6}, g)), strata::ShapeError);  // 3 groups do not divide 4 tokens
  EXPECT_THROW(blk(x, rn({2, 5}, g)), strata::ShapeError);
}

TEST(NNDiT, GatesOpenAfterAStepThenShiftAndScaleReachTheOutput) {
  Generator g(15);
  int64_t B = 2, N = 4, D = 8;
  nn::DiTBlock<double> blk(dit_cfg(D, 2, 6), g);
  auto x = rn({B, N, D}, g), c = rn({B, 6}, g), target = rn({B, N, D}, g);
  auto loss = [&] { return strata::mse_loss(blk(x, c), target); };
  loss().backward();
  // Only the gate rows of the modulation get gradient at the zero start
  // (shift and scale act through a zero gate); attention and MLP get none.
  Vec gb = blk.modulation->bias.grad().to_vector();
  auto rows_norm = [&](const Vec& v, int64_t k) {
    double s = 0;
    for (int64_t d = 0; d < D; ++d) s += std::fabs(v[static_cast<std::size_t>(k * D + d)]);
    return s;
  };
  for (int64_t k : {0, 1, 3, 4}) EXPECT_EQ(rows_norm(gb, k), 0.0) << k;
  for (int64_t k : {2, 5}) EXPECT_GT(rows_norm(gb, k), 0.0) << k;
  Tensor<double> gq = blk.attn->qkv->weight.grad();
  if (gq.defined()) {
    for (double v : gq.to_vector()) ASSERT_EQ(v, 0.0);
  }
  {
    strata::NoGradGuard ng;
    for (auto& p : blk.parameters())
      if (p.grad().defined()) p.sub_(p.grad() * 0.5);
  }
  blk.zero_grad();
  Vec after = blk(x, c).to_vector();
  EXPECT_NE(after, x.to_vector());
  expect_near(after, naive_dit(x.to_vector(), c.to_vector(), B, N, 1, blk), 1e-10, "after step");
  loss().backward();
  gb = blk.modulation->bias.grad().to_vector();
  for (int64_t k = 0; k < 6; ++k) EXPECT_GT(rows_norm(gb, k), 0.0) << k;
}

TEST(NNDiT, MatchesNaiveForPerSampleAndPerGroupConditioning) {
  Generator g(16);
  int64_t B = 2, N = 6, D = 8;
  nn::DiTBlock<double> blk(dit_cfg(D, 2, 5), g);
  randomize(blk, 70, 0.3);
  auto x = rn({B, N, D}, g);
  for (int64_t G : {1, 3, 6}) {
    auto c = G == 1 ? rn({B, 5}, g) : rn({B, G, 5}, g);
    expect_near(blk(x, c).to_vector(), naive_dit(x.to_vector(), c.to_vector(), B, N, G, blk), 1e-10, "dit");
  }
}

TEST(NNDiT, Gradcheck) {
  Generator g(17);
  nn::DiTBlock<double> blk(dit_cfg(4, 2, 3), g);
  randomize(blk, 71, 0.3);
  auto x = rn_bnd_strided(1, 4, 4, g);
  ASSERT_FALSE(x.is_contiguous());
  auto c = rn({1, 2, 3}, g);
  auto r = module_gradcheck(blk, [&](const In& in) { return blk(in[0], in[1], reference_impl()); }, {x, c});
  EXPECT_TRUE(r) << r;
}

// forward_kv: the mixture-of-transformers path. Stream B (width 6) reads
// stream A's (width 8) keys/values of the same layer; both have 2 heads of 3.
TEST(NNDiT, ForwardKvExposesKeysAndReadsAnotherStreamsPrefix) {
  Generator g(19);
  const int64_t B = 2, Na = 3, Nb = 4;
  nn::DiTConfig ca = dit_cfg(8, 2, 5), cb = dit_cfg(6, 2, 5);
  ca.head_dim = cb.head_dim = 3;
  ca.qk_norm = cb.qk_norm = nn::NormKind::rms_norm;
  nn::DiTBlock<double> a(ca, g), b(cb, g);
  randomize(a, 72, 0.3);
  randomize(b, 73, 0.3);
  auto xa = rn({B, Na, 8}, g), xb = rn({B, Nb, 6}, g), c = rn({B, 5}, g);

  auto ra = a.forward_kv(xa, c);
  EXPECT_EQ(ra.x.to_vector(), a(xa, c).to_vector());  // the same block
  ASSERT_EQ(ra.own.keys.shape(), (Shape{B, 2, Na, 3}));
  ASSERT_EQ(ra.own.values.shape(), (Shape{B, 2, Na, 3}));

  // A prefix the mask hides changes nothing; a visible one does.
  strata::AttentionOptions<double> hide;
  strata::GroupMask m;
  m.query_group_sizes = {Nb};
  m.key_group_sizes = {Na, Nb};
  m.allowed = strata::Tensor<bool>(Shape{1, 2});
  m.allowed.set({0, 0}, false);
  m.allowed.set({0, 1}, true);
  hide.group = m;
  const Vec alone = b.forward_kv(xb, c).x.to_vector();
  expect_near(b.forward_kv(xb, c, &ra.own, hide).x.to_vector(), alone, 1e-12, "hidden prefix");
  const Vec joint = b.forward_kv(xb, c, &ra.own).x.to_vector();
  double diff = 0;
  for (std::size_t i = 0; i < joint.size(); ++i) diff = std::max(diff, std::fabs(joint[i] - alone[i]));
  EXPECT_GT(diff, 1e-3);
  // B's own keys do not depend on the prefix (they come from xb alone).
  EXPECT_EQ(b.forward_kv(xb, c, &ra.own).own.keys.to_vector(), b.forward_kv(xb, c).own.keys.to_vector());

  strata::nn::AttentionKV<double> bad{rn({B, 2, Na, 4}, g), rn({B, 2, Na, 4}, g)};
  EXPECT_THROW(b.forward_kv(xb, c, &bad), strata::ShapeError);

  // Gradient reaches the prefix (it stays in the graph, unlike a KV cache).
  auto r = module_gradcheck(
      b,
      [&](const In& in) {
        strata::nn::AttentionKV<double> kv{in[2], in[3]};
        return b.forward_kv(in[0], in[1], &kv, reference_impl()).x;
      },
      {rn({1, Nb, 6}, g), rn({1, 5}, g), rn({1, 2, Na, 3}, g), rn({1, 2, Na, 3}, g)});
  EXPECT_TRUE(r) << r;
}

// ---------------------------------------------------------------- pooling

TEST(NNPooling, MatchesNaiveMasksPaddingAndGradcheck) {
  Generator g(18);
  nn::AttentionPoolingConfig pc;
  pc.num_queries = 3;
  pc.dim = 4;
  pc.num_heads = 2;
  pc.kv_dim = 5;
  nn::AttentionPooling<double> pool(pc, g);
  randomize(pool, 80);
  EXPECT_EQ(names_of(pool.named_parameters()),
            (std::vector<std::string>{"query", "norm.weight", "norm.bias", "attn.q.weight", "attn.q.bias",
                                      "attn.kv.weight", "attn.kv.bias", "attn.proj.weight", "attn.proj.bias"}));
  int64_t B = 2, M = 6;
  auto tok = rn({B, M, 5}, g);
  strata::AttentionOptions<double> opt;
  opt.key_lengths = {4, 6};
  auto y = pool(tok, opt);
  ASSERT_EQ(y.shape(), (Shape{B, 3, 4}));
  Vec qv = pool.query.to_vector(), qb;
  for (int64_t b = 0; b < B; ++b) qb.insert(qb.end(), qv.begin(), qv.end());
  Vec kn = naive_norm(tok.to_vector(), 5, false, 1e-5, pool.norm->weight, pool.norm->bias);
  expect_near(y.to_vector(), naive_mha(qb, kn, B, 3, M, *pool.attn, false, {4, 6}), 1e-10, "pool");
  // A padded token does not change the result.
  auto tok2 = tok.clone();
  {
    strata::NoGradGuard ng;
    tok2.narrow(1, 4, 2).select(0, 0).fill_(9.0);
  }
  expect_near(pool(tok2, opt).to_vector(), y.to_vector(), 1e-12, "padding");
  auto small = rn({1, 3, 5}, g);
  auto r = module_gradcheck(pool, [&](const In& in) { return pool(in[0], reference_impl()); }, {small});
  EXPECT_TRUE(r) << r;
}

