// The guide's nn-modules example (docs/guide/nn-modules.md): a module of our
// own with named parameters, a buffer and submodules; state_dict round trips;
// train/eval; freeze, through which gradient still flows; and the Linear,
// LayerNorm, transformer and DiT blocks. ctest runs it; it exits non-zero,
// naming the check, if any of them fails.
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::close;
using guide::expect;
using guide::failures;
using guide::throws;

namespace {
struct Net : nn::Module<float> {
  std::shared_ptr<nn::Linear<float>> fc;
  std::shared_ptr<nn::LayerNorm<float>> norm;
  std::shared_ptr<nn::MLP<float>> mlp;
  Tensor<float> scale;  // a buffer: saved in the state dict, not trained
  mutable Generator dropout_gen{5};

  explicit Net(Generator& g) {
    fc = register_module("fc", std::make_shared<nn::Linear<float>>(4, 8, g));
    norm = register_module("norm", std::make_shared<nn::LayerNorm<float>>(8));
    mlp = register_module("mlp", std::make_shared<nn::MLP<float>>(8, 16, g, nn::MLPActivation::gelu, 2));
    scale = register_buffer("scale", full<float>({2}, 0.5f));
  }
  // x: [B, 4] -> [B, 2]
  Tensor<float> forward(const Tensor<float>& x) const {
    Tensor<float> h = dropout(norm->forward(fc->forward(x)), 0.1, is_training(), dropout_gen);
    return mlp->forward(h) * scale;
  }
};

std::vector<std::string> names_of(const nn::NamedTensors<float>& named) {
  std::vector<std::string> out;
  for (const auto& [name, t] : named) out.push_back(name);
  return out;
}
}  // namespace

int main() {
  Generator gen(0);
  Net net(gen);
  Tensor<float> x = randn<float>({3, 4}, gen);

  // ---- the registry: dotted names in registration order, buffers apart
  const std::vector<std::string> expected = {"fc.weight",      "fc.bias",      "norm.weight",    "norm.bias",
                                             "mlp.fc1.weight", "mlp.fc1.bias", "mlp.fc2.weight", "mlp.fc2.bias"};
  expect(names_of(net.named_parameters()) == expected, "named_parameters: dotted names");
  expect(names_of(net.named_buffers()) == std::vector<std::string>{"scale"}, "named_buffers");
  expect(net.num_parameters() == 4 * 8 + 8 + 8 + 8 + 8 * 16 + 16 + 16 * 2 + 2, "num_parameters");
  expect(throws<ValueError>([&] { net.register_buffer("a.b", zeros<float>({1})); }), "a name may not contain '.'");
  expect(throws<ValueError>([&] { net.register_buffer("fc", zeros<float>({1})); }), "a name is used once");

  // ---- state_dict / load_state_dict: values are copied into the existing tensors
  net.eval();  // no dropout, so two forwards agree
  Generator other(1);
  Net copy(other);
  expect(!close(copy.forward(x), net.forward(x)), "a different seed, a different net");
  Tensor<float> held = copy.fc->weight;  // a handle taken before loading
  copy.load_state_dict(net.state_dict());
  copy.eval();
  expect(close(copy.forward(x), net.forward(x)) && held.is_same(copy.fc->weight) && close(held, net.fc->weight),
         "load_state_dict copies into the tensors members hold");
  nn::StateDict<float> partial = net.state_dict();
  partial.pop_back();  // drop "scale"
  expect(throws<ValueError>([&] { copy.load_state_dict(partial); }), "strict: a missing key is an error");
  copy.load_state_dict(partial, /*strict=*/false);

  // ---- train / eval reach every submodule
  net.train();
  expect(net.is_training() && net.mlp->fc1->is_training(), "train() reaches the children");
  expect(!close(net.forward(x), net.forward(x)), "train mode: dropout draws a new mask each call");
  net.eval();
  expect(!net.mlp->fc2->is_training() && close(net.forward(x), net.forward(x)), "eval mode: no dropout");

  // ---- frozen is not detached: a frozen module's parameters take no gradient,
  // but gradient flows through it to its inputs and to the modules before it
  net.mlp->freeze();
  Tensor<float> xg = x.detach().requires_grad_();
  sum(net.forward(xg)).backward();
  expect(!net.mlp->fc1->weight.requires_grad() && !net.mlp->fc1->weight.grad().defined(),
         "a frozen parameter takes no gradient");
  expect(net.fc->weight.grad().defined() && xg.grad().defined(), "gradient flows through the frozen module");
  expect(net.parameters().size() == expected.size(), "parameters() still lists frozen parameters");
  net.mlp->unfreeze();
  net.zero_grad();

  // ---- Linear: y = x·Wᵀ + b with W [out, in], as torch.nn.Linear
  nn::Linear<float> lin(4, 3, gen);
  expect(lin.weight.shape() == Shape{3, 4} && close(lin(x), matmul(x, lin.weight.t()) + lin.bias), "Linear");

  // ---- LayerNorm over the last dim: mean 0, biased variance 1 (at weight 1, bias 0)
  nn::LayerNorm<float> ln(4);
  Tensor<float> y = ln(x * 3.0f + 1.0f);
  expect(close(mean(y, -1), zeros<float>({3}), 1e-5f) && close(var(y, -1, false, 0), ones<float>({3}), 1e-3f),
         "LayerNorm normalizes the last dim");

  // ---- a pre-norm transformer block with grouped-query attention
  nn::TransformerConfig cfg;
  cfg.dim = 16;
  cfg.num_heads = 4;
  cfg.num_kv_heads = 2;
  nn::TransformerBlock<float> block(cfg, gen);
  Tensor<float> tokens = randn<float>({2, 5, 16}, gen);
  AttentionOptions<float> causal;
  causal.causal = true;
  expect(block(tokens, causal).shape() == tokens.shape(), "TransformerBlock keeps [B, N, dim]");
  bool has_qkv = false;
  for (const auto& [name, p] : block.named_parameters())
    if (name == "attn.qkv.weight") has_qkv = p.shape() == Shape{(4 + 2 * 2) * 4, 16};  // (H + 2·Hkv)·Dh rows
  expect(has_qkv, "the fused qkv projection is named attn.qkv");

  // ---- a DiT block starts as the identity (adaLN-Zero: every gate is 0)
  nn::DiTConfig dcfg;
  dcfg.dim = 16;
  dcfg.num_heads = 4;
  dcfg.cond_dim = 8;
  nn::DiTBlock<float> dit(dcfg, gen);
  Tensor<float> c = randn<float>({2, 8}, gen);  // one conditioning vector per sample
  expect(dit(tokens, c).to_vector() == tokens.to_vector(), "a fresh DiT block is the identity");

  if (failures) return 1;
  std::printf("nn modules: all checks passed\n");
  return 0;
}
