// bf16 mixed precision (ops/autocast.hpp): inside an AutocastGuard, linear,
// matmul and bmm on float tensors are the bf16 GEMM of their operands,
// forward and backward; double tensors and the code outside the guard are
// untouched; a node keeps its forward's precision; gradients of a small model
// stay within a stated bound of fp32's.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "bitwise_equal.hpp"
#include "relative_error.hpp"

namespace autocast_test {

using strata::AutocastGuard;
using strata::Precision;
using strata::Tensor;
using strata_test::relative_error;
using strata_test::bitwise_equal;

Tensor<float> bf16_gemm(const Tensor<float>& a, const Tensor<float>& b) {  // a [n, k] · b [k, m], contiguous
  const int64_t n = a.shape()[0], k = a.shape()[1], m = b.shape()[1];
  Tensor<float> c = strata::zeros<float>({n, m});
  strata::detail::gemm_bf16(false, false, n, m, k, 1.0f, a.data(), k, b.data(), m, 0.0f, c.data(), m);
  return c;
}

TEST(Autocast, MatmulAndBmmInsideTheGuardAreTheBf16Gemm) {
  strata::Generator gen(3);
  Tensor<float> a = strata::randn<float>({37, 70}, gen), b = strata::randn<float>({70, 45}, gen);
  Tensor<float> fp32 = strata::matmul(a, b);
  Tensor<float> mixed;
  {
    AutocastGuard guard;
    EXPECT_EQ(strata::autocast_precision(), Precision::bf16);
    mixed = strata::matmul(a, b);
  }
  EXPECT_EQ(strata::autocast_precision(), Precision::fp32);
  EXPECT_TRUE(bitwise_equal(mixed, bf16_gemm(a, b)));
  EXPECT_GT(relative_error(mixed, fp32), std::ldexp(1.0, -12)) << "the operands were rounded";
  EXPECT_TRUE(bitwise_equal(strata::matmul(a, b), fp32)) << "outside the guard fp32 again";
  // bmm: each batch entry is the same product.
  Tensor<float> x = strata::randn<float>({3, 20, 33}, gen), y = strata::randn<float>({3, 33, 18}, gen);
  AutocastGuard guard;
  Tensor<float> z = strata::bmm(x, y);
  for (int64_t i = 0; i < 3; ++i)
    EXPECT_TRUE(bitwise_equal(z.select(0, i).contiguous(), bf16_gemm(x.select(0, i).contiguous(),
                                                                     y.select(0, i).contiguous())));
}

TEST(Autocast, DoubleTensorsAndNestedFp32ScopesAreUntouched) {
  strata::Generator gen(4);
  Tensor<double> a = strata::randn<double>({30, 40}, gen), b = strata::randn<double>({40, 20}, gen);
  Tensor<float> af = a.to<float>(), bf = b.to<float>();
  const Tensor<double> plain = strata::matmul(a, b);
  const Tensor<float> plain_f = strata::matmul(af, bf);
  AutocastGuard bf16;
  EXPECT_TRUE(bitwise_equal(strata::matmul(a, b), plain));
  {
    AutocastGuard fp32(Precision::fp32);
    EXPECT_TRUE(bitwise_equal(strata::matmul(af, bf), plain_f));
  }
  EXPECT_FALSE(bitwise_equal(strata::matmul(af, bf), plain_f));
}

// A two-layer MLP's loss and parameter gradients, with the forward (and so
// the backward products) at precision p.
struct Mlp {
  Tensor<float> w1, b1, w2, b2;
};
struct MlpRun {
  Tensor<float> loss, gw1, gb1, gw2, gb2;
};
MlpRun run_mlp(const Mlp& m0, const Tensor<float>& x, const Tensor<float>& target, Precision forward,
            Precision backward) {
  auto leaf = [](const Tensor<float>& t) { return t.detach().clone().requires_grad_(); };
  Mlp m{leaf(m0.w1), leaf(m0.b1), leaf(m0.w2), leaf(m0.b2)};
  Tensor<float> loss;
  {
    AutocastGuard guard(forward);
    Tensor<float> h = strata::gelu(strata::linear(x, m.w1, m.b1));
    loss = strata::mse_loss(strata::linear(h, m.w2, m.b2), target);
  }
  {
    AutocastGuard guard(backward);
    loss.backward();
  }
  return {loss.detach(), m.w1.grad(), m.b1.grad(), m.w2.grad(), m.b2.grad()};
}

// The bound: each product of rounded operands errs by at most 2^-7 of
// Σ|a·b| element by element (two operands, each within 2^-8); the longest
// gradient path here (dW1 = ((g·W2) ⊙ gelu′(x·W1ᵀ))ᵀ·x) has three products,
// so each gradient is held to 3·2^-7 relative (Frobenius). Random data of
// these sizes cancel little, so the norms keep that elementwise bound.
TEST(Autocast, MlpGradientsStayWithinTheBoundOfFp32) {
  strata::Generator gen(5);
  Mlp m{strata::randn<float>({64, 32}, gen) * 0.2f, strata::randn<float>({64}, gen) * 0.1f,
        strata::randn<float>({16, 64}, gen) * 0.2f, strata::randn<float>({16}, gen) * 0.1f};
  Tensor<float> x = strata::randn<float>({128, 32}, gen), target = strata::randn<float>({128, 16}, gen);
  const MlpRun fp32 = run_mlp(m, x, target, Precision::fp32, Precision::fp32);
  const MlpRun bf16 = run_mlp(m, x, target, Precision::bf16, Precision::bf16);
  const double bound = 3.0 * std::ldexp(1.0, -7);
  const std::pair<const char*, std::pair<Tensor<float>, Tensor<float>>> grads[] = {
      {"loss", {bf16.loss, fp32.loss}}, {"dW1", {bf16.gw1, fp32.gw1}}, {"db1", {bf16.gb1, fp32.gb1}},
      {"dW2", {bf16.gw2, fp32.gw2}},    {"db2", {bf16.gb2, fp32.gb2}}};
  for (const auto& [name, pair] : grads) {
    const double err = relative_error(pair.first, pair.second);
    EXPECT_LE(err, bound) << name;
    EXPECT_GT(err, std::ldexp(1.0, -16)) << name << ": bf16 rounding should show";
    std::printf("autocast: %s relative error %.2e (bound %.2e)\n", name, err, bound);
  }
}

// A node keeps its forward's precision: backward outside the guard (or
// inside an fp32 one) gives the same bits as backward inside it.
TEST(Autocast, BackwardRunsAtTheForwardsPrecision) {
  strata::Generator gen(6);
  Mlp m{strata::randn<float>({24, 16}, gen), strata::randn<float>({24}, gen), strata::randn<float>({8, 24}, gen),
        strata::randn<float>({8}, gen)};
  Tensor<float> x = strata::randn<float>({40, 16}, gen), target = strata::randn<float>({40, 8}, gen);
  const MlpRun inside = run_mlp(m, x, target, Precision::bf16, Precision::bf16);
  const MlpRun after = run_mlp(m, x, target, Precision::bf16, Precision::fp32);
  EXPECT_TRUE(bitwise_equal(inside.gw1, after.gw1));
  EXPECT_TRUE(bitwise_equal(inside.gw2, after.gw2));
  EXPECT_TRUE(bitwise_equal(inside.gb1, after.gb1));
  const MlpRun fp32 = run_mlp(m, x, target, Precision::fp32, Precision::bf16);
  const MlpRun fp32_both = run_mlp(m, x, target, Precision::fp32, Precision::fp32);
  EXPECT_TRUE(bitwise_equal(fp32.gw1, fp32_both.gw1)) << "an fp32 forward's backward stays fp32 under a bf16 guard";
}

TEST(Autocast, PrecisionNames) {
  EXPECT_EQ(strata::parse_precision("bf16"), Precision::bf16);
  EXPECT_EQ(strata::parse_precision("fp32"), Precision::fp32);
  EXPECT_EQ(strata::precision_name(Precision::bf16), "bf16");
  try {
    strata::parse_precision("fp16");
    ADD_FAILURE() << "fp16 accepted";
  } catch (const strata::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("expected fp32 or bf16"), std::string::npos) << e.what();
  }
}

}  // namespace autocast_test
