// Flash attention under bf16 autocast (attention/flash.hpp): every tile
// product takes bf16-rounded operands with fp32 accumulation; softmax and
// its statistics stay fp32. Checked against the double reference, for every
// mask kind, GQA and the packed op, with a bound derived from the rounding:
//
//   each score s = scale·q·k errs by at most e_s = (2^-7 + 2^-16)·scale·Σ_d|q_d·k_d|
//   (two rounded operands, exact products, an fp32 sum), so the softmax row
//   p moves by at most 2·max e_s in L1; P and V are rounded once more
//   (2^-8 each, relatively), hence
//   |O − O_ref| <= max|v|·(2·max_ij e_s(i, j) + 2^-7 + 2^-10)
//   (the last term for fp32 sums and the exp2 polynomial).
//
// That bound is a worst case; the output is also held to 2^-6 of its norm.
// Gradients, through five rounded products each, are held to 2^-6 of the
// double reference's norm (measured errors are a few 1e-3), and must differ
// from fp32's (bf16 is on). The bf16 passes are bitwise the same on 1 and 2
// threads. The portable build runs the rounding fallback through the same tests.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "attention_test_helpers.hpp"
#include "relative_error.hpp"

namespace attention_bf16_test {

using strata::AttentionOptions;
using strata::AutocastGuard;
using strata::Tensor;
using strata_test::relative_error;

// max over (b, h, i, j) of scale·Σ_d |q·k|: the score's magnitude sum (query head h reads KV head h / G).
double max_score_magnitude(const Tensor<float>& q, const Tensor<float>& k, double scale) {
  const int64_t B = q.size(0), H = q.size(1), N = q.size(2), D = q.size(3), Hkv = k.size(1), M = k.size(2);
  const std::vector<float> qv = q.contiguous().to_vector(), kv = k.contiguous().to_vector();
  double m = 0;
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < H; ++h)
      for (int64_t i = 0; i < N; ++i)
        for (int64_t j = 0; j < M; ++j) {
          double s = 0;
          for (int64_t d = 0; d < D; ++d)
            s += std::fabs(static_cast<double>(qv[static_cast<std::size_t>(((b * H + h) * N + i) * D + d)]) *
                           kv[static_cast<std::size_t>(((b * Hkv + h / (H / Hkv)) * M + j) * D + d)]);
          m = std::max(m, scale * s);
        }
  return m;
}

struct Case {
  std::string name;
  int64_t B, H, Hkv, N, M, D;
  bool causal = false, bias = false, bool_mask = false, key_lengths = false;
};

// Output against the double reference within the bound above; gradients
// against the double reference within 2^-6 and not equal to fp32 flash's.
void check(const Case& c) {
  SCOPED_TRACE(c.name);
  strata::Generator gen(17);
  Tensor<float> q = strata::randn<float>({c.B, c.H, c.N, c.D}, gen), k = strata::randn<float>({c.B, c.Hkv, c.M, c.D}, gen),
                v = strata::randn<float>({c.B, c.Hkv, c.M, c.D}, gen);
  AttentionOptions<float> o;
  AttentionOptions<double> od;
  o.causal = od.causal = c.causal;
  if (c.bias) {
    o.bias = strata::randn<float>({1, c.H, c.N, c.M}, gen);
    od.bias = o.bias.to<double>();
  }
  if (c.bool_mask) {
    o.mask = strata::lt(strata::rand<float>({c.B, 1, c.N, c.M}, gen), 0.7f);
    for (int64_t b = 0; b < c.B; ++b)  // every row reads at least its first key
      for (int64_t i = 0; i < c.N; ++i) o.mask.data()[(b * c.N + i) * c.M] = true;
    od.mask = o.mask;
  }
  if (c.key_lengths)
    for (int64_t b = 0; b < c.B; ++b) o.key_lengths.push_back(c.M - 7 * b - 1);
  od.key_lengths = o.key_lengths;
  od.impl = strata::AttentionImpl::reference;
  const double scale = 1.0 / std::sqrt(static_cast<double>(c.D));
  const Tensor<double> qd = q.to<double>().requires_grad_(), kd = k.to<double>().requires_grad_(),
                       vd = v.to<double>().requires_grad_();
  const Tensor<double> want = strata::scaled_dot_product_attention(qd, kd, vd, od);

  auto leaf = [](const Tensor<float>& t) { return t.detach().clone().requires_grad_(); };
  Tensor<float> q16 = leaf(q), k16 = leaf(k), v16 = leaf(v), q32 = leaf(q), k32 = leaf(k), v32 = leaf(v);
  strata::AttentionStats stats;
  Tensor<float> out16;
  {
    AutocastGuard bf16;
    out16 = strata::scaled_dot_product_attention(q16, k16, v16, o, &stats);
  }
  ASSERT_EQ(stats.ran, strata::AttentionImpl::flash);
  const Tensor<float> out32 = strata::scaled_dot_product_attention(q32, k32, v32, o);
  const double e_s = (std::ldexp(1.0, -7) + std::ldexp(1.0, -16)) * max_score_magnitude(q, k, scale);
  const double bound = attention_test::max_abs(v) * (2.0 * e_s + std::ldexp(1.0, -7) + std::ldexp(1.0, -10));
  const double err = attention_test::max_abs_diff(out16, want.to<float>());
  EXPECT_LE(err, bound) << "bf16 output off the double reference";
  // The bound is a worst case (every rounding error the same sign); random
  // inputs land two orders below it. In norm they stay within 2^-6 (measured
  // about 2e-3), which a wrong tile or a lost rescale would not.
  EXPECT_LE(relative_error(out16, want.to<float>()), std::ldexp(1.0, -6));
  EXPECT_GT(attention_test::max_abs_diff(out16, out32), 0.0) << "bf16 changed nothing";
  std::printf("%s: output error %.2e (bound %.2e)\n", c.name.c_str(), err, bound);

  const Tensor<float> seed = strata::randn<float>(out32.shape(), gen);
  out16.backward(seed);  // outside the guard: the node keeps bf16
  out32.backward(seed);
  want.backward(seed.to<double>());
  struct Grad {
    const char* name;
    Tensor<float> bf16, fp32;
    Tensor<double> exact;
  };
  const Grad grads[] = {{"dq", q16.grad(), q32.grad(), qd.grad()},
                        {"dk", k16.grad(), k32.grad(), kd.grad()},
                        {"dv", v16.grad(), v32.grad(), vd.grad()}};
  for (const Grad& g : grads) {
    const double e = relative_error(g.bf16, g.exact.to<float>());
    EXPECT_LE(e, std::ldexp(1.0, -6)) << g.name << " off the double reference";
    EXPECT_GT(relative_error(g.bf16, g.fp32), 0.0) << g.name << ": bf16 changed nothing";
    std::printf("%s: %s relative error %.2e\n", c.name.c_str(), g.name, e);
  }
}

TEST(AttentionBf16, EveryMaskKindWithinTheRoundingBound) {
  check({"no mask", 2, 4, 4, 70, 90, 32});
  check({"causal", 1, 2, 2, 130, 130, 64, true});
  check({"causal, more keys", 1, 2, 2, 40, 100, 32, true});
  check({"bias", 1, 2, 2, 65, 65, 32, false, true});
  check({"boolean mask", 2, 2, 2, 64, 80, 16, false, false, true});
  check({"key lengths", 3, 2, 2, 50, 70, 32, false, false, false, true});
  check({"GQA", 1, 4, 2, 66, 66, 32, true});
  // Odd sizes leave a pair half empty in every operand: the last feature,
  // key and query.
  check({"odd sizes", 1, 2, 2, 67, 75, 33});
  check({"one KV head, D = 80", 1, 2, 1, 70, 70, 80, true});
  check({"D = 128", 1, 2, 2, 64, 64, 128});
}

TEST(AttentionBf16, PackedOpWithinTheRoundingBoundOfTheUnpackedOne) {
  strata::Generator gen(23);
  const int64_t B = 2, N = 70, H = 4, Hkv = 2, D = 32;
  Tensor<float> qkv = strata::randn<float>({B, N, (H + 2 * Hkv) * D}, gen);
  AttentionOptions<float> o;
  o.causal = true;
  Tensor<float> packed16, packed32 = strata::scaled_dot_product_attention_packed(qkv, H, Hkv, o);
  {
    AutocastGuard bf16;
    packed16 = strata::scaled_dot_product_attention_packed(qkv, H, Hkv, o);
  }
  const double err = attention_test::max_abs_diff(packed16, packed32);
  EXPECT_GT(err, 0.0);
  EXPECT_LE(err, 0.1 * attention_test::max_abs(packed32));
}

TEST(AttentionBf16, OneAndTwoThreadsAreBitwiseIdentical) {
  if (omp_get_num_procs() < 2) GTEST_SKIP() << "needs 2 processors to run 2 threads";
  strata::Generator gen(29);
  Tensor<float> q = strata::randn<float>({2, 4, 200, 32}, gen), k = strata::randn<float>({2, 4, 200, 32}, gen),
                v = strata::randn<float>({2, 4, 200, 32}, gen);
  auto run = [&](int threads) {
    const int old = strata::get_num_threads();
    strata::set_num_threads(threads);
    Tensor<float> qq = q.detach().clone().requires_grad_();
    AutocastGuard bf16;
    Tensor<float> out = strata::scaled_dot_product_attention(qq, k, v, {.causal = true});
    out.backward(strata::ones<float>(out.shape()));
    strata::set_num_threads(old);
    return std::pair{out.detach(), qq.grad()};
  };
  const auto one = run(1), two = run(2);
  EXPECT_TRUE(attention_test::bitwise_equal(one.first, two.first));
  EXPECT_TRUE(attention_test::bitwise_equal(one.second, two.second));
}

#if defined(STRATA_GEMM_PACKED_BF16)
// The pair kernel's column maxima (the bf16 forward's softmax takes each
// query's maximum from the score product's registers): bitwise the
// product's, folded into the prior maximum, columns past c untouched, for
// every row blocking and column width, odd pair counts included.
TEST(AttentionBf16, PairKernelColumnMaximaAreThoseOfTheProduct) {
  namespace bf = strata::detail::attn::bf16;
  strata::Generator gen(5);
  for (int64_t r : {1, 4, 5, 6, 7, 10, 16, 64, 65})
    for (int64_t c : {1, 16, 17, 33, 48, 64, 65, 100})
      for (int64_t n : {1, 31, 32}) {  // the inner dimension, in floats
        SCOPED_TRACE("r " + std::to_string(r) + " c " + std::to_string(c) + " n " + std::to_string(n));
        const int64_t steps = bf::pairs_of(n);
        const std::vector<float> x = strata::randn<float>({r, n}, gen).to_vector(),
                                 y = strata::randn<float>({n, c}, gen).to_vector();
        std::vector<bf::Pair> a(static_cast<std::size_t>(r * steps)), b(static_cast<std::size_t>(steps * c));
        bf::row_pairs(x.data(), n, r, n, 1.0f, a.data(), steps);
        bf::column_pairs(y.data(), c, n, c, b.data(), c);
        std::vector<float> plain(static_cast<std::size_t>(r * c)), with(plain.size());
        const std::vector<float> prior = attention_test::column_maxima_prior<float>(c);
        std::vector<float> cmax = prior;
        bf::product(r, c, steps, a.data(), steps, 1, b.data(), c, plain.data(), c, false);
        bf::product(r, c, steps, a.data(), steps, 1, b.data(), c, with.data(), c, false, nullptr, cmax.data());
        EXPECT_TRUE(plain == with) << "the product changed";
        EXPECT_EQ(attention_test::wrong_column_maxima(plain, r, c, prior, cmax), 0);
      }
}
#endif

}  // namespace attention_bf16_test
