// nn layers: each module against a naive loop computation, gradients of
// inputs AND parameters against finite differences (double), state_dict
// names and round trip, freezing, DiT's identity start, KV-cache decoding.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <strata/nn.hpp>
#include <strata/strata.hpp>
#include <vector>

using strata::Generator;
using strata::Shape;
using strata::Tensor;
using In = std::vector<Tensor<double>>;
using Vec = std::vector<double>;
namespace nn = strata::nn;

namespace {

Tensor<double> rn(const Shape& s, Generator& g) { return strata::randn<double>(s, g); }

// [B, N, d] that is a view (not contiguous): transposed when B > 1, every other feature otherwise.
Tensor<double> rn_bnd_strided(int64_t b, int64_t n, int64_t d, Generator& g) {
  if (b > 1) return strata::randn<double>({n, b, d}, g).transpose(0, 1);
  return strata::randn<double>({b, n, 2 * d}, g).slice(2, 0, 2 * d, 2);
}

void expect_near(const Vec& got, const Vec& want, double tol, const char* what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (std::size_t i = 0; i < got.size(); ++i) ASSERT_NEAR(got[i], want[i], tol) << what << " at " << i;
}

// ---- naive references on flat row-major vectors

// x: [rows, in], w: [out, in], b: [out] or empty -> [rows, out]
Vec naive_linear(const Vec& x, int64_t rows, const Tensor<double>& w, const Tensor<double>& b) {
  int64_t out = w.size(0), in = w.size(1);
  Vec wv = w.to_vector(), bv = b.defined() ? b.to_vector() : Vec(static_cast<std::size_t>(out), 0.0), y;
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t o = 0; o < out; ++o) {
      double s = bv[static_cast<std::size_t>(o)];
      for (int64_t i = 0; i < in; ++i) s += x[static_cast<std::size_t>(r * in + i)] * wv[static_cast<std::size_t>(o * in + i)];
      y.push_back(s);
    }
  return y;
}
Vec naive_linear(const Vec& x, int64_t rows, const nn::Linear<double>& l) { return naive_linear(x, rows, l.weight, l.bias); }

// Row-wise over the last `d` values: layer norm (rms = false) or RMS norm.
Vec naive_norm(const Vec& x, int64_t d, bool rms, double eps, const Tensor<double>& w, const Tensor<double>& b) {
  Vec y(x.size());
  Vec wv = w.defined() ? w.to_vector() : Vec(static_cast<std::size_t>(d), 1.0);
  Vec bv = b.defined() ? b.to_vector() : Vec(static_cast<std::size_t>(d), 0.0);
  for (std::size_t r = 0; r < x.size() / static_cast<std::size_t>(d); ++r) {
    const double* p = x.data() + r * static_cast<std::size_t>(d);
    double mu = 0, var = 0;
    if (!rms)
      for (int64_t i = 0; i < d; ++i) mu += p[i] / static_cast<double>(d);
    for (int64_t i = 0; i < d; ++i) var += (p[i] - mu) * (p[i] - mu) / static_cast<double>(d);
    for (int64_t i = 0; i < d; ++i)
      y[r * static_cast<std::size_t>(d) + static_cast<std::size_t>(i)] =
          (p[i] - mu) / std::sqrt(var + eps) * wv[static_cast<std::size_t>(i)] + bv[static_cast<std::size_t>(i)];
  }
  return y;
}

double gelu_erf(double v) { return 0.5 * v * (1 + std::erf(v / std::sqrt(2.0))); }
double gelu_tanh(double v) { return 0.5 * v * (1 + std::tanh(std::sqrt(2 / M_PI) * (v + 0.044715 * v * v * v))); }
double silu(double v) { return v / (1 + std::exp(-v)); }

Vec naive_mlp(const Vec& x, int64_t rows, const nn::MLP<double>& m) {
  Vec h;
  if (m.activation() == nn::MLPActivation::swiglu) {
    Vec g = naive_linear(x, rows, *m.fc1_g), u = naive_linear(x, rows, *m.fc1_x);
    for (std::size_t i = 0; i < g.size(); ++i) h.push_back(silu(g[i]) * u[i]);
  } else {
    h = naive_linear(x, rows, *m.fc1);
    for (auto& v : h) v = m.activation() == nn::MLPActivation::gelu ? gelu_erf(v) : gelu_tanh(v);
  }
  return naive_linear(h, rows, *m.fc2);
}

// Multi-head attention by loops. x: [B, N, dim], ctx: [B, M, kv_dim] (ctx == x for self-attention).
// key_len: per batch element, keys j >= key_len[b] are masked; causal is bottom-right aligned.
Vec naive_mha(const Vec& x, const Vec& ctx, int64_t B, int64_t N, int64_t M, const nn::MultiHeadAttention<double>& a,
              bool causal = false, const std::vector<int64_t>& key_len = {}) {
  const auto& c = a.config();
  int64_t H = c.num_heads, Hkv = c.num_kv_heads, Dh = c.head_dim;
  Vec q, k, v;
  if (c.cross) {
    q = naive_linear(x, B * N, *a.q);
    Vec kvv = naive_linear(ctx, B * M, *a.kv);
    for (int64_t r = 0; r < B * M; ++r)
      for (int64_t f = 0; f < 2 * Hkv * Dh; ++f)
        (f < Hkv * Dh ? k : v).push_back(kvv[static_cast<std::size_t>(r * 2 * Hkv * Dh + f)]);
  } else {
    Vec all = naive_linear(x, B * N, *a.qkv);
    int64_t w = (H + 2 * Hkv) * Dh;
    for (int64_t r = 0; r < B * N; ++r)
      for (int64_t f = 0; f < w; ++f) {
        double val = all[static_cast<std::size_t>(r * w + f)];
        (f < H * Dh ? q : f < (H + Hkv) * Dh ? k : v).push_back(val);
      }
  }
  if (a.q_norm) {
    bool rms = a.q_norm->kind() == nn::NormKind::rms_norm;
    q = naive_norm(q, Dh, rms, c.qk_norm_eps, a.q_norm->weight, a.q_norm->bias);
    k = naive_norm(k, Dh, rms, c.qk_norm_eps, a.k_norm->weight, a.k_norm->bias);
  }
  Vec o(static_cast<std::size_t>(B * N * H * Dh), 0.0);
  double scale = 1 / std::sqrt(static_cast<double>(Dh));
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < H; ++h) {
      int64_t hk = h / (H / Hkv);
      for (int64_t i = 0; i < N; ++i) {
        Vec s(static_cast<std::size_t>(M), -INFINITY);
        double mx = -INFINITY;
        for (int64_t j = 0; j < M; ++j) {
          if (causal && j > i + M - N) continue;
          if (!key_len.empty() && j >= key_len[static_cast<std::size_t>(b)]) continue;
          double d = 0;
          for (int64_t e = 0; e < Dh; ++e)
            d += q[static_cast<std::size_t>(((b * N + i) * H + h) * Dh + e)] *
                 k[static_cast<std::size_t>(((b * M + j) * Hkv + hk) * Dh + e)];
          s[static_cast<std::size_t>(j)] = d * scale;
          mx = std::max(mx, d * scale);
        }
        double z = 0;
        for (auto& sv : s) z += (sv = std::exp(sv - mx));
        for (int64_t j = 0; j < M; ++j)
          for (int64_t e = 0; e < Dh; ++e)
            o[static_cast<std::size_t>(((b * N + i) * H + h) * Dh + e)] +=
                s[static_cast<std::size_t>(j)] / z * v[static_cast<std::size_t>(((b * M + j) * Hkv + hk) * Dh + e)];
      }
    }
  return naive_linear(o, B * N, *a.proj);
}

// gradcheck of f(xs) with respect to xs AND every parameter of m. gradcheck
// perturbs the storage it is given, which for a parameter is the module's
// own, so its finite differences see the module change. The analytic
// gradient of a parameter is brought to gradcheck's leaf by a term
// J·(leaf - leaf.detach()) that is zero in value, with J the Jacobian of the
// output with respect to the parameter taken by autograd (one backward per
// output element; the sizes here are tiny).
template <class F>
strata::GradcheckResult module_gradcheck(nn::Module<double>& m, F f, const In& xs, strata::GradcheckOptions opt = {}) {
  In params = m.parameters();
  In inputs = xs;
  inputs.insert(inputs.end(), params.begin(), params.end());
  std::size_t nx = xs.size();
  auto fn = [&](const In& in) {
    In xin(in.begin(), in.begin() + static_cast<std::ptrdiff_t>(nx));
    Tensor<double> out = f(xin);
    if (!strata::is_grad_enabled()) return out;
    In xd;
    for (const auto& x : xin) xd.push_back(x.detach());
    Tensor<double> od = f(xd);  // depends on the parameters only
    int64_t n = od.numel();
    std::vector<Vec> jac(params.size());
    for (int64_t e = 0; e < n; ++e) {
      m.zero_grad();
      Vec seed(static_cast<std::size_t>(n), 0.0);
      seed[static_cast<std::size_t>(e)] = 1.0;
      od.backward(strata::from_vector<double>(seed, od.shape()), {.retain_graph = true});
      for (std::size_t k = 0; k < params.size(); ++k) {
        Tensor<double> g = params[k].grad();
        Vec gv = g.defined() ? g.to_vector() : Vec(static_cast<std::size_t>(params[k].numel()), 0.0);
        jac[k].insert(jac[k].end(), gv.begin(), gv.end());
      }
    }
    m.zero_grad();
    Tensor<double> res = out;
    for (std::size_t k = 0; k < params.size(); ++k) {
      const Tensor<double>& leaf = in[nx + k];
      Tensor<double> j = strata::from_vector<double>(jac[k], {n, params[k].numel()});
      Tensor<double> delta = strata::sub(leaf, leaf.detach()).reshape({-1, 1});
      res = strata::add(res, strata::matmul(j, delta).reshape(out.shape().vec()));
    }
    return res;
  };
  return strata::gradcheck(fn, inputs, opt);
}

nn::AttentionConfig attn_cfg(int64_t dim, int64_t heads, int64_t kv_heads = 0, bool cross = false,
                             std::optional<nn::NormKind> qk = std::nullopt, int64_t kv_dim = 0) {
  nn::AttentionConfig c;
  c.dim = dim;
  c.num_heads = heads;
  c.num_kv_heads = kv_heads;
  c.cross = cross;
  c.qk_norm = qk;
  c.kv_dim = kv_dim;
  return c;
}

// The reference kernel: the module gradchecks below run hundreds of tiny
// forwards, where the flash kernel's per-call parallel region dominates on a
// loaded machine. (Self-attention's gradcheck keeps the automatic choice, so
// the flash backward is checked through a module too.)
strata::AttentionOptions<double> reference_impl() {
  strata::AttentionOptions<double> o;
  o.impl = strata::AttentionImpl::reference;
  return o;
}

std::vector<std::string> names_of(const nn::NamedTensors<double>& nt) {
  std::vector<std::string> out;
  for (const auto& [n, t] : nt) out.push_back(n);
  return out;
}

// Random values in every parameter (biases and norm weights start at 0 / 1,
// which would hide mistakes).
void randomize(nn::Module<double>& m, uint64_t seed, double std = 0.5) {
  Generator g(seed);
  for (auto& p : m.parameters()) nn::init::assign_(p, strata::randn<double>(p.shape(), g) * std);
}

}  // namespace

// ---------------------------------------------------------------- init

TEST(NNInit, SeededModulesAreReproducible) {
  Generator g1(7), g2(7), g3(8);
  nn::TransformerConfig tc;
  tc.dim = 8;
  tc.num_heads = 2;
  nn::TransformerBlock<double> a(tc, g1), b(tc, g2), c(tc, g3);
  auto pa = a.parameters(), pb = b.parameters(), pc = c.parameters();
  ASSERT_EQ(pa.size(), pb.size());
  bool any_diff = false;
  for (std::size_t i = 0; i < pa.size(); ++i) {
    EXPECT_EQ(pa[i].to_vector(), pb[i].to_vector()) << i;
    any_diff |= pa[i].to_vector() != pc[i].to_vector();
  }
  EXPECT_TRUE(any_diff);
}

TEST(NNInit, XavierTruncNormalAndZeros) {
  Generator g(1);
  auto w = strata::zeros<double>({64, 32});
  nn::init::xavier_uniform_(w, g);
  double a = std::sqrt(6.0 / 96.0), mx = 0, var = 0;
  for (double v : w.to_vector()) {
    mx = std::max(mx, std::fabs(v));
    var += v * v / static_cast<double>(w.numel());
  }
  EXPECT_LE(mx, a);
  EXPECT_GT(mx, 0.9 * a);
  EXPECT_NEAR(var, a * a / 3, 0.1 * a * a / 3);  // variance of U(-a, a)
  auto t = strata::zeros<double>({4000});
  nn::init::trunc_normal_(t, g, 0.0, 0.02, -0.04, 0.04);
  double m2 = 0;
  for (double v : t.to_vector()) {
    ASSERT_LE(std::fabs(v), 0.04);
    m2 += v * v / 4000.0;
  }
  EXPECT_NEAR(std::sqrt(m2), 0.02 * 0.8796, 0.002);  // std of N(0, σ²) truncated at ±2σ
  nn::init::zeros_(w);
  for (double v : w.to_vector()) ASSERT_EQ(v, 0.0);
  EXPECT_THROW(nn::init::assign_(w, strata::zeros<double>({2, 2})), strata::ShapeError);
}

// ---------------------------------------------------------------- Embedding

TEST(NNEmbedding, LookupAndScatterAddGradient) {
  Generator g(2);
  nn::Embedding<double> e(5, 3, g);
  auto idx = strata::from_vector<int64_t>({4, 1, 1, 0, 4, 4}, {2, 3});
  auto y = e(idx);
  ASSERT_EQ(y.shape(), (Shape{2, 3, 3}));
  Vec w = e.weight.to_vector(), yv = y.to_vector();
  std::vector<int64_t> iv = idx.to_vector();
  for (std::size_t r = 0; r < 6; ++r)
    for (std::size_t c = 0; c < 3; ++c) EXPECT_EQ(yv[r * 3 + c], w[static_cast<std::size_t>(iv[r]) * 3 + c]);
  // d sum(y · s) / d weight[row] = sum of s over the positions holding row.
  auto s = rn({2, 3, 3}, g);
  strata::sum(strata::mul(y, s)).backward();
  Vec gw = e.weight.grad().to_vector(), sv = s.to_vector();
  for (int64_t row = 0; row < 5; ++row)
    for (std::size_t c = 0; c < 3; ++c) {
      double want = 0;
      for (std::size_t r = 0; r < 6; ++r)
        if (iv[r] == row) want += sv[r * 3 + c];
      EXPECT_NEAR(gw[static_cast<std::size_t>(row) * 3 + c], want, 1e-12);
    }
  EXPECT_THROW(e(strata::from_vector<int64_t>({5}, {1})), strata::Error);
  auto r = module_gradcheck(e, [&](const In&) { return e(idx); }, {});
  EXPECT_TRUE(r) << r;
}

// ---------------------------------------------------------------- norms

TEST(NNNorm, LayerNormAndRMSNormMatchNaive) {
  Generator g(3);
  auto x = rn({2, 3, 6}, g);
  nn::LayerNorm<double> ln(6), ln_plain(6, 1e-5, false);
  nn::RMSNorm<double> rms(6);
  randomize(ln, 11);
  randomize(rms, 12);
  EXPECT_EQ(names_of(ln.named_parameters()), (std::vector<std::string>{"weight", "bias"}));
  EXPECT_TRUE(ln_plain.parameters().empty());
  EXPECT_EQ(names_of(rms.named_parameters()), (std::vector<std::string>{"weight"}));
  expect_near(ln(x).to_vector(), naive_norm(x.to_vector(), 6, false, 1e-5, ln.weight, ln.bias), 1e-12, "ln");
  expect_near(ln_plain(x).to_vector(), naive_norm(x.to_vector(), 6, false, 1e-5, {}, {}), 1e-12, "ln plain");
  expect_near(rms(x).to_vector(), naive_norm(x.to_vector(), 6, true, 1e-6, rms.weight, {}), 1e-12, "rms");
  nn::Norm<double> nr(nn::NormKind::rms_norm, 6, 1e-6);
  EXPECT_EQ(names_of(nr.named_parameters()), (std::vector<std::string>{"weight"}));
  EXPECT_THROW(ln(rn({2, 5}, g)), strata::ShapeError);
}

TEST(NNNorm, GradcheckInputsAndParameters) {
  Generator g(4);
  auto x = rn_bnd_strided(2, 3, 4, g);
  ASSERT_FALSE(x.is_contiguous());
  nn::LayerNorm<double> ln(4);
  nn::RMSNorm<double> rms(4);
  randomize(ln, 13);
  randomize(rms, 14);
  auto r = module_gradcheck(ln, [&](const In& in) { return ln(in[0]); }, {x});
  EXPECT_TRUE(r) << r;
  r = module_gradcheck(rms, [&](const In& in) { return rms(in[0]); }, {x});
  EXPECT_TRUE(r) << r;
}

// ---------------------------------------------------------------- MLP

TEST(NNMLP, GeluAndSwiGLUMatchNaive) {
  Generator g(5);
  auto x = rn({2, 3, 4}, g);
  for (auto act : {nn::MLPActivation::gelu, nn::MLPActivation::gelu_tanh, nn::MLPActivation::swiglu}) {
    nn::MLP<double> m(4, 6, g, act, 5);
    expect_near(m(x).to_vector(), naive_mlp(x.to_vector(), 6, m), 1e-12, "mlp");
    EXPECT_EQ(m(x).shape(), (Shape{2, 3, 5}));
    auto names = names_of(m.named_parameters());
    if (act == nn::MLPActivation::swiglu)
      EXPECT_EQ(names, (std::vector<std::string>{"fc1_g.weight", "fc1_g.bias", "fc1_x.weight", "fc1_x.bias",
                                                 "fc2.weight", "fc2.bias"}));
    else
      EXPECT_EQ(names, (std::vector<std::string>{"fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias"}));
  }
}

TEST(NNMLP, Gradcheck) {
  Generator g(6);
  auto x = rn_bnd_strided(2, 2, 3, g);
  ASSERT_FALSE(x.is_contiguous());
  for (auto act : {nn::MLPActivation::gelu, nn::MLPActivation::swiglu}) {
    nn::MLP<double> m(3, 4, g, act);
    auto r = module_gradcheck(m, [&](const In& in) { return m(in[0]); }, {x});
    EXPECT_TRUE(r) << r;
  }
}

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

namespace {
nn::DiTConfig dit_cfg(int64_t dim, int64_t heads, int64_t cond) {
  nn::DiTConfig c;
  c.dim = dim;
  c.num_heads = heads;
  c.cond_dim = cond;
  c.mlp_ratio = 2.0;
  return c;
}

// The adaLN-Zero formula by loops; c is [B, G, d_c] (G = 1 for per-sample).
Vec naive_dit(const Vec& x, const Vec& c, int64_t B, int64_t N, int64_t G, const nn::DiTBlock<double>& blk) {
  int64_t D = blk.modulation->out_features() / 6, L = N / G;
  Vec cs = c;
  for (auto& v : cs) v = silu(v);
  Vec mod = naive_linear(cs, B * G, *blk.modulation);  // [B*G, 6D]
  auto at = [&](int64_t b, int64_t n, int64_t k, int64_t d) {
    return mod[static_cast<std::size_t>((b * G + n / L) * 6 * D + k * D + d)];
  };
  auto modulate = [&](const Vec& h, int64_t ks) {
    Vec o = naive_norm(h, D, false, 1e-6, {}, {});
    for (int64_t b = 0; b < B; ++b)
      for (int64_t n = 0; n < N; ++n)
        for (int64_t d = 0; d < D; ++d) {
          auto i = static_cast<std::size_t>((b * N + n) * D + d);
          o[i] = o[i] * (1 + at(b, n, ks + 1, d)) + at(b, n, ks, d);
        }
    return o;
  };
  auto gated_add = [&](Vec& h, const Vec& y, int64_t kg) {
    for (int64_t b = 0; b < B; ++b)
      for (int64_t n = 0; n < N; ++n)
        for (int64_t d = 0; d < D; ++d) {
          auto i = static_cast<std::size_t>((b * N + n) * D + d);
          h[i] += at(b, n, kg, d) * y[i];
        }
  };
  Vec h = x;
  Vec m1 = modulate(h, 0);
  gated_add(h, naive_mha(m1, m1, B, N, N, *blk.attn), 2);
  gated_add(h, naive_mlp(modulate(h, 3), B * N, *blk.mlp), 5);
  return h;
}
}  // namespace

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

// ---------------------------------------------------------------- positional / timestep

TEST(NNPosEmbed, SinCosTablesHandComputed) {
  auto e = nn::sincos_1d<double>(4, 3);  // freqs 1, 1/100
  ASSERT_EQ(e.shape(), (Shape{3, 4}));
  for (int64_t p = 0; p < 3; ++p) {
    double t = static_cast<double>(p);
    EXPECT_NEAR(e(p, 0), std::sin(t), 1e-12);
    EXPECT_NEAR(e(p, 1), std::sin(t / 100), 1e-12);
    EXPECT_NEAR(e(p, 2), std::cos(t), 1e-12);
    EXPECT_NEAR(e(p, 3), std::cos(t / 100), 1e-12);
  }
  auto e2 = nn::sincos_2d<double>(8, 2, 3);  // 2 rows, 3 columns
  ASSERT_EQ(e2.shape(), (Shape{6, 8}));
  auto col = nn::sincos_1d<double>(4, 3), row = nn::sincos_1d<double>(4, 2);
  for (int64_t r = 0; r < 2; ++r)
    for (int64_t c = 0; c < 3; ++c)
      for (int64_t i = 0; i < 4; ++i) {
        EXPECT_EQ(e2(r * 3 + c, i), col(c, i));
        EXPECT_EQ(e2(r * 3 + c, 4 + i), row(r, i));
      }
  EXPECT_THROW(nn::sincos_1d<double>(3, 2), strata::ValueError);
  EXPECT_THROW(nn::sincos_2d<double>(6, 2, 2), strata::ValueError);
}

TEST(NNPosEmbed, TimestepFrequenciesAndEmbedding) {
  auto t = strata::from_vector<double>({0.0, 2.5, 500.0}, {3});
  auto f = nn::timestep_frequencies(t, 5);  // half = 2: freqs 1 and 10000^(-1/2); odd dim pads a zero
  ASSERT_EQ(f.shape(), (Shape{3, 5}));
  for (int64_t n = 0; n < 3; ++n) {
    double tv = t(n);
    EXPECT_NEAR(f(n, 0), std::cos(tv), 1e-12);
    EXPECT_NEAR(f(n, 1), std::cos(tv / 100), 1e-12);
    EXPECT_NEAR(f(n, 2), std::sin(tv), 1e-12);
    EXPECT_NEAR(f(n, 3), std::sin(tv / 100), 1e-12);
    EXPECT_EQ(f(n, 4), 0.0);
  }
  Generator g(19);
  nn::TimestepEmbedding<double> te(6, g, 8);
  EXPECT_EQ(names_of(te.named_parameters()),
            (std::vector<std::string>{"mlp.0.weight", "mlp.0.bias", "mlp.2.weight", "mlp.2.bias"}));
  randomize(te, 90);
  Vec h = naive_linear(nn::timestep_frequencies(t, 8).to_vector(), 3, *te.fc1);
  for (auto& v : h) v = silu(v);
  auto y = te(t);
  ASSERT_EQ(y.shape(), (Shape{3, 6}));
  expect_near(y.to_vector(), naive_linear(h, 3, *te.fc2), 1e-12, "timestep embedding");
  auto r = module_gradcheck(te, [&](const In&) { return te(t); }, {});
  EXPECT_TRUE(r) << r;
}

// ---------------------------------------------------------------- state_dict, freezing

namespace {
struct TinyModel : nn::Module<double> {
  std::shared_ptr<nn::ModuleList<nn::TransformerBlock<double>, double>> blocks;
  std::shared_ptr<nn::Embedding<double>> embed;
  TinyModel(Generator& g) {
    embed = register_module("embed", std::make_shared<nn::Embedding<double>>(10, 8, g));
    blocks = register_module("blocks", std::make_shared<nn::ModuleList<nn::TransformerBlock<double>, double>>());
    nn::TransformerConfig tc;
    tc.dim = 8;
    tc.num_heads = 2;
    tc.mlp_hidden = 16;
    for (int i = 0; i < 2; ++i) blocks->push_back(std::make_shared<nn::TransformerBlock<double>>(tc, g));
  }
  Tensor<double> forward(const Tensor<int64_t>& idx) const {
    Tensor<double> h = embed->forward(idx);
    for (const auto& b : *blocks) h = b->forward(h);
    return h;
  }
};
}  // namespace

TEST(NNStateDict, DottedNamesAndRoundTrip) {
  Generator g1(20), g2(21);
  TinyModel a(g1), b(g2);
  auto names = names_of(a.state_dict());
  auto has = [&](const std::string& n) { return std::find(names.begin(), names.end(), n) != names.end(); };
  for (const char* n : {"embed.weight", "blocks.0.norm1.weight", "blocks.0.attn.qkv.weight", "blocks.0.attn.proj.bias",
                        "blocks.1.mlp.fc1.weight", "blocks.1.norm2.bias"})
    EXPECT_TRUE(has(n)) << n;
  EXPECT_EQ(names.size(), 1u + 2u * 12u);
  auto idx = strata::from_vector<int64_t>({1, 5, 7, 2, 0, 9}, {2, 3});
  Vec ya = a.forward(idx).to_vector();
  EXPECT_NE(b.forward(idx).to_vector(), ya);
  // Round trip through copies (not aliases of a's tensors).
  nn::StateDict<double> sd;
  for (const auto& [k, t] : a.state_dict()) sd.emplace_back(k, t.clone().detach());
  b.load_state_dict(sd);
  EXPECT_EQ(b.forward(idx).to_vector(), ya);
  // A wrong shape names the key.
  auto bad = sd;
  bad[2].second = strata::zeros<double>({3});
  try {
    b.load_state_dict(bad);
    FAIL() << "expected a ShapeError";
  } catch (const strata::ShapeError& e) {
    EXPECT_NE(std::string(e.what()).find(bad[2].first), std::string::npos) << e.what();
  }
}

TEST(NNFreeze, FrozenBlockPassesGradientToInputButTakesNone) {
  Generator g(22);
  nn::TransformerConfig tc;
  tc.dim = 8;
  tc.num_heads = 2;
  nn::TransformerBlock<double> blk(tc, g);
  auto x0 = rn({2, 3, 8}, g), s = rn({2, 3, 8}, g);
  auto grad_x = [&] {
    auto x = x0.detach().requires_grad_();
    strata::sum(strata::mul(blk(x), s)).backward();
    return x.grad().to_vector();
  };
  Vec free_gx = grad_x();
  EXPECT_TRUE(blk.attn->qkv->weight.grad().defined());
  blk.zero_grad();
  blk.freeze();
  EXPECT_TRUE(blk.is_frozen());
  Vec frozen_gx = grad_x();
  expect_near(frozen_gx, free_gx, 1e-12, "input gradient");
  for (const auto& [n, p] : blk.named_parameters()) {
    EXPECT_FALSE(p.requires_grad()) << n;
    EXPECT_FALSE(p.grad().defined()) << n;
  }
  blk.unfreeze();
  grad_x();
  EXPECT_TRUE(blk.mlp->fc2->weight.grad().defined());
}

// ---------------------------------------------------------------- float

// The same seed builds the same module in float and double (the draws are
// made in double and rounded), so their outputs agree to float precision.
TEST(NNFloat, ModulesMatchTheirDoubleTwins) {
  auto close = [](const std::vector<float>& f, const Vec& d, const char* what) {
    ASSERT_EQ(f.size(), d.size()) << what;
    for (std::size_t i = 0; i < f.size(); ++i) ASSERT_NEAR(f[i], d[i], 1e-4 * (1 + std::fabs(d[i]))) << what << " " << i;
  };
  Generator gx(30);
  auto xd = rn({2, 6, 8}, gx), cd = rn({2, 3, 8}, gx);
  Tensor<float> xf = xd.to<float>(), cf = cd.to<float>();
  {
    nn::TransformerConfig tc;
    tc.dim = 8;
    tc.num_heads = 4;
    tc.num_kv_heads = 2;
    tc.qk_norm = nn::NormKind::layer_norm;
    Generator g1(31), g2(31);
    nn::TransformerBlock<float> bf(tc, g1);
    nn::TransformerBlock<double> bd(tc, g2);
    close(bf(xf).to_vector(), bd(xd).to_vector(), "transformer");
  }
  {
    Generator g1(32), g2(32);
    nn::DiTBlock<float> bf(dit_cfg(8, 2, 8), g1);
    nn::DiTBlock<double> bd(dit_cfg(8, 2, 8), g2);
    randomize(bd, 33, 0.3);
    for (std::size_t i = 0; i < bd.parameters().size(); ++i)
      nn::init::assign_(bf.parameters()[i], bd.parameters()[i].to<float>());
    close(bf(xf, cf).to_vector(), bd(xd, cd).to_vector(), "dit");
  }
  {
    nn::AttentionPoolingConfig pc;
    pc.num_queries = 2;
    pc.dim = 8;
    pc.num_heads = 2;
    Generator g1(34), g2(34);
    nn::AttentionPooling<float> pf(pc, g1);
    nn::AttentionPooling<double> pd(pc, g2);
    close(pf(xf).to_vector(), pd(xd).to_vector(), "pooling");
    nn::TimestepEmbedding<float> tf(8, g1);
    nn::TimestepEmbedding<double> td(8, g2);
    close(tf(strata::from_vector<float>({1.f, 250.f}, {2})).to_vector(),
          td(strata::from_vector<double>({1.0, 250.0}, {2})).to_vector(), "timestep");
    nn::Embedding<float> ef(4, 3, g1);
    nn::Embedding<double> ed(4, 3, g2);
    auto idx = strata::from_vector<int64_t>({3, 0}, {2});
    close(ef(idx).to_vector(), ed(idx).to_vector(), "embedding");
  }
}
