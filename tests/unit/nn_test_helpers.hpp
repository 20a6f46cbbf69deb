#pragma once
// Naive references and gradient-check helpers shared by the nn layer tests.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <strata/nn.hpp>
#include <strata/strata.hpp>
#include <string>
#include <vector>

using strata::Generator;
using strata::Shape;
using strata::Tensor;
using In = std::vector<Tensor<double>>;
using Vec = std::vector<double>;
namespace nn = strata::nn;

namespace nn_test {

inline Tensor<double> rn(const Shape& s, Generator& g) { return strata::randn<double>(s, g); }

// [B, N, d] that is a view (not contiguous): transposed when B > 1, every other feature otherwise.
inline Tensor<double> rn_bnd_strided(int64_t b, int64_t n, int64_t d, Generator& g) {
  if (b > 1) return strata::randn<double>({n, b, d}, g).transpose(0, 1);
  return strata::randn<double>({b, n, 2 * d}, g).slice(2, 0, 2 * d, 2);
}

inline void expect_near(const Vec& got, const Vec& want, double tol, const char* what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (std::size_t i = 0; i < got.size(); ++i) ASSERT_NEAR(got[i], want[i], tol) << what << " at " << i;
}

// ---- naive references on flat row-major vectors

// x: [rows, in], w: [out, in], b: [out] or empty -> [rows, out]
inline Vec naive_linear(const Vec& x, int64_t rows, const Tensor<double>& w, const Tensor<double>& b) {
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
inline Vec naive_linear(const Vec& x, int64_t rows, const nn::Linear<double>& l) { return naive_linear(x, rows, l.weight, l.bias); }

// Row-wise over the last `d` values: layer norm (rms = false) or RMS norm.
inline Vec naive_norm(const Vec& x, int64_t d, bool rms, double eps, const Tensor<double>& w, const Tensor<double>& b) {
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

inline double gelu_erf(double v) { return 0.5 * v * (1 + std::erf(v / std::sqrt(2.0))); }
inline double gelu_tanh(double v) { return 0.5 * v * (1 + std::tanh(std::sqrt(2 / M_PI) * (v + 0.044715 * v * v * v))); }
inline double silu(double v) { return v / (1 + std::exp(-v)); }

inline Vec naive_mlp(const Vec& x, int64_t rows, const nn::MLP<double>& m) {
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
inline Vec naive_mha(const Vec& x, const Vec& ctx, int64_t B, int64_t N, int64_t M, const nn::MultiHeadAttention<double>& a,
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

inline nn::AttentionConfig attn_cfg(int64_t dim, int64_t heads, int64_t kv_heads = 0, bool cross = false,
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
inline strata::AttentionOptions<double> reference_impl() {
  strata::AttentionOptions<double> o;
  o.impl = strata::AttentionImpl::reference;
  return o;
}

inline std::vector<std::string> names_of(const nn::NamedTensors<double>& nt) {
  std::vector<std::string> out;
  for (const auto& [n, t] : nt) out.push_back(n);
  return out;
}

// Random values in every parameter (biases and norm weights start at 0 / 1,
// which would hide mistakes).
inline void randomize(nn::Module<double>& m, uint64_t seed, double std = 0.5) {
  Generator g(seed);
  for (auto& p : m.parameters()) nn::init::assign_(p, strata::randn<double>(p.shape(), g) * std);
}

}  // namespace nn_test

// DiT
namespace nn_test {
inline nn::DiTConfig dit_cfg(int64_t dim, int64_t heads, int64_t cond) {
  nn::DiTConfig c;
  c.dim = dim;
  c.num_heads = heads;
  c.cond_dim = cond;
  c.mlp_ratio = 2.0;
  return c;
}

// The adaLN-Zero formula by loops; c is [B, G, d_c] (G = 1 for per-sample).
inline Vec naive_dit(const Vec& x, const Vec& c, int64_t B, int64_t N, int64_t G, const nn::DiTBlock<double>& blk) {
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
}  // namespace nn_test
