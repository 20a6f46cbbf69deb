#pragma once
// One run of a state-conditioned row (state_action_model.hpp): the WAM's
// demonstrations with their regenerated privileged states (state_data.hpp),
// trained as the WAM rows are (wam_trainer.hpp): AdamW with linear warmup
// and cosine decay and clipping (common/scheduled_adamw.hpp), an EMA of the
// weights that the evaluation and the artifact read, on the one training
// loop (strata::train::TrainLoop: resume, stop signals, checkpoints,
// metrics). The preset, steps, batch, lr, clip spec, split and seed are the
// WAM trainer's options (StateTrainOptions::train), so a state row and a WAM
// row of one comparison differ only in what they read.
//
//   <out>/checkpoints/checkpoint-<step>.safetensors   model, AdamW, schedule, EMA, batch order, step
//   <out>/metrics.jsonl                               train rows (loss, lr, grad_norm, ema_decay), eval rows
//   <out>/state.safetensors                           the artifact (state_artifact.hpp), EMA weights
//
// The batch order comes from a seeded Sampler and each batch's noise from
// (seed, step), so a resumed run ends bitwise equal to an uninterrupted one.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "geolam/common/content_hash.hpp"
#include "geolam/common/run_result.hpp"
#include "geolam/common/scheduled_adamw.hpp"
#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/state_action_model.hpp"
#include "geolam/wam/state_artifact.hpp"
#include "geolam/wam/state_data.hpp"
#include "geolam/wam/wam_eval.hpp"
#include "geolam/wam/wam_trainer.hpp"

namespace geolam {

struct StateTrainOptions {
  // cache, out, preset, config, steps, batch, lr, warmup, ..., spec, seed,
  // holdout_fraction, split_seed, eval_*, euler_steps, checkpoint_*, resume,
  // progress, threads, row, on_step: as for a WAM row. prior, lam and latent
  // are not read.
  WamTrainOptions train;
  std::string data;           // the dataset folder the cache was built from; empty: the cache's record of it
  std::string head = "flow";  // "flow" or "mse"
  int64_t mlp_width = 256, mlp_blocks = 3;  // the mse head's
  // privileged_states(cache, data) computed by the caller (the comparison
  // regenerates them once for all its state rows); null: computed here.
  const std::vector<strata::Tensor<float>>* states = nullptr;

  void validate() const {
    train.validate();
    state_head_from_string(head);
    if (mlp_width < 1 || mlp_blocks < 0)
      throw std::invalid_argument("StateTrainOptions: mlp_width must be >= 1 and mlp_blocks >= 0");
  }
};

struct StateEval {
  double action_mse = std::numeric_limits<double>::quiet_NaN();  // sampled chunk vs the demo's, standardized, valid steps
  double mean_predictor_mse = action_mse;                        // the zero chunk's
  double loss = action_mse;                                      // the training loss at a fixed draw
  int64_t clips = 0;
};

struct StateTrainResult {
  std::string artifact, checkpoint, metrics;
  double seconds = 0;
  int64_t steps = 0;
  bool stopped = false;
  int signal = 0;
  double loss_head = std::numeric_limits<double>::quiet_NaN(), loss_tail = loss_head;
  StateEval eval_start, eval_end;
};

inline constexpr const char* kStateRunArtifact = "state.safetensors";

// The held-out evaluation: the same seeded subset of at most max_clips clips
// and the same chunking as evaluate_wam, the sampler's noise from Generator(seed).
inline StateEval evaluate_state_model(const StateActionModel<float>& model, const StateClipSource& data,
                                      const std::vector<WamClipIndex>& clips, int64_t max_clips, int64_t euler_steps,
                                      uint64_t seed) {
  StateEval out;
  const auto n = static_cast<int64_t>(clips.size());
  if (n == 0 || max_clips <= 0) return out;
  std::vector<int64_t> idx = strata::train::Sampler(n, {.batch_size = 1, .shuffle = true, .seed = seed}).permutation(0);
  idx.resize(static_cast<std::size_t>(std::min(n, max_clips)));
  strata::NoGradGuard no_grad;
  strata::Generator noise(seed);
  const WamConfig& a = model.config().action;
  double own = 0, zero = 0, valid = 0, loss = 0, samples = 0;
  const int64_t chunk = wam_eval_detail::kChunk;
  for (std::size_t lo = 0; lo < idx.size(); lo += static_cast<std::size_t>(chunk)) {
    const std::vector<int64_t> part(idx.begin() + static_cast<std::ptrdiff_t>(lo),
                                    idx.begin() + static_cast<std::ptrdiff_t>(std::min(idx.size(), lo + static_cast<std::size_t>(chunk))));
    const StateBatch<float> b = data.batch(clips, part, seed, 0);
    const auto B = static_cast<int64_t>(part.size());
    loss += static_cast<double>(model.loss(b).item()) * static_cast<double>(B);
    samples += static_cast<double>(B);
    const strata::Tensor<float> eps = strata::randn<float>(strata::Shape{B, a.horizon, a.action_dim}, noise);
    const strata::Tensor<float> s = model.sample(b.state, b.task, b.q, eps, euler_steps);
    double count = 0;
    wam_eval_detail::masked_sq_sum(s, b.x_act, b.action_mask, own, count);
    valid += count;
    count = 0;
    wam_eval_detail::masked_sq_sum(b.x_act, strata::Tensor<float>{}, b.action_mask, zero, count);
  }
  out.clips = static_cast<int64_t>(idx.size());
  if (valid > 0) {
    out.action_mse = own / valid;
    out.mean_predictor_mse = zero / valid;
  }
  out.loss = loss / samples;
  return out;
}

// The model's config from the options: the preset's (and --config's) Action
// DiT without latent tokens, the mse head's sizes.
inline StateModelConfig state_model_config(const StateTrainOptions& o) {
  WamTrainOptions t = o.train;
  t.latent = false;
  StateModelConfig c;
  c.head = o.head;
  c.action = wam_train_detail::model_config(t);
  c.action.horizon = o.train.spec.horizon;
  c.mlp_width = o.mlp_width;
  c.mlp_blocks = o.mlp_blocks;
  c.validate();
  return c;
}

inline StateTrainResult train_state_policy(const StateTrainOptions& o) {
  namespace fs = std::filesystem;
  const char* who = "geolam_wam state";
  o.validate();
  const WamTrainOptions& t = o.train;
  if (t.threads > 0) strata::set_num_threads(t.threads);
  const int64_t steps = t.resolved_steps(), batch = t.resolved_batch();

  // ---- inputs, read and checked before anything is written
  const StateModelConfig cfg = state_model_config(o);
  const FeatureCache cache = wam_train_detail::load_cache(t.cache);
  const std::string dataset = o.data.empty() ? cache.info().dataset : o.data;
  std::vector<strata::Tensor<float>> own;
  if (o.states == nullptr) own = privileged_states(cache, dataset);
  const StateClipSource data(cache, o.states != nullptr ? *o.states : own, t.spec, t.holdout_fraction, t.split_seed);
  if (static_cast<int64_t>(data.train().size()) < batch)
    throw std::runtime_error("cache '" + t.cache + "' has " + std::to_string(data.train().size()) +
                             " training clips, fewer than one batch of " + std::to_string(batch));
  if (fs::exists(t.out) && !fs::is_directory(t.out))
    throw std::runtime_error("--out '" + t.out + "' exists and is not a folder");

  strata::Generator init(t.seed);
  StateActionModel<float> model(cfg, init);
  const nlohmann::json identity = {{"model", cfg},
                                   {"cache_hash", cache.hash()},
                                   {"init", module_fingerprint(model.state_dict())},
                                   {"steps", steps},
                                   {"batch", batch},
                                   {"lr", t.resolved_lr()},
                                   {"warmup", t.resolved_warmup()},
                                   {"min_lr_ratio", t.min_lr_ratio},
                                   {"weight_decay", t.weight_decay},
                                   {"clip_grad", t.clip_grad},
                                   {"ema_decay", t.ema_decay},
                                   {"seed", t.seed},
                                   {"holdout_fraction", t.holdout_fraction},
                                   {"split_seed", t.split_seed},
                                   {"spec", t.spec},
                                   {"train_clips", data.train().size()}};
  ScheduledAdamW opt(model.named_parameters(), {.lr = t.resolved_lr(),
                                                .min_lr_ratio = t.min_lr_ratio,
                                                .warmup = t.resolved_warmup(),
                                                .steps = steps,
                                                .weight_decay = t.weight_decay,
                                                .clip_grad = t.clip_grad});
  strata::optim::EMA<float> ema(model, t.ema_decay, /*warmup=*/true);
  strata::train::Sampler sampler(static_cast<int64_t>(data.train().size()),
                                 {.batch_size = batch, .shuffle = true, .drop_last = true, .seed = t.seed});

  fs::create_directories(t.out);
  StateTrainResult result;
  result.metrics = (fs::path(t.out) / kWamRunMetrics).string();
  strata::train::Resumable<float> state{
      .model = &model, .optimizer = &opt.optimizer(), .scheduler = &opt.scheduler(), .ema = &ema};
  strata::train::TrainLoop<float> loop({.name = who,
                                        .label = "state",
                                        .steps = steps,
                                        .checkpoint_dir = (fs::path(t.out) / kWamRunCheckpoints).string(),
                                        .keep_checkpoints = static_cast<int>(t.keep_checkpoints),
                                        .checkpoint_every = t.checkpoint_every,
                                        .resume = t.resume,
                                        .eval_every = t.eval_every,
                                        .metrics = result.metrics,
                                        .curves = (fs::path(t.out) / kWamRunCurves).string(),
                                        .curve_keys = {"loss", "action_mse"},
                                        .progress = t.progress,
                                        .log_every = t.log_every,
                                        .project_after = wam_train_detail::kProjectAfter,
                                        .on_step = t.on_step,
                                        .precision = t.precision},
                                       state, identity);
  strata::train::bind_loader(loop, sampler);
  loop.resume();
  std::cerr << who << ": " << cfg.head << " head, " << model.num_parameters() << " parameters, "
            << data.split().train.size() << " training / " << data.split().held_out.size() << " held-out demos ("
            << data.train().size() << " clips), " << steps << " steps of " << batch << ", lr " << t.resolved_lr()
            << ", " << strata::get_num_threads() << " threads\n";

  std::vector<StateEval> evals;
  auto evaluate = [&](int64_t) {
    {
      auto swapped = ema.swap_into(model);
      evals.push_back(evaluate_state_model(model, data, data.held_out(), t.eval_clips, t.euler_steps, t.split_seed));
    }
    const StateEval& e = evals.back();
    return e.clips > 0 ? strata::train::MetricRow{{"action_mse", e.action_mse},
                                                  {"mean_predictor_mse", e.mean_predictor_mse},
                                                  {"loss", e.loss},
                                                  {"clips", static_cast<double>(e.clips)}}
                       : strata::train::MetricRow{};
  };
  auto step_fn = [&](int64_t step) {
    const StateBatch<float> b = data.batch(data.train(), sampler.next(), t.seed, step);
    const strata::Tensor<float> loss = model.loss(b);
    strata::train::StepOutput out{.loss = static_cast<double>(loss.item())};
    if (!std::isfinite(out.loss)) return out;
    const ScheduledAdamW::Update u = opt.step(loss);
    const double decay = ema.current_decay();
    ema.update(model);
    out.metrics = {{"lr", u.lr}, {"grad_norm", u.grad_norm}, {"ema_decay", decay}};
    out.shown = {{"loss", out.loss}};
    return out;
  };

  const strata::train::LoopResult run = loop.run(step_fn, evaluate);
  take_loop_result(result, run, evals);
  if (run.stopped) return result;
  result.artifact = (fs::path(t.out) / kStateRunArtifact).string();
  strata::io::Metadata extra{{"generator", who},
                             {"preset", t.preset},
                             {"steps", std::to_string(run.steps)},
                             {"seed", std::to_string(t.seed)},
                             {"ema_decay", std::to_string(t.ema_decay)},
                             {"cache", t.cache},
                             {"data", dataset}};
  if (!t.row.empty()) extra["row"] = t.row;
  {
    auto swapped = ema.swap_into(model);
    save_state_artifact(result.artifact, model, data.standardization(), t.spec, cache.hash(), std::move(extra));
  }
  if (run.steps > run.first_step)
    std::cerr << who << ": " << run.steps - run.first_step << " steps in " << result.seconds << " s; loss "
              << result.loss_head << " (first 10) -> " << result.loss_tail << " (last 10)\n";
  if (result.eval_end.clips > 0)
    std::cerr << who << ": held-out open-loop action MSE (standardized, EMA weights) " << result.eval_start.action_mse
              << " -> " << result.eval_end.action_mse << "; mean predictor " << result.eval_end.mean_predictor_mse
              << "\n";
  return result;
}

}  // namespace geolam
