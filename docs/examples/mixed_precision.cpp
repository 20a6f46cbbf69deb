// The guide's mixed-precision example (docs/guide/mixed-precision.md): an
// MLP trained in fp32 and in bf16 (AutocastGuard), the same data and seeds;
// the bf16 run's matrix products differ, its loss ends close to fp32's, its
// weights and optimizer state are fp32 throughout, and double tensors are not
// affected. ctest runs it; it exits non-zero, naming the check, if any fails.
#include <cmath>
#include <cstdio>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;

namespace {

// 300 AdamW steps of an MLP on y = tanh(x·w) from fixed data; the final loss.
double train(Precision precision) {
  Generator gen(7);
  nn::MLP<float> net(16, 128, gen, nn::MLPActivation::gelu, 4);
  const Tensor<float> x = randn<float>({256, 16}, gen);
  const Tensor<float> y = tanh(matmul(x, randn<float>({16, 4}, gen)));
  optim::AdamW<float> opt(net.parameters(), 3e-3);
  double last = 0;
  for (int step = 0; step < 300; ++step) {
    Tensor<float> loss;
    {
      AutocastGuard autocast(precision);  // linear and matmul inside it multiply in `precision`
      loss = mse_loss(net(x), y);
    }
    opt.zero_grad();
    loss.backward();  // its products run at the forward's precision
    opt.step();       // fp32 weights, fp32 moments
    last = loss.item();
  }
  return last;
}

}  // namespace

int main() {
  const double fp32 = train(Precision::fp32), bf16 = train(Precision::bf16);
  std::printf("final loss: fp32 %.5f, bf16 %.5f (%+.1f %%)\n", fp32, bf16, 100.0 * (bf16 / fp32 - 1.0));
  expect(fp32 != bf16, "bf16 changes the numbers");
  expect(std::fabs(bf16 / fp32 - 1.0) < 0.1, "bf16 ends within 10 % of fp32's loss");

  // A matrix product inside the guard: bf16 operands, fp32 accumulation, an fp32 result.
  Generator gen(1);
  const Tensor<float> a = randn<float>({64, 256}, gen), b = randn<float>({256, 64}, gen);
  const Tensor<float> exact = matmul(a, b);
  Tensor<float> mixed;
  {
    AutocastGuard autocast;  // Precision::bf16
    expect(autocast_precision() == Precision::bf16, "the guard sets the thread's precision");
    mixed = matmul(a, b);
  }
  expect(autocast_precision() == Precision::fp32, "and restores it");
  const double err = max(abs(sub(mixed, exact))).item(), scale = max(abs(exact)).item();
  std::printf("bf16 matmul: largest error %.3g of a largest value %.3g\n", err, scale);
  expect(err > 0 && err < 0.02 * scale, "bf16 rounding shows, within a few parts in a thousand of the values");

  // double is never rounded.
  const Tensor<double> ad = a.to<double>(), bd = b.to<double>();
  const Tensor<double> plain = matmul(ad, bd);
  {
    AutocastGuard autocast;
    expect(max(abs(sub(matmul(ad, bd), plain))).item() == 0.0, "double tensors are not affected");
  }

  std::printf("precision names: %s, %s\n", std::string(precision_name(Precision::fp32)).c_str(),
              std::string(precision_name(parse_precision("bf16"))).c_str());
  return failures == 0 ? 0 : 1;
}
