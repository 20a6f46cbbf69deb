#pragma once
// Pretraining of E_v (frame_autoencoder.hpp) on rendered world frames: the
// reconstruction MSE, optimized as the GFM is (common/scheduled_adamw.hpp).
// It is trained once and frozen before the world-action model sees it.
//
// Frames come from gfm/frame_source.hpp's WorldFrames on a stream of the seed
// of their own, so E_v does not see exactly the GFM's frames; step k reads
// samples [k·batch, (k+1)·batch), so a run is a pure function of the options.
#include <cstdint>
#include <functional>
#include <nlohmann/json.hpp>
#include <numeric>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/train.hpp>

#include "geolam/common/scheduled_adamw.hpp"
#include "geolam/gfm/frame_source.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/world/config_json.hpp"

namespace geolam {

struct FrameAutoencoderTrainOptions {
  int64_t steps = 300;
  int64_t batch = 8;
  double lr = 2e-3;
  double min_lr_ratio = 0.1;  // the cosine ends at lr · min_lr_ratio
  int64_t warmup = 20;        // capped at steps - 1
  double weight_decay = 0.05;
  double clip_grad = 1.0;       // max global gradient norm; 0 = no clipping
  double human_fraction = 0.4;  // rendered frames: share from human clips,
  double robot_fraction = 0.2;  // from robot demonstrations (the rest: static tabletop scenes)
  uint64_t seed = 0;

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("FrameAutoencoderTrainOptions: " + what);
    };
    need(steps >= 1, "steps must be at least 1, got " + std::to_string(steps));
    need(batch >= 1, "batch must be at least 1, got " + std::to_string(batch));
    need(lr > 0, "lr must be positive");
    need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio must be in [0, 1]");
    need(warmup >= 0, "warmup must be non-negative");
    need(weight_decay >= 0, "weight_decay must be non-negative");
    need(clip_grad >= 0, "clip_grad must be non-negative");
    need(human_fraction >= 0 && robot_fraction >= 0 && human_fraction + robot_fraction <= 1,
         "human_fraction and robot_fraction must be non-negative and sum to at most 1");
  }

  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& o, Visit&& v) {
    v("steps", o.steps);
    v("batch", o.batch);
    v("lr", o.lr);
    v("min_lr_ratio", o.min_lr_ratio);
    v("warmup", o.warmup);
    v("weight_decay", o.weight_decay);
    v("clip_grad", o.clip_grad);
    v("human_fraction", o.human_fraction);
    v("robot_fraction", o.robot_fraction);
    v("seed", o.seed);
  }
};

inline void to_json(nlohmann::json& j, const FrameAutoencoderTrainOptions& o) { j = config_json::write_fields(o); }
// Overlays the keys present in j (unknown keys, wrong types and invalid results are errors).
inline void from_json(const nlohmann::json& j, FrameAutoencoderTrainOptions& o) {
  config_json::read_fields(j, o, "FrameAutoencoderTrainOptions");
  o.validate();
}

// The rendered frames E_v trains on (held-out frames: the same source with another seed).
inline WorldFrames frame_autoencoder_frames(int64_t image_size, const FrameAutoencoderTrainOptions& o) {
  return WorldFrames(static_cast<int>(image_size), mix_seed(o.seed, 0x4576ull /* "Ev" */), o.human_fraction,
                     o.robot_fraction);
}

struct FrameAutoencoderStep {
  int64_t step;      // 0-based
  double loss;       // reconstruction MSE of this step's batch, before the update
  double lr, grad_norm;
};

// Trains `model` in place on the one training loop (strata::train::TrainLoop;
// `loop` sets its name, progress bar, metrics and, with a checkpoint folder,
// resume; steps come from o); calls progress (if set) after every step and
// returns the last step's record.
inline FrameAutoencoderStep pretrain_frame_autoencoder(
    FrameAutoencoder<float>& model, const FrameAutoencoderTrainOptions& o,
    const std::function<void(const FrameAutoencoderStep&)>& progress = {},
    strata::train::LoopOptions loop = {.name = "E_v", .progress = false}) {
  o.validate();
  const WorldFrames frames = frame_autoencoder_frames(model.config().image_size, o);
  ScheduledAdamW train(model.named_parameters(), {.lr = o.lr,
                                                  .min_lr_ratio = o.min_lr_ratio,
                                                  .warmup = o.warmup,
                                                  .steps = o.steps,
                                                  .weight_decay = o.weight_decay,
                                                  .clip_grad = o.clip_grad});
  strata::train::Resumable<float> state{
      .model = &model, .optimizer = &train.optimizer(), .scheduler = &train.scheduler()};
  loop.steps = o.steps;
  strata::train::TrainLoop<float> runner(std::move(loop), state, {{"model", model.config()}, {"train", o}});
  model.train();
  FrameAutoencoderStep rec{};
  std::vector<int64_t> indices(static_cast<std::size_t>(o.batch));
  const strata::train::LoopResult run = runner.run([&](int64_t k) {
    std::iota(indices.begin(), indices.end(), k * o.batch);  // step k reads samples [k·batch, (k+1)·batch)
    const strata::Tensor<float> images = frames.batch(indices).images;
    const strata::Tensor<float> loss = model.reconstruction_loss(images);
    const ScheduledAdamW::Update u = train.step(loss);
    rec = {k, static_cast<double>(loss.item()), u.lr, u.grad_norm};
    if (progress) progress(rec);
    return strata::train::StepOutput{.loss = rec.loss, .metrics = {{"lr", u.lr}, {"grad_norm", u.grad_norm}}};
  });
  model.eval();
  if (run.stopped)
    throw std::runtime_error("E_v pretraining: stopped by signal " + std::to_string(run.signal) + " at step " +
                             std::to_string(run.steps));
  return rec;
}

}  // namespace geolam
