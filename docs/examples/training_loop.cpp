// The guide's training-loop example (docs/guide/training-loop.md): a small MLP
// fitted to y = exp(-x²/2) on strata::train::TrainLoop, stopped by SIGINT half
// way, resumed with resume = "auto", and checked to end where one
// uninterrupted run ends. ctest runs it; it exits non-zero if any of that fails.
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

using namespace strata;
namespace fs = std::filesystem;

struct Mlp : nn::Module<float> {
  std::shared_ptr<nn::Linear<float>> fc1, fc2;
  explicit Mlp(Generator& g) {
    fc1 = register_module("fc1", std::make_shared<nn::Linear<float>>(1, 32, g));
    fc2 = register_module("fc2", std::make_shared<nn::Linear<float>>(32, 1, g));
  }
  Tensor<float> forward(const Tensor<float>& x) const { return fc2->forward(tanh(fc1->forward(x))); }
};

struct Fit {
  train::LoopResult result;
  std::vector<float> weights;
};

// One invocation of the run in `dir`; `stop_after` > 0 sends SIGINT after that step.
Fit fit(const fs::path& dir, const std::string& resume, int64_t stop_after) {
  Generator init(0), data(1);
  const Tensor<float> x = rand<float>({256, 1}, data) * 6.0f - 3.0f;
  const Tensor<float> y = exp(x * x * -0.5f);  // a bump: y = exp(-x²/2)
  Mlp net(init);
  optim::AdamW<float> opt(net.parameters(), 1e-2);
  optim::LRScheduler<float> sched(opt, optim::CosineWarmup(20, 400));
  train::Sampler sampler(256, {.batch_size = 32, .shuffle = true, .seed = 2});

  train::Resumable<float> state{.model = &net, .optimizer = &opt, .scheduler = &sched};
  const nlohmann::json identity = {{"lr", 1e-2}, {"steps", 400}, {"batch", 32}};  // what a resume must match
  train::TrainLoop<float> loop({.name = "sine",
                                .steps = 400,
                                .checkpoint_dir = (dir / "checkpoints").string(),
                                .checkpoint_every = 100,
                                .resume = resume,
                                .eval_every = 100,
                                .metrics = (dir / "metrics.jsonl").string(),
                                .progress = false,
                                .on_step = [&](int64_t done) {
                                  if (done == stop_after) std::raise(SIGINT);  // as Ctrl-C would
                                }},
                               state, identity);
  train::bind_loader(loop, sampler);  // the batch order is saved and restored with the rest
  Fit f;
  f.result = loop.run(
      [&](int64_t) {
        const Tensor<int64_t> idx = from_vector(sampler.next());
        const Tensor<float> loss = mse_loss(net.forward(index_select(x, 0, idx)), index_select(y, 0, idx));
        opt.zero_grad();
        loss.backward();
        opt.step();
        sched.step();
        return train::StepOutput{.loss = loss.item(), .metrics = {{"lr", opt.param_groups()[0].lr}}};
      },
      [&](int64_t) {
        NoGradGuard no_grad;
        return train::MetricRow{{"mse", mse_loss(net.forward(x), y).item()}};
      });
  for (const auto& p : net.parameters())
    for (float v : p.to_vector()) f.weights.push_back(v);
  return f;
}

int main() {
  const fs::path root = fs::temp_directory_path() / ("strata-guide-loop-" + std::to_string(::getpid()));
  fs::remove_all(root);
  const Fit whole = fit(root / "whole", "none", 0);
  const Fit first = fit(root / "parts", "none", 150);  // stopped: a checkpoint at step 150
  const Fit rest = fit(root / "parts", "auto", 0);     // resumed there
  fs::remove_all(root);

  std::printf("uninterrupted: %lld steps, loss %.4f -> %.4f\n", static_cast<long long>(whole.result.steps),
              whole.result.loss_head(), whole.result.loss_tail());
  std::printf("stopped at %lld, resumed from %lld to %lld\n", static_cast<long long>(first.result.steps),
              static_cast<long long>(rest.result.first_step), static_cast<long long>(rest.result.steps));
  const bool ok = first.result.stopped && rest.result.first_step == 150 && rest.weights == whole.weights &&
                  whole.result.loss_tail() < 0.1 * whole.result.loss_head();
  std::printf("%s\n", ok ? "resumed run is bitwise the uninterrupted one; the loss fell tenfold" : "FAILED");
  return ok ? 0 : 1;
}
