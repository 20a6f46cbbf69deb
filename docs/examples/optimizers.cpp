// The guide's optimizers example (docs/guide/optimizers.md): SGD, Adam and
// AdamW updates checked against their formulas, parameter groups without
// weight decay, an LR schedule, gradient clipping and an EMA of the weights.
// ctest runs it; it exits non-zero, naming the check, if any of them fails.
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;

namespace {
bool near(double a, double b, double tol) { return std::fabs(a - b) <= tol; }

// Gives p the gradient g (a backward of sum(p * g)).
void set_gradient(const Tensor<float>& p, const Tensor<float>& g) { sum(p * g).backward(); }
}  // namespace

int main() {
  Generator gen(0);

  // ---- SGD(params, lr): p -= lr * g
  {
    Tensor<float> p = from_vector<float>({1, 2, 3}).requires_grad_();
    optim::SGD<float> opt({p}, 0.1);
    set_gradient(p, from_vector<float>({1, -1, 2}));
    opt.step();
    std::vector<float> v = p.to_vector();
    expect(near(v[0], 0.9, 1e-6) && near(v[1], 2.1, 1e-6) && near(v[2], 2.8, 1e-6), "SGD: p - lr * g");
    opt.zero_grad();
    expect(!p.grad().defined(), "zero_grad() drops the gradients (set_to_none)");
  }

  // ---- SGD with Nesterov momentum: the first step uses buf = g, so d = g + 0.9 * g
  {
    Tensor<float> p = from_vector<float>({1}).requires_grad_();
    optim::SGD<float> nesterov({p}, {.lr = 0.1, .momentum = 0.9, .nesterov = true});
    set_gradient(p, from_vector<float>({1}));
    nesterov.step();
    expect(near(p.item(), 1 - 0.1 * 1.9, 1e-6), "SGD: Nesterov momentum");
  }

  // ---- Adam's first step moves each element by about lr, against its gradient
  {
    Tensor<float> p = from_vector<float>({1, 2, 3}).requires_grad_();
    optim::Adam<float> opt({p}, 1e-3);  // lr as the second argument, as in PyTorch
    set_gradient(p, from_vector<float>({10, -0.1f, 3}));
    opt.step();
    std::vector<float> v = p.to_vector();
    expect(near(v[0], 1 - 1e-3, 1e-6) && near(v[1], 2 + 1e-3, 1e-6) && near(v[2], 3 - 1e-3, 1e-6),
           "Adam: the first step is lr * sign(g)");
  }

  // ---- AdamW's weight decay is decoupled: with a zero gradient, p *= 1 - lr * wd
  {
    Tensor<float> p = from_vector<float>({1, -2, 4}).requires_grad_();
    optim::AdamW<float> opt({p}, {.lr = 0.1, .weight_decay = 0.5});
    set_gradient(p, zeros<float>({3}));
    opt.step();
    const float shrink = static_cast<float>(1 - 0.1 * 0.5);
    expect(p.to_vector() == std::vector<float>{1 * shrink, -2 * shrink, 4 * shrink}, "AdamW: decoupled decay");
  }

  // ---- no weight decay on biases and 1-D parameters
  nn::MLP<float> net(4, 8, gen, nn::MLPActivation::gelu, 1);
  auto groups = optim::param_groups_no_decay(net.named_parameters(), 0.05);
  expect(groups.size() == 2 && groups[0].weight_decay == 0.05 && groups[1].weight_decay == 0.0,
         "param_groups_no_decay: two groups");
  expect(groups[0].names == std::vector<std::string>{"fc1.weight", "fc2.weight"} &&
             groups[1].names == std::vector<std::string>{"fc1.bias", "fc2.bias"},
         "weights decay, biases do not");
  optim::AdamW<float> opt(groups, 1e-2);

  // ---- LRScheduler: each group's lr is its base lr times the schedule
  optim::LRScheduler<float> sched(opt, optim::CosineWarmup(10, 100, 0.1));
  std::vector<double> lrs;
  Tensor<float> x = randn<float>({32, 4}, gen);
  Tensor<float> y = sum(x * x, 1, true);
  for (int step = 0; step < 100; ++step) {
    lrs.push_back(opt.param_groups()[0].lr);
    Tensor<float> loss = mse_loss(net(x), y);
    opt.zero_grad();
    loss.backward();
    double norm = optim::clip_grad_norm_(net.parameters(), 1.0);  // returns the norm before clipping
    expect(std::isfinite(norm), "a finite gradient norm");
    opt.step();
    sched.step();
  }
  expect(lrs[0] == 0.0 && near(lrs[5], 0.5e-2, 1e-12) && near(lrs[10], 1e-2, 1e-12),
         "CosineWarmup: linear warmup from 0 to the base lr");
  expect(near(lrs[55], 1e-2 * (0.1 + 0.9 * 0.5), 1e-12) && near(opt.param_groups()[0].lr, 1e-3, 1e-12),
         "CosineWarmup: half a cosine down to min_factor");
  expect(opt.param_groups()[1].lr == opt.param_groups()[0].lr, "every group follows the schedule");

  // ---- clip_grad_norm_: the total norm over all gradients, as if concatenated
  {
    Tensor<float> a = zeros<float>({1}).requires_grad_(), b = zeros<float>({1}).requires_grad_();
    set_gradient(a, from_vector<float>({3}));
    set_gradient(b, from_vector<float>({4}));
    double before = optim::clip_grad_norm_<float>({a, b}, 1.0);
    double after = std::hypot(a.grad().item(), b.grad().item());
    expect(near(before, 5.0, 1e-12) && near(after, 1.0, 1e-5), "clip_grad_norm_: 5 -> 1");
  }

  // ---- EMA: shadow = d * shadow + (1 - d) * param, and a swap for evaluation
  {
    nn::Linear<float> lin(2, 1, gen);
    optim::EMA<float> ema(lin, 0.999);  // warm-up: d = min(0.999, (1 + n) / (10 + n))
    expect(near(ema.current_decay(), 0.1, 1e-12), "EMA: the first decay is 0.1 with warm-up");
    const float w0 = lin.weight.to_vector()[0];
    {
      NoGradGuard no_grad;
      lin.weight.add_(1.0f);  // what an optimizer step would do
    }
    ema.update(lin);
    const float shadow = ema.shadow()[0].second.to_vector()[0];
    expect(near(shadow, 0.1 * w0 + 0.9 * (w0 + 1), 1e-6), "EMA: the update formula");
    {
      auto swapped = ema.swap_into(lin);  // evaluate with the EMA weights...
      expect(lin.weight.to_vector()[0] == shadow, "swap_into: the module holds the EMA weights");
    }
    expect(lin.weight.to_vector()[0] == w0 + 1.0f, "...and gets its own back, bit for bit");
  }

  // ---- the state an optimizer checkpoints
  optim::OptimizerState<float> st = opt.state_dict();
  expect(st.meta.kind == "AdamW" && st.meta.step == 100 && st.tensors[0].first == "step" &&
             st.tensors[2].first == "state.0.0.exp_avg",
         "state_dict: stable names");

  if (failures) return 1;
  std::printf("optimizers: all checks passed\n");
  return 0;
}
