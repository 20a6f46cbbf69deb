// Consumer check: fit y = 2x + 1 by gradient descent with strata's autodiff.
// Exit status 0 only if the learned parameters are within 1e-2 of (2, 1).
#include <strata/strata.hpp>

#include <cmath>
#include <cstdio>

int main() {
  strata::Generator gen(42);
  auto x = strata::randn<float>({64, 1}, gen);
  auto y = x * 2.0f + 1.0f;
  auto w = strata::zeros<float>({1, 1}).requires_grad_();
  auto b = strata::zeros<float>({1}).requires_grad_();

  for (int step = 0; step < 300; ++step) {
    auto pred = strata::linear(x, w, b);
    auto loss = strata::mse_loss(pred, y);
    w.zero_grad();
    b.zero_grad();
    loss.backward();
    {
      strata::NoGradGuard no_grad;
      w.sub_(w.grad() * 0.1f);
      b.sub_(b.grad() * 0.1f);
    }
  }

  const float wv = w.item();
  const float bv = b.item();
  const bool ok = std::fabs(wv - 2.0f) < 1e-2f && std::fabs(bv - 1.0f) < 1e-2f;
  std::printf("consumer: w = %.5f (want 2), b = %.5f (want 1): %s\n",
              static_cast<double>(wv), static_cast<double>(bv), ok ? "ok" : "FAILED");
  return ok ? 0 : 1;
}
