#pragma once
// The model of transformer_step.cpp and transformer_step_torch.cpp, Strata
// side: a 4-layer pre-norm encoder (nn::TransformerBlock: LayerNorm -> MHA ->
// residual, LayerNorm -> MLP(GELU, erf) -> residual), d = 128, 4 heads, MLP
// 512, no final norm; one training step = MSE against a fixed random target,
// backward, AdamW (lr 1e-3, PyTorch's defaults otherwise: betas 0.9/0.999,
// eps 1e-8, weight decay 0.01 on every parameter).
#include <strata/strata.hpp>

#include <memory>

namespace strata_bench::step {

inline constexpr int kThreads = 2;
inline constexpr int64_t kLayers = 4, kDim = 128, kHeads = 4, kHidden = 512, kBatch = 16, kSeq = 128;
inline constexpr double kLr = 1e-3;
inline constexpr int kWarmupSteps = 3;

class Encoder : public strata::nn::Module<float> {
 public:
  using Block = strata::nn::TransformerBlock<float>;
  std::shared_ptr<strata::nn::ModuleList<Block, float>> blocks;

  explicit Encoder(strata::Generator& gen) {
    strata::nn::TransformerConfig cfg;
    cfg.dim = kDim;
    cfg.num_heads = kHeads;
    cfg.mlp_hidden = kHidden;
    blocks = register_module("blocks", std::make_shared<strata::nn::ModuleList<Block, float>>());
    for (int64_t i = 0; i < kLayers; ++i) blocks->push_back(std::make_shared<Block>(cfg, gen));
  }
  // x: [B, N, d] -> [B, N, d]
  strata::Tensor<float> forward(strata::Tensor<float> x) const {
    for (const auto& b : *blocks) x = b->forward(x);
    return x;
  }
};

// One training step; returns the loss before the update. The scopes are for
// the profiler's breakdown (they cost one atomic load when it is off).
inline float train_step(const Encoder& model, strata::optim::AdamW<float>& opt, const strata::Tensor<float>& x,
                        const strata::Tensor<float>& target) {
  strata::profiler::Scope all("train_step");
  opt.zero_grad();
  strata::Tensor<float> loss;
  {
    strata::profiler::Scope s("train_step: forward + loss");
    loss = strata::mse_loss(model.forward(x), target);
  }
  {
    strata::profiler::Scope s("train_step: backward");
    loss.backward();
  }
  {
    strata::profiler::Scope s("train_step: AdamW step");
    opt.step();
  }
  return loss.item();
}

}  // namespace strata_bench::step
