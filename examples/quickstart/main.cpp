// Quickstart: a two-layer MLP fitted to a nonlinear function with Strata's
// public API only — tensors, autograd, and a hand-written SGD-with-momentum
// step under NoGradGuard. Prints the loss going down and, at the end, where a
// training step's time goes (the profiler).
#include <cstdio>
#include <iostream>
#include <strata/strata.hpp>
#include <vector>

using strata::Tensor;

struct Mlp {
  Tensor<float> w1, b1, w2, b2;
  explicit Mlp(strata::Generator& gen, int64_t in, int64_t hidden) {
    // Kaiming-uniform-like init, scaled by fan-in.
    w1 = ((strata::rand<float>({hidden, in}, gen) * 2.0f - 1.0f) * (1.0f / std::sqrt(float(in)))).requires_grad_();
    b1 = strata::zeros<float>({hidden}).requires_grad_();
    w2 = ((strata::rand<float>({1, hidden}, gen) * 2.0f - 1.0f) * (1.0f / std::sqrt(float(hidden)))).requires_grad_();
    b2 = strata::zeros<float>({1}).requires_grad_();
  }
  // x: [N, in] -> [N, 1]
  Tensor<float> forward(const Tensor<float>& x) const {
    return strata::linear(strata::gelu(strata::linear(x, w1, b1)), w2, b2);
  }
  std::vector<Tensor<float>> parameters() const { return {w1, b1, w2, b2}; }
};

int main() {
  strata::Generator gen(0);
  const int64_t n = 512;
  // Target: y = x0 * x1 + tanh(2 x2), a function no linear model can fit.
  Tensor<float> x = strata::randn<float>({n, 3}, gen);
  Tensor<float> y = (x.select(1, 0) * x.select(1, 1) + strata::tanh(x.select(1, 2) * 2.0f)).unsqueeze(1);

  Mlp model(gen, 3, 64);
  std::vector<Tensor<float>> velocity;
  for (const auto& p : model.parameters()) velocity.push_back(strata::zeros_like(p));
  const float lr = 0.05f, momentum = 0.9f;

  std::printf("quickstart: MLP 3-64-1 (GELU) on y = x0*x1 + tanh(2*x2), %lld samples, %d threads\n",
              static_cast<long long>(n), strata::get_num_threads());
  float first = 0, last = 0;
  for (int step = 0; step <= 600; ++step) {
    Tensor<float> loss = strata::mse_loss(model.forward(x), y);
    auto params = model.parameters();
    for (auto& p : params) p.zero_grad();
    loss.backward();
    {
      strata::NoGradGuard no_grad;  // the update itself is not part of the graph
      for (std::size_t i = 0; i < params.size(); ++i) {
        velocity[i].mul_(momentum).add_(params[i].grad());
        params[i].sub_(velocity[i] * lr);
      }
    }
    if (step == 0) first = loss.item();
    last = loss.item();
    if (step % 100 == 0) std::printf("step %4d  loss %.5f\n", step, static_cast<double>(loss.item()));
  }
  std::printf("loss went from %.4f to %.4f\n", static_cast<double>(first), static_cast<double>(last));

  std::printf("\nwhere one training step's time goes:\n");
  {
    strata::profiler::Session session;
    Tensor<float> loss = strata::mse_loss(model.forward(x), y);
    loss.backward();
    strata::profiler::print(std::cout);
  }
  return last < first * 0.2f ? 0 : 1;
}
