#pragma once
// The optimizer every GeoLAM pretraining run uses: AdamW with decoupled
// weight decay (none on biases and norms), linear warmup then cosine decay to
// lr · min_lr_ratio, and global gradient-norm clipping. One object owns the
// optimizer and its schedule so that a run cannot step one without the other.
#include <algorithm>
#include <cstdint>
#include <strata/strata.hpp>
#include <strata/train/parallel.hpp>

namespace geolam {

struct ScheduledAdamWOptions {
  double lr = 1e-3;
  double min_lr_ratio = 0.1;
  int64_t warmup = 0;  // capped at steps - 1, so a short run still decays
  int64_t steps = 1;
  double weight_decay = 0.0;
  double clip_grad = 0.0;  // max global gradient norm; 0 = no clipping
};

class ScheduledAdamW {
 public:
  struct Update {
    double lr;         // the learning rate this step used
    double grad_norm;  // before clipping; 0 when not clipping
  };

  ScheduledAdamW(const strata::nn::NamedTensors<float>& params, const ScheduledAdamWOptions& o)
      : params_(values(params)),
        clip_(o.clip_grad),
        optimizer_(strata::optim::param_groups_no_decay(params, o.weight_decay), {.lr = o.lr}),
        scheduler_(optimizer_,
                   strata::optim::CosineWarmup(std::min(o.warmup, o.steps - 1), o.steps, o.min_lr_ratio)) {}
  ScheduledAdamW(const ScheduledAdamW&) = delete;  // the scheduler points at the optimizer
  ScheduledAdamW& operator=(const ScheduledAdamW&) = delete;

  // Backpropagates `loss` (a scalar; on several ranks, the gradients are
  // averaged over them), clips, and steps the optimizer and the schedule.
  Update step(const strata::Tensor<float>& loss, const strata::train::Ranks<float>& ranks = {}) {
    const double lr = optimizer_.param_groups()[0].lr;
    optimizer_.zero_grad();
    ranks.backward(loss);
    const double norm = clip_ > 0 ? strata::optim::clip_grad_norm_(params_, clip_) : 0.0;
    optimizer_.step();
    scheduler_.step();
    return {lr, norm};
  }

  strata::optim::AdamW<float>& optimizer() { return optimizer_; }
  strata::optim::LRScheduler<float>& scheduler() { return scheduler_; }

 private:
  static std::vector<strata::Tensor<float>> values(const strata::nn::NamedTensors<float>& named) {
    std::vector<strata::Tensor<float>> out;
    for (const auto& nt : named) out.push_back(nt.second);
    return out;
  }

  std::vector<strata::Tensor<float>> params_;
  double clip_;
  strata::optim::AdamW<float> optimizer_;
  strata::optim::LRScheduler<float> scheduler_;
};

}  // namespace geolam
