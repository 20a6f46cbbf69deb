#pragma once
// One world-action model run (the `geolam_wam train` subcommand):
// the feature cache (feature_cache.hpp) -> clips, standardization and noised
// batches (wam_data.hpp) -> WorldActionModel with the Video DiT initialised
// from the video prior (video_prior.hpp) -> L_wam = λ_vid L_vid + λ_lat L_lat
// + λ_act L_act -> AdamW, linear warmup then cosine decay, gradient
// clipping (common/scheduled_adamw.hpp) -> an EMA of the weights, which the
// evaluation reads (decay about 0.995 with warm-up at these run lengths,
// strata::optim::EMA) -> a run folder
//
//   <out>/checkpoints/checkpoint-<step>.safetensors  the last keep_checkpoints (model, AdamW moments,
//                                                    schedule, EMA shadow, batch order, step)
//   <out>/metrics.jsonl     train rows (loss, vid, lat, act, lr, grad_norm, ema_decay) and eval rows
//                           (wam_eval.hpp, on the EMA weights)
//   <out>/wam.safetensors   the artifact (wam_artifact.hpp) with the EMA weights, written at the end
//
// A run is a function of its options: the batch order comes from a seeded
// Sampler and each batch's noise from (seed, step) (wam_data.hpp), so a run
// resumed from a checkpoint (--resume auto) ends with the bitwise weights,
// EMA and artifact of an uninterrupted one. SIGINT/SIGTERM save a checkpoint
// and return (stopped = true). Bad input — a missing or corrupt cache or
// prior, a config the cache does not fit, a checkpoint of other settings —
// throws before anything is written, and a fresh run refuses a run folder
// that already holds checkpoints (lam_trainer.hpp's rules).
//
// Presets (wam_train_preset): tiny is the CI/README demo; small the
// experiments' rows. Step times measured on 2 cores (see wam_train_preset).
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "geolam/common/content_hash.hpp"
#include "geolam/common/run_result.hpp"
#include "geolam/common/scheduled_adamw.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/video_prior.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_eval.hpp"
#include "geolam/wam/wam_loss.hpp"
#include "geolam/wam/world_action_model.hpp"
#include "geolam/world/config_json.hpp"

namespace geolam {

// The training defaults of a preset (the model's come from wam_preset).
struct WamTrainPreset {
  int64_t steps = 0, batch = 0;
  double lr = 0;
  int64_t warmup = 0;
};

// Step times of L_wam + AdamW + EMA (measured 2026-12 on the 2-core machine
// while other jobs ran; "CPU" is process CPU time per step, i.e. the wall time
// of one quiet core):
//   tiny   batch 16: 0.021-0.023 s CPU; 0.04-0.05 s wall on 2 threads at load ~5
//   small  batch 32: 0.27-0.28 s CPU (the same summed over 2 threads); 0.57 s
//          wall on 2 threads at load ~5, 0.7-1.0 s at load ~7
// tiny: the CI/README demo, 400 steps: ~10-20 s. Learning rates measured on a
// synthetic cache (tests/geolam/test_wam_train.cpp; held-out open-loop action
// MSE, mean predictor 0.79): 400 steps at lr 1e-3 -> 0.145, at 2e-3 -> 0.093;
// 150 steps at 2e-3 -> 0.28, at 3e-3 -> 0.23. Hence 2e-3 with clipping at 1.
// small: a fixed step count for the closed-loop comparison (3 rows x 2 seeds
// in at most 90 minutes on 2 cores, about 8-10 minutes of training per row):
// 2000 steps are 9.3 min at one quiet core's 0.28 s/step and ~6-7 min when
// the second core helps, plus the evaluations (a few seconds each at 64 clips).
// On the synthetic cache 300 steps reach 0.053 at lr 5e-4 and 0.042 at 1e-3.
inline WamTrainPreset wam_train_preset(const std::string& name) {
  if (name == "tiny") return {.steps = 400, .batch = 16, .lr = 2e-3, .warmup = 20};
  if (name == "small") return {.steps = 2000, .batch = 32, .lr = 1e-3, .warmup = 100};
  throw std::invalid_argument("wam_train_preset: unknown preset '" + name + "'; expected tiny or small");
}

struct WamTrainOptions {
  std::string cache;   // feature cache (FeatureCache::save), with robot demonstrations
  std::string prior;   // video prior (train_video_prior); empty: the Video DiT starts from its random initialization
  std::string out;     // run folder: checkpoints/, metrics.jsonl, wam.safetensors
  std::string preset = "tiny";  // wam_preset + wam_train_preset
  std::string config;           // optional JSON file overlaying WamConfig keys on the preset
  std::string lam = "geolam";   // cache LAM name of Z*; "" or latent = false -> the Fast-WAM baseline
  bool latent = true;           // false: the baseline without latent tokens (no latent parameters at all)
  int64_t steps = -1, batch = -1;  // -1: the preset's
  double lr = -1;                  // -1: the preset's
  double min_lr_ratio = 0.1, weight_decay = 0.05, clip_grad = 1.0;
  int64_t warmup = -1;             // -1: the preset's
  double ema_decay = 0.995;        // with warm-up: min(decay, (1 + n) / (10 + n))
  uint64_t seed = 0;               // initialization, batch order and noise
  double holdout_fraction = 0.1;   // robot demos held out (by episode)
  uint64_t split_seed = 0;         // the split, and the evaluation's clips and noise (the same for every seed)
  WamClipSpec spec;                // k, H, future offsets, execute
  int64_t eval_every = 0;          // 0: at the start and the end only
  int64_t eval_clips = 64, euler_steps = 10;
  int64_t checkpoint_every = 0;    // 0: only at the end and on SIGINT/SIGTERM
  int64_t keep_checkpoints = 2;
  std::string resume = "none";     // "none", "auto" (newest in the run folder) or a checkpoint path
  bool progress = true;
  int threads = 0;                 // 0: the default (physical cores)
  int64_t log_every = 10;          // progress lines when stderr is not a terminal
  std::string row;                 // the artifact's "row" metadata (the comparison's row name); empty: none
  // Called after every optimizer step with the number of steps done (tests, the comparison runner).
  std::function<void(int64_t)> on_step;
  // Alone, or one rank of a data-parallel job (strata/train/parallel.hpp):
  // each rank draws the batch, or batch / ranks with ranks.fixed_global_batch.
  strata::train::Ranks<float> ranks;
  // The model's matrix products (strata/ops/autocast.hpp); the optimizer, its state and the EMA stay fp32.
  strata::Precision precision = strata::Precision::fp32;

  int64_t resolved_steps() const { return steps >= 0 ? steps : wam_train_preset(preset).steps; }
  int64_t resolved_batch() const { return batch >= 0 ? batch : wam_train_preset(preset).batch; }
  double resolved_lr() const { return lr >= 0 ? lr : wam_train_preset(preset).lr; }
  int64_t resolved_warmup() const {
    const int64_t w = warmup >= 0 ? warmup : wam_train_preset(preset).warmup;
    return std::min(w, resolved_steps() - 1);  // a short run still decays
  }
  // The cache LAM whose Z* is the latent target; empty for the baseline.
  std::string resolved_lam() const { return latent ? lam : std::string(); }

  // Throws std::invalid_argument naming the first option out of range.
  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("WamTrainOptions: " + what);
    };
    need(!cache.empty(), "cache (a feature cache file) is required");
    need(!out.empty(), "out (the run folder) is required");
    wam_train_preset(preset);  // throws for an unknown preset
    need(steps == -1 || steps >= 1, "steps must be at least 1 (or -1 for the preset's), got " + std::to_string(steps));
    need(batch == -1 || batch >= 1, "batch must be at least 1 (or -1 for the preset's), got " + std::to_string(batch));
    need(lr == -1 || (lr > 0 && lr < 1), "lr must be in (0, 1) (or -1 for the preset's), got " + std::to_string(lr));
    need(warmup >= -1, "warmup must be >= 0 (or -1 for the preset's)");
    need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio must be in [0, 1]");
    need(weight_decay >= 0, "weight_decay must be non-negative");
    need(clip_grad >= 0, "clip_grad must be non-negative");
    need(ema_decay >= 0 && ema_decay <= 1, "ema_decay must be in [0, 1]");
    need(holdout_fraction >= 0 && holdout_fraction < 1, "holdout_fraction must be in [0, 1)");
    need(eval_every >= 0, "eval_every must be non-negative");
    need(eval_clips >= 0, "eval_clips must be non-negative");
    need(euler_steps >= 1, "euler_steps must be at least 1");
    need(checkpoint_every >= 0, "checkpoint_every must be non-negative");
    need(keep_checkpoints >= 1, "keep_checkpoints must be at least 1");
    need(log_every >= 1, "log_every must be at least 1");
    need(threads >= 0, "threads must be non-negative");
    try {
      spec.validate();
    } catch (const std::exception& e) {
      need(false, e.what());
    }
  }
};

struct WamTrainResult {
  std::string artifact;    // wam.safetensors (empty when the run was stopped before the end)
  std::string checkpoint;  // the last checkpoint written
  std::string metrics;     // metrics.jsonl
  double seconds = 0;      // wall time of the optimizer steps of this invocation
  int64_t steps = 0;       // steps done in total (a resumed run counts the earlier ones)
  bool stopped = false;    // a signal stopped the run (checkpoint saved, no artifact)
  int signal = 0;
  // Mean L_wam of the first and the last 10 steps run by this invocation.
  double loss_head = std::numeric_limits<double>::quiet_NaN(), loss_tail = loss_head;
  WamEval eval_start, eval_end;  // held out, EMA weights (eval_start at the step the run began)
};

inline constexpr const char* kWamRunCheckpoints = "checkpoints";
inline constexpr const char* kWamRunMetrics = "metrics.jsonl";
inline constexpr const char* kWamRunCurves = "curves.png";  // the loss and held-out curves (with gnuplot)
inline constexpr const char* kWamRunArtifact = "wam.safetensors";

namespace wam_train_detail {

inline constexpr const char* kWho = "geolam_wam train";
inline constexpr int64_t kProjectAfter = 20;  // steps before the projected total is printed

// The preset's architecture, the --config overlay, and latent = false for the baseline.
inline WamConfig model_config(const WamTrainOptions& o) {
  WamConfig cfg = wam_preset(o.preset);
  if (!o.config.empty()) {
    nlohmann::json j = config_json::read_file(o.config, "config");
    try {
      from_json(j, cfg);
    } catch (const std::exception& e) {
      throw std::runtime_error("config '" + o.config + "': " + e.what());
    }
  }
  if (o.resolved_lam().empty()) cfg.latent = false;  // the Fast-WAM-style baseline
  cfg.validate();
  return cfg;
}

inline FeatureCache load_cache(const std::string& path) {
  if (!std::filesystem::is_regular_file(path))
    throw std::runtime_error("cache: no feature cache file at '" + path + "' (geolam_wam cache writes one)");
  try {
    return FeatureCache::load(path);
  } catch (const std::exception& e) {
    const std::string m = e.what();
    throw std::runtime_error(m.find(path) != std::string::npos ? m : "cache '" + path + "': " + m);
  }
}

// What a checkpoint must agree with to be resumed: everything that changes
// the numbers of the run (not where it logs or how often it saves). `init`
// is the fingerprint of the initial weights (seed, config and prior).
inline nlohmann::json run_identity(const WamTrainOptions& o, const WamConfig& cfg, const std::string& lam,
                                   const FeatureCache& cache, const WamClipSource& data, const std::string& init) {
  return {{"model", cfg},
          {"lam", lam},
          {"lam_hash", lam.empty() ? std::string() : cache.info().lam_hash.at(lam)},
          {"cache_hash", cache.hash()},
          {"init", init},
          {"steps", o.resolved_steps()},
          {"batch", o.resolved_batch()},
          {"lr", o.resolved_lr()},
          {"warmup", o.resolved_warmup()},
          {"min_lr_ratio", o.min_lr_ratio},
          {"weight_decay", o.weight_decay},
          {"clip_grad", o.clip_grad},
          {"ema_decay", o.ema_decay},
          {"seed", o.seed},
          {"holdout_fraction", o.holdout_fraction},
          {"split_seed", o.split_seed},
          {"spec", o.spec},
          {"train_clips", data.train().size()}};
}

// A run on several ranks also records how its batch splits: a resume on
// another number of ranks would draw other clips and noise.
inline nlohmann::json run_identity_of_ranks(nlohmann::json identity, const WamTrainOptions& o) {
  if (o.ranks.size() > 1) {
    identity["world_size"] = o.ranks.size();
    identity["rank_batch"] = o.ranks.per_rank(o.resolved_batch());
  }
  return identity;
}


inline strata::train::MetricRow eval_row(const WamEval& e) {
  strata::train::MetricRow r{{"action_mse", e.action_mse},
                             {"action_mse_shuffled_context", e.action_mse_shuffled_context},
                             {"mean_predictor_mse", e.mean_predictor_mse},
                             {"vid", e.vid},
                             {"act", e.act},
                             {"clips", e.clips}};
  if (std::isfinite(e.lat)) r.emplace_back("lat", e.lat);
  return r;
}

}  // namespace wam_train_detail

inline WamTrainResult train_wam(const WamTrainOptions& o) {
  namespace fs = std::filesystem;
  using namespace wam_train_detail;
  o.validate();
  if (o.threads > 0) strata::set_num_threads(o.threads);
  const int64_t steps = o.resolved_steps(), batch = o.ranks.per_rank(o.resolved_batch());
  o.ranks.check(o.resolved_batch());
  const strata::train::RunRank rank = o.ranks.rank();
  std::ostream& say = rank.is_main() ? std::cerr : strata::train::nowhere();
  // Each rank draws its own noise; rank 0 the single process's.
  const uint64_t noise_seed = o.seed ^ (0x9E3779B97F4A7C15ull * static_cast<uint64_t>(rank.rank));

  // ---- inputs, all read and checked before anything is written
  const WamConfig cfg = model_config(o);
  const std::string lam = cfg.latent ? o.lam : std::string();
  if (!o.prior.empty() && !fs::is_regular_file(o.prior))
    throw std::runtime_error("prior: no video prior file at '" + o.prior + "' (geolam_wam prior writes one)");
  const FeatureCache cache = load_cache(o.cache);
  std::optional<WamClipSource> source;
  try {
    source.emplace(cache, cfg, WamDataOptions{.spec = o.spec, .lam = lam, .holdout_fraction = o.holdout_fraction,
                                              .split_seed = o.split_seed});
  } catch (const std::exception& e) {
    throw std::runtime_error("cache '" + o.cache + "' does not fit the model: " + e.what());
  }
  const WamClipSource& data = *source;
  if (static_cast<int64_t>(data.train().size()) < batch * rank.size)
    throw std::runtime_error("cache '" + o.cache + "' has " + std::to_string(data.train().size()) +
                             " training clips, fewer than one batch of " + std::to_string(batch * rank.size));
  if (fs::exists(o.out) && !fs::is_directory(o.out))
    throw std::runtime_error("--out '" + o.out + "' exists and is not a folder");

  // ---- model (Video DiT from the prior), optimizer and schedule, EMA
  strata::Generator init(o.seed);
  WorldActionModel<float> model(cfg, init);
  if (!o.prior.empty()) {
    VideoPriorFile prior;
    try {
      prior = load_video_prior_file(o.prior, *model.video, cache);
    } catch (const std::exception& e) {
      const std::string m = e.what();
      throw std::runtime_error(m.find(o.prior) != std::string::npos ? m : "prior '" + o.prior + "': " + m);
    }
    // One video scale for the prior and every row (wam_data.hpp), and a prior
    // that never saw this run's held-out demos: both hold when the prior was
    // fitted on this split of this cache.
    const Standardizer<float>& mine = data.standardization().video;
    if (prior.video.mean().to_vector() != mine.mean().to_vector() ||
        prior.video.std().to_vector() != mine.std().to_vector())
      throw std::runtime_error("prior '" + o.prior + "' was trained with other video statistics (its split: "
                               "holdout_fraction " + std::to_string(prior.options.holdout_fraction) + ", split_seed " +
                               std::to_string(prior.options.split_seed) + "; this run: " +
                               std::to_string(o.holdout_fraction) + ", " + std::to_string(o.split_seed) +
                               "), so it may have seen this run's held-out demos; train the prior with this split");
  }
  o.ranks.replicate(model);  // rank 0's initialization on every rank, before its fingerprint
  const nlohmann::json identity =
      run_identity_of_ranks(run_identity(o, cfg, lam, cache, data, module_fingerprint(model.state_dict())), o);
  ScheduledAdamW opt(model.named_parameters(), {.lr = o.resolved_lr(),
                                                .min_lr_ratio = o.min_lr_ratio,
                                                .warmup = o.resolved_warmup(),
                                                .steps = steps,
                                                .weight_decay = o.weight_decay,
                                                .clip_grad = o.clip_grad});
  strata::optim::EMA<float> ema(model, o.ema_decay, /*warmup=*/true);
  strata::train::Sampler sampler(static_cast<int64_t>(data.train().size()),
                                 {.batch_size = batch, .shuffle = true, .drop_last = true, .seed = o.seed,
                                  .rank = rank.rank, .world_size = rank.size});

  // ---- run folder and the loop (strata::train::TrainLoop: resume, stop, checkpoints, metrics, progress)
  fs::create_directories(o.out);  // only now, after every input was read
  WamTrainResult result;
  result.metrics = (fs::path(o.out) / kWamRunMetrics).string();
  // The EMA shadow is part of the run: the artifact is made from it.
  strata::train::Resumable<float> state{
      .model = &model, .optimizer = &opt.optimizer(), .scheduler = &opt.scheduler(), .ema = &ema};
  strata::train::LoopOptions loop_options{.name = kWho,
                                        .label = "wam",
                                        .steps = steps,
                                        .checkpoint_dir = (fs::path(o.out) / kWamRunCheckpoints).string(),
                                        .keep_checkpoints = static_cast<int>(o.keep_checkpoints),
                                        .checkpoint_every = o.checkpoint_every,
                                        .resume = o.resume,
                                        .eval_every = o.eval_every,
                                        .metrics = result.metrics,
                                        .curves = (fs::path(o.out) / kWamRunCurves).string(),
                                        .curve_keys = {"loss", "action_mse", "mean_predictor_mse"},
                                        .progress = o.progress,
                                        .log_every = o.log_every,
                                        .project_after = kProjectAfter,
                                        .on_step = o.on_step,
                                        .precision = o.precision};
  strata::train::use_ranks(loop_options, o.ranks.parallel);
  strata::train::TrainLoop<float> loop(loop_options, state, identity);
  strata::train::bind_loader(loop, sampler);
  loop.resume();

  const WamSplit& split = data.split();
  say << kWho << ": " << split.train.size() << " training / " << split.held_out.size()
            << " held-out robot demos, " << data.train().size() << " training clips, " << data.held_out().size()
            << " held out; " << (cfg.latent ? "Z* of '" + lam + "'" : std::string("baseline without latent tokens"))
            << "; Video DiT from " << (o.prior.empty() ? std::string("its random initialization") : "'" + o.prior + "'")
            << "\n";
  say << kWho << ": preset " << o.preset << ", " << model.num_parameters() << " parameters, " << steps
            << " steps of " << batch * rank.size << " clips, lr " << o.resolved_lr() << ", EMA " << o.ema_decay << ", "
            << strata::precision_name(o.precision) << ", " << strata::get_num_threads() << " threads"
            << (rank.size > 1 ? " per rank, " + std::to_string(rank.size) + " ranks of " + std::to_string(batch) +
                                    " clips each"
                              : std::string())
            << "\n";

  // ---- the held-out evaluation (with the EMA weights) and the step
  std::vector<WamEval> evals;  // at the start, every eval_every steps, at the end
  auto evaluate = [&](int64_t) {
    {
      auto swapped = ema.swap_into(model);
      evals.push_back(evaluate_wam(model, data, data.held_out(), o.eval_clips, o.euler_steps, o.split_seed));
    }
    return evals.back().clips > 0 ? eval_row(evals.back()) : strata::train::MetricRow{};
  };
  auto step_fn = [&](int64_t step) {
    const WamBatch b = data.batch(data.train(), sampler.next(), noise_seed, step);
    const WamPrediction<float> pred = model.forward(b.inputs);
    const WamLosses<float> l = wam_loss(cfg, pred.u_vid, pred.u_lat, pred.u_act, b.targets);
    // The mean over the ranks, known to all before backward: every rank skips a non-finite step together.
    strata::train::StepOutput out{.loss = o.ranks.mean(static_cast<double>(l.total.item()))};
    if (!std::isfinite(out.loss)) return out;  // the loop stops the run, naming the step
    const ScheduledAdamW::Update u = opt.step(l.total, o.ranks);
    const double decay = ema.current_decay();
    ema.update(model);
    const double act = static_cast<double>(l.act.item());
    out.metrics = {{"vid", static_cast<double>(l.vid.item())}, {"act", act}};
    if (cfg.latent) out.metrics.emplace_back("lat", static_cast<double>(l.lat.item()));
    out.metrics.emplace_back("lr", u.lr);
    out.metrics.emplace_back("grad_norm", u.grad_norm);
    out.metrics.emplace_back("ema_decay", decay);
    out.shown = {{"act", act}};
    return out;
  };

  // ---- train
  const strata::train::LoopResult run = loop.run(step_fn, evaluate);
  take_loop_result(result, run, evals);
  if (run.stopped) return result;  // a checkpoint, no export
  const int64_t step = run.steps, first = run.first_step;

  // ---- the artifact: the EMA weights
  result.artifact = (fs::path(o.out) / kWamRunArtifact).string();
  strata::io::Metadata extra{{"generator", kWho},
                             {"preset", o.preset},
                             {"steps", std::to_string(step)},
                             {"seed", std::to_string(o.seed)},
                             {"ema_decay", std::to_string(o.ema_decay)},
                             {"cache", o.cache},
                             {"prior", o.prior}};
  if (!o.row.empty()) extra["row"] = o.row;
  if (rank.is_main()) {
    auto swapped = ema.swap_into(model);
    save_wam_artifact(result.artifact, model, data.standardization(), o.spec, cache.info().ev_hash, lam,
                      identity.at("lam_hash").get<std::string>(), cache.hash(), std::move(extra));
  }
  o.ranks.barrier();  // the artifact is in place before any rank returns it
  const int64_t ran = step - first;
  if (ran > 0)
    say << kWho << ": " << ran << " steps in " << result.seconds << " s ("
              << result.seconds / static_cast<double>(ran) << " s/step); L_wam " << result.loss_head
              << " (first 10 steps) -> " << result.loss_tail << " (last 10)\n";
  if (result.eval_end.clips > 0)
    say << kWho << ": held-out open-loop action MSE (standardized, EMA weights) " << result.eval_start.action_mse
              << " -> " << result.eval_end.action_mse << "; mean predictor " << result.eval_end.mean_predictor_mse
              << ", C^t shuffled across samples " << result.eval_end.action_mse_shuffled_context << "\n";
  if (const std::string cost = o.ranks.summary(); !cost.empty()) say << kWho << ": " << cost << "\n";
  say << kWho << ": checkpoint '" << result.checkpoint << "', artifact '" << result.artifact << "'\n";
  return result;
}

}  // namespace geolam
