#pragma once
// What the checkpoint and training-loop tests share: a small regression
// model whose dropout draws from a generator, so that a resume must restore
// an RNG as well as the weights and the optimizer.
#include <memory>
#include <strata/strata.hpp>

namespace train_test {

// x: [N, 4] -> [N, 1]
struct DropoutNet : strata::nn::Module<float> {
  std::shared_ptr<strata::nn::Linear<float>> fc1, fc2;
  explicit DropoutNet(strata::Generator& g) {
    fc1 = register_module("fc1", std::make_shared<strata::nn::Linear<float>>(4, 16, g));
    fc2 = register_module("fc2", std::make_shared<strata::nn::Linear<float>>(16, 1, g));
  }
  strata::Tensor<float> forward(const strata::Tensor<float>& x, strata::Generator& g) const {
    return fc2->forward(strata::dropout(strata::gelu(fc1->forward(x)), 0.2, is_training(), g));
  }
};

}  // namespace train_test
