// The README's example: a small MLP learns y = x0·x1 with AdamW. ctest runs it.
#include <cstdio>
#include <strata/strata.hpp>

int main() {
  using namespace strata;
  Generator gen(0);
  Tensor<float> x = randn<float>({256, 2}, gen);
  Tensor<float> y = (x.select(1, 0) * x.select(1, 1)).unsqueeze(1);

  nn::MLP<float> net(2, 64, gen, nn::MLPActivation::gelu, 1);  // 2 -> 64 -> 1
  optim::AdamW<float> opt(net.parameters(), 1e-2);
  float first = 0, loss_value = 0;
  for (int step = 0; step < 500; ++step) {
    Tensor<float> loss = mse_loss(net.forward(x), y);
    opt.zero_grad();
    loss.backward();
    opt.step();
    loss_value = loss.item();
    if (step == 0) first = loss_value;
  }
  std::printf("loss %.4f -> %.4f\n", first, loss_value);
  return loss_value < 0.05f * first ? 0 : 1;
}
