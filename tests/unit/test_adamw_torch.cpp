// AdamW against LibTorch's torch::optim::AdamW on the same problems: a linear
// regression in double with two parameter groups (each framework computes its
// own gradients), and an elementwise problem in float whose gradient is
// computed once and handed to both (so only the optimizers' arithmetic differs).
#include <torch/torch.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <strata/strata.hpp>

namespace {

template <class T>
torch::Tensor to_torch(const strata::Tensor<T>& t) {
  auto v = t.to_vector();
  std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
  auto opts = torch::TensorOptions().dtype(std::is_same_v<T, double> ? torch::kFloat64 : torch::kFloat32);
  return torch::from_blob(v.data(), shape, opts).clone();
}

// |a - b| <= rel * max(|b|, floor): relative, except near zero, where a
// parameter crossing zero keeps the rounding error of its O(1) operands.
template <class T>
void expect_close(const strata::Tensor<T>& s, const torch::Tensor& t, double rel, double floor, int step,
                  const char* what) {
  auto v = s.to_vector();
  auto tc = t.contiguous();
  ASSERT_EQ(static_cast<int64_t>(v.size()), tc.numel());
  const T* tp = tc.template data_ptr<T>();
  for (std::size_t i = 0; i < v.size(); ++i) {
    double a = static_cast<double>(v[i]), b = static_cast<double>(tp[i]);
    EXPECT_NEAR(a, b, rel * std::max(std::abs(b), floor)) << what << "[" << i << "] at step " << step;
  }
}

}  // namespace

TEST(AdamWTorch, LinearRegressionTwoGroupsDouble) {
  torch::manual_seed(0);
  at::set_num_threads(1);
  strata::Generator gen(4);
  auto x = strata::randn<double>({16, 4}, gen);
  auto y = strata::randn<double>({16, 3}, gen);
  strata::nn::Linear<double> lin(4, 3, gen);

  auto tw = to_torch(lin.weight).requires_grad_(true);
  auto tb = to_torch(lin.bias).requires_grad_(true);
  auto tx = to_torch(x), ty = to_torch(y);
  auto w_init = tw.detach().clone();

  auto groups = strata::optim::param_groups_no_decay(lin.named_parameters(), 0.2);
  groups[0].lr = 0.05;
  groups[1].lr = 0.02;
  strata::optim::AdamW<double> opt(groups, {.beta1 = 0.85, .beta2 = 0.99, .eps = 1e-7});

  std::vector<torch::optim::OptimizerParamGroup> tgroups;
  tgroups.emplace_back(std::vector<torch::Tensor>{tw},
                       std::make_unique<torch::optim::AdamWOptions>(
                           torch::optim::AdamWOptions(0.05).betas({0.85, 0.99}).eps(1e-7).weight_decay(0.2)));
  tgroups.emplace_back(std::vector<torch::Tensor>{tb},
                       std::make_unique<torch::optim::AdamWOptions>(
                           torch::optim::AdamWOptions(0.02).betas({0.85, 0.99}).eps(1e-7).weight_decay(0.0)));
  torch::optim::AdamW topt(tgroups, torch::optim::AdamWOptions(1.0));

  for (int step = 1; step <= 20; ++step) {
    opt.zero_grad();
    strata::mse_loss(lin.forward(x), y).backward();
    opt.step();

    topt.zero_grad();
    torch::mse_loss(torch::nn::functional::linear(tx, tw, tb), ty).backward();
    topt.step();

    expect_close(lin.weight, tw, 1e-10, 1e-2, step, "weight");
    expect_close(lin.bias, tb, 1e-10, 1e-2, step, "bias");
  }
  // The problem moved the parameters: the comparison is not of untouched values.
  EXPECT_GT((to_torch(lin.weight) - w_init).abs().max().item<double>(), 0.1);
}

TEST(AdamWTorch, ElementwiseFloatSameGradients) {
  at::set_num_threads(1);
  const std::vector<float> a{1.0f, 3.0f, 0.5f, 2.0f, 0.1f}, b{0.2f, -0.7f, 1.5f, -2.0f, 0.05f};
  auto w = strata::from_vector<float>({1.0f, -2.0f, 0.5f, 3.0f, -0.25f}).requires_grad_();
  auto tw = to_torch(w).requires_grad_(true);
  strata::optim::AdamW<float> opt({w}, {.lr = 0.1, .weight_decay = 0.05});
  torch::optim::AdamW topt(std::vector<torch::Tensor>{tw}, torch::optim::AdamWOptions(0.1).weight_decay(0.05));
  auto start = w.to_vector();
  for (int step = 1; step <= 20; ++step) {
    // grad = a * w + b, from strata's current values, given to both.
    auto wv = w.to_vector();
    std::vector<float> g(wv.size());
    for (std::size_t i = 0; i < g.size(); ++i) g[i] = a[i] * wv[i] + b[i];
    auto sg = strata::from_vector<float>(g);
    w.set_grad(sg);
    tw.mutable_grad() = to_torch(sg);
    opt.step();
    topt.step();
    expect_close(w, tw.detach(), 1e-6, 1.0, step, "w");
  }
  EXPECT_GT(std::abs(w(0) - start[0]), 0.1f);
}
