#pragma once
// One latent-action training run (the `geolam_lam train` subcommand):
// frozen GFM + LatentActionModel, AdamW with warmup and cosine decay,
// gradient clipping, λ_geo hold-then-ramp (lam_train_options.hpp), human
// clips from lam_data.hpp, and a run folder
//
//   <out>/checkpoints/checkpoint-<step>.safetensors   the last keep_checkpoints
//   <out>/metrics.jsonl      train rows (loss terms, lambda_pixel, lambda_geo in force, lr, grad_norm)
//                            and eval rows (held-out L_pixel with the own / a shuffled Z, lam_eval.hpp);
//                            L_geo is on M* standardized with training-split statistics (lam_data.hpp),
//                            so 1 is what predicting the training mean scores
//   <out>/encoder.safetensors  the frozen latent-action encoder (lam_export.hpp), written at the end
//
// A run is a function of its options: batches come from the seeded loader,
// so a run resumed from a checkpoint (--resume auto) ends with the bitwise
// parameters of an uninterrupted one. SIGINT/SIGTERM save a checkpoint and
// return (stopped = true). Bad input — a missing or corrupt dataset, token
// file, GFM, config or checkpoint — throws before anything is written, and a
// fresh run refuses a run folder that already holds checkpoints, so a good
// checkpoint is never overwritten by mistake.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "../common/content_hash.hpp"
#include "../common/run_result.hpp"
#include "../gfm/gfm_io.hpp"
#include "../tokenizer/motion_cues.hpp"
#include "../world/config_json.hpp"
#include "lam_config.hpp"
#include "lam_data.hpp"
#include "lam_eval.hpp"
#include "lam_export.hpp"
#include "lam_objective.hpp"
#include "lam_train_options.hpp"
#include "latent_action_model.hpp"

namespace geolam {

struct LamTrainResult {
  std::string checkpoint;  // the last checkpoint written
  std::string encoder;     // encoder.safetensors (empty when the run was stopped before the end)
  std::string metrics;     // metrics.jsonl
  double seconds = 0;      // wall time of the optimizer steps of this invocation
  double last_pixel = std::numeric_limits<double>::quiet_NaN();
  double last_geo = std::numeric_limits<double>::quiet_NaN();
  double last_feature = std::numeric_limits<double>::quiet_NaN();
  // Mean training loss of the first and the last 10 steps run, and of its L_pixel term alone (the total
  // jumps when λ_geo switches L_geo on, so the pixel term is the one to compare).
  double loss_head = std::numeric_limits<double>::quiet_NaN(), loss_tail = loss_head;
  double pixel_head = loss_head, pixel_tail = loss_head;
  int64_t steps = 0;       // steps done in total (a resumed run counts the earlier ones)
  bool stopped = false;    // a signal stopped the run (checkpoint saved, no encoder)
  int signal = 0;
  LamEval eval_start, eval_end;  // held-out evaluation (eval_start is at the step the run began)
};

inline constexpr const char* kLamRunCheckpoints = "checkpoints";
inline constexpr const char* kLamRunMetrics = "metrics.jsonl";
inline constexpr const char* kLamRunCurves = "curves.png";  // the loss and held-out curves (with gnuplot)
inline constexpr const char* kLamRunEncoder = "encoder.safetensors";

namespace lam_train_detail {

// A hash of the GFM's parameter names and values (common/content_hash.hpp):
// a checkpoint remembers which frozen model it was trained on, so resuming
// or loading it on another GFM is an error rather than a silent mismatch.
inline std::string gfm_fingerprint(const GeometricModel<float>& gfm) { return module_fingerprint(gfm.state_dict()); }

inline LamConfig model_config(const LamTrainOptions& o) {
  LamConfig cfg = lam_preset(o.preset);
  if (!o.config.empty()) {
    nlohmann::json j = config_json::read_file(o.config, "config");
    try {
      from_json(j, cfg);
    } catch (const std::exception& e) {
      throw std::runtime_error("config '" + o.config + "': " + e.what());
    }
  }
  cfg.validate();
  return cfg;
}

// The standardization of M* as JSON {"mean": [ch], "std": [ch]}, or null
// without one (no tokens).
inline nlohmann::json standardization_json(const Standardizer<float>& s) {
  if (!s.fitted()) return nullptr;
  return {{"mean", s.mean().to_vector()}, {"std", s.std().to_vector()}};
}

// What a checkpoint must agree with to be resumed: everything that changes
// the numbers of the run (not where it logs or how often it saves). It holds
// the M* standardization too, so a checkpoint says in which units its h_geo
// predicts (lam_geo_standardization) and a resume on other tokens fails.
inline nlohmann::json run_identity(const LamTrainOptions& o, const LamConfig& cfg, const std::string& gfm_hash,
                                   const LamClipSource& data, const Standardizer<float>& geo_standardization) {
  return {{"model", cfg},
          {"objective", objective_name(o.objective)},
          {"steps", o.steps},
          {"batch", o.batch},
          {"lr", o.lr},
          {"seed", o.seed},
          {"lambda_pixel", o.lambda_pixel},
          {"geo_hold", o.resolved_geo_hold()},
          {"geo_ramp", o.resolved_geo_ramp()},
          {"warmup", o.resolved_warmup()},
          {"min_lr_ratio", o.min_lr_ratio},
          {"weight_decay", o.weight_decay},
          {"clip_grad", o.clip_grad},
          {"strides", o.strides},
          {"holdout_fraction", o.holdout_fraction},
          {"split_seed", o.split_seed},
          {"train_clips", data.train().size()},
          {"geometry", data.has_geometry()},
          {"geo_standardization", standardization_json(geo_standardization)},
          {"gfm_hash", gfm_hash},
          {"trained", o.train}};
}

// The identity of a run on several ranks also holds how its batch is split:
// a resume on another number of ranks would draw other clips.
inline nlohmann::json run_identity_of_ranks(nlohmann::json identity, const LamTrainOptions& o) {
  if (o.ranks.size() > 1) {
    identity["world_size"] = o.ranks.size();
    identity["rank_batch"] = o.ranks.per_rank(o.batch);
  }
  return identity;
}

inline std::vector<int64_t> eval_indices(int64_t n, int64_t count, uint64_t seed) {
  if (n == 0 || count == 0) return {};
  std::vector<int64_t> p = strata::train::Sampler(n, {.batch_size = 1, .shuffle = true, .seed = seed}).permutation(0);
  p.resize(static_cast<std::size_t>(std::min(n, count)));
  return p;
}


inline strata::train::MetricRow eval_row(const LamEval& e) {
  strata::train::MetricRow row = {{"pixel_own", e.pixel_own}, {"pixel_shuffled", e.pixel_shuffled},
                                  {"pixel_copy", e.pixel_copy}, {"geo", e.geo}, {"geo_mean", e.geo_mean}};
  for (std::size_t c = 0; c < e.geo_channels.size(); ++c) {
    const std::string channel = static_cast<int64_t>(c) < kTokenChannels ? std::string(kTokenChannelNames[c]) : std::to_string(c);
    row.emplace_back("geo_" + channel, e.geo_channels[c]);
  }
  return row;
}

}  // namespace lam_train_detail

struct LamStep {
  LamLosses<float> losses;  // before the update
  double loss = 0, grad_norm = 0;
};

// One optimizer step: the losses of `batch`, backward, gradient-norm clipping
// (clip_grad > 0), AdamW. The trainer's step and the benchmark's. On one rank
// of a data-parallel job (`ranks`), the loss is the mean over the ranks,
// known to all before any backward, so every rank skips a non-finite step
// together, and backward averages the gradients.
inline LamStep lam_train_step(const LatentActionModel<float>& model, strata::optim::Optimizer<float>& optimizer,
                              const LamBatch<float>& batch, LamObjective objective, double lambda_pixel,
                              double lambda_geo, double clip_grad,
                              const strata::train::Ranks<float>& ranks = {}) {
  LamStep s;
  s.losses = model.losses(batch, objective, lambda_pixel, lambda_geo);
  s.loss = static_cast<double>(s.losses.total.item());
  s.loss = ranks.mean(s.loss);
  if (!std::isfinite(s.loss)) return s;  // the caller decides; nothing was updated
  optimizer.zero_grad();
  ranks.backward(s.losses.total);
  s.grad_norm = clip_grad > 0 ? strata::optim::clip_grad_norm_(model.parameters(), clip_grad) : 0.0;
  optimizer.step();
  return s;
}

// The per-channel statistics a run standardized M* with (training split,
// lam_data.hpp): h_geo of that checkpoint predicts (M* − mean) / std, and
// s.inverse_transform(M̂) is in the tokenizer's units. Unfitted when the run
// had no tokens. checkpoint: a training checkpoint of a run folder.
inline Standardizer<float> lam_geo_standardization(const std::string& checkpoint) {
  strata::io::CheckpointFile f(checkpoint);
  const std::string where = "lam_geo_standardization: '" + checkpoint + "': ";
  const nlohmann::json& meta = f.meta();
  if (!meta.contains("config") || !meta.at("config").is_object() ||
      !meta.at("config").contains("geo_standardization"))
    throw std::runtime_error(where + "no M* standardization in its metadata (not a latent-action checkpoint, or "
                                     "one written before targets were standardized)");
  const nlohmann::json& j = meta.at("config").at("geo_standardization");
  if (j.is_null()) return {};
  try {
    const std::vector<float> mean = j.at("mean").get<std::vector<float>>(), sd = j.at("std").get<std::vector<float>>();
    return Standardizer<float>::from_tensors(strata::from_vector<float>(mean, {static_cast<int64_t>(mean.size())}),
                                             strata::from_vector<float>(sd, {static_cast<int64_t>(sd.size())}),
                                             where + "geo_standardization");
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(where + "bad geo_standardization: " + e.what());
  }
}

// Loads the trainable parameters of a LAM checkpoint (a training checkpoint
// of a run folder) onto `gfm`, which must be the GFM the run was trained on.
inline std::shared_ptr<LatentActionModel<float>> load_lam_checkpoint(const std::string& path,
                                                                     std::shared_ptr<GeometricModel<float>> gfm) {
  if (!gfm) throw std::invalid_argument("load_lam_checkpoint: the geometric model is null");
  const std::string where = "load_lam_checkpoint: '" + path + "': ";
  strata::io::CheckpointFile f(path);  // throws strata::IoError naming what is wrong with the bytes
  const nlohmann::json& meta = f.meta();
  if (!meta.contains("config") || !meta.at("config").is_object() || !meta.at("config").contains("model"))
    throw std::runtime_error(where + "not a latent-action checkpoint (no model config in its metadata)");
  const nlohmann::json& run = meta.at("config");
  LamConfig cfg;
  try {
    from_json(run.at("model"), cfg);
  } catch (const std::exception& e) {
    throw std::runtime_error(where + "bad model config: " + e.what());
  }
  const std::string hash = lam_train_detail::gfm_fingerprint(*gfm);
  if (!run.contains("gfm_hash") || run.at("gfm_hash") != hash)
    throw std::runtime_error(where + "trained on another geometric model (fingerprint " +
                             (run.contains("gfm_hash") ? run.at("gfm_hash").dump() : std::string("none")) +
                             ", the one given is \"" + hash + "\")");
  strata::Generator gen(0);  // every value is overwritten
  auto model = std::make_shared<LatentActionModel<float>>(cfg, std::move(gfm), gen);
  try {
    model->load_state_dict(f.section<float>("model."));
  } catch (const std::exception& e) {
    throw std::runtime_error(where + e.what());
  }
  model->eval();
  return model;
}

inline LamTrainResult train_lam(const LamTrainOptions& o) {
  namespace fs = std::filesystem;
  using namespace lam_train_detail;
  constexpr const char* kWho = "geolam_lam train";
  o.validate();
  if (o.threads > 0) strata::set_num_threads(o.threads);

  // ---- inputs, all read and checked before anything is written
  const LamConfig cfg = model_config(o);
  std::shared_ptr<GeometricModel<float>> gfm = load_geometric_model(o.gfm);
  const std::string gfm_hash = gfm_fingerprint(*gfm);
  LamClipSource data({.data = o.data,
                      .tokens = o.tokens,
                      .image_size = gfm->config().image_size,
                      .strides = o.strides,
                      .holdout_fraction = o.holdout_fraction,
                      .split_seed = o.split_seed});
  if (data.has_geometry() && data.regions() != cfg.regions())
    throw std::runtime_error("tokens '" + o.tokens + "' have " + std::to_string(data.regions()) +
                             " regions per clip, the model predicts " + std::to_string(cfg.regions_h) + "x" +
                             std::to_string(cfg.regions_w) + " (set regions_h/regions_w in --config)");
  if (static_cast<int64_t>(data.train().size()) < o.ranks.global(o.batch))
    throw std::runtime_error("dataset '" + o.data + "' has " + std::to_string(data.train().size()) +
                             " training clips, fewer than one batch of " + std::to_string(o.ranks.global(o.batch)));
  const bool geometry_on = o.objective == LamObjective::full && data.has_geometry();
  // M* standardized per channel with training-split statistics (lam_data.hpp), in every batch.
  const Standardizer<float> geo_std = data.has_geometry() ? data.token_standardizer() : Standardizer<float>{};
  auto make_batch = [&data, &geo_std](const std::vector<LamClip>& clips, const std::vector<int64_t>& idx) {
    LamBatch<float> b = data.batch(clips, idx);
    standardize_tokens(b, geo_std);
    return b;
  };
  const nlohmann::json identity = run_identity_of_ranks(run_identity(o, cfg, gfm_hash, data, geo_std), o);
  const strata::train::RunRank rank = o.ranks.rank();
  std::ostream& say = rank.is_main() ? std::cerr : strata::train::nowhere();
  if (fs::exists(o.out) && !fs::is_directory(o.out))
    throw std::runtime_error("--out '" + o.out + "' exists and is not a folder");

  // ---- model, optimizer, schedule
  strata::Generator init(o.seed);
  LatentActionModel<float> model(cfg, gfm, init);
  o.ranks.replicate(model);  // rank 0's initialization on every rank
  strata::optim::AdamW<float> optimizer(
      strata::optim::param_groups_no_decay(model.trainable_named_parameters(), o.weight_decay), {.lr = o.lr});
  strata::optim::LRScheduler<float> scheduler(
      optimizer, strata::optim::CosineWarmup(o.resolved_warmup(), std::max<int64_t>(o.steps, 1 + o.resolved_warmup()),
                                             o.min_lr_ratio));
  strata::train::Sampler sampler(static_cast<int64_t>(data.train().size()),
                                 {.batch_size = o.ranks.per_rank(o.batch), .shuffle = true, .drop_last = true, .seed = o.seed,
                                  .rank = rank.rank, .world_size = rank.size});

  // ---- run folder and the loop (strata::train::TrainLoop: resume, stop, checkpoints, metrics, progress)
  fs::create_directories(o.out);  // only now, after every input was read
  LamTrainResult result;
  result.metrics = (fs::path(o.out) / kLamRunMetrics).string();
  strata::train::Resumable<float> state{.model = &model, .optimizer = &optimizer, .scheduler = &scheduler};
  strata::train::LoopOptions loop_options{.name = kWho,
                                        .label = "lam",
                                        .steps = o.train ? o.steps : 0,
                                        .checkpoint_dir = (fs::path(o.out) / kLamRunCheckpoints).string(),
                                        .keep_checkpoints = o.keep_checkpoints,
                                        .checkpoint_every = o.checkpoint_every,
                                        .resume = o.resume,
                                        .eval_every = o.eval_every,
                                        .metrics = result.metrics,
                                        .curves = (fs::path(o.out) / kLamRunCurves).string(),
                                        .curve_keys = {"loss", "pixel_own", "pixel_shuffled", "pixel_copy", "geo",
                                                       "geo_mean"},
                                        .progress = o.progress,
                                        .log_every = o.log_every,
                                        .on_step = o.on_step,
                                        .precision = o.precision};
  strata::train::use_ranks(loop_options, o.ranks.parallel);
  strata::train::TrainLoop<float> loop(loop_options, state, identity);
  strata::train::Prefetcher<LamBatch<float>> loader(
      sampler, [&](const std::vector<int64_t>& idx) { return make_batch(data.train(), idx); }, o.prefetch);
  strata::train::bind_loader(loop, loader);
  loop.resume();

  const LamDataSummary& s = data.summary();
  say << kWho << ": " << s.human_episodes << " human + " << s.video_episodes << " video episodes ("
            << s.robot_episodes << " robot episodes not used), " << s.train_episodes << " train / "
            << s.held_out_episodes << " held out; " << data.train().size() << " training clips, "
            << data.held_out().size() << " held out; geometry "
            << (geometry_on ? "on (λ_geo hold " + std::to_string(o.resolved_geo_hold()) + ", ramp " +
                                  std::to_string(o.resolved_geo_ramp()) + ")"
                            : std::string(data.has_geometry() ? "off (objective " + objective_name(o.objective) + ")"
                                                              : "off (no tokens)"))
            << "\n";
  say << kWho << ": preset " << o.preset << ", objective " << objective_name(o.objective) << ", "
            << model.num_parameters() << " trainable parameters, " << o.steps << " steps of " << o.ranks.global(o.batch)
            << " clips, lr " << o.lr << ", " << strata::precision_name(o.precision) << ", "
            << strata::get_num_threads() << " threads"
            << (rank.size > 1 ? " per rank, " + std::to_string(rank.size) + " ranks of " +
                                    std::to_string(o.ranks.per_rank(o.batch)) + " clips each"
                              : std::string())
            << "\n";

  // ---- the held-out batch and the step
  const std::vector<int64_t> eval_idx = eval_indices(static_cast<int64_t>(data.held_out().size()), o.eval_clips,
                                                     o.split_seed);
  std::optional<LamBatch<float>> eval_batch;
  if (!eval_idx.empty()) eval_batch = make_batch(data.held_out(), eval_idx);
  std::vector<LamEval> evals;  // at the start, every eval_every steps, at the end
  auto evaluate = [&](int64_t) {
    evals.push_back(eval_batch ? evaluate_lam(model, *eval_batch) : LamEval{});
    return eval_batch ? eval_row(evals.back()) : strata::train::MetricRow{};
  };
  std::vector<double> pixel_curve;  // the L_pixel term per step
  auto step_fn = [&](int64_t step) {
    LamBatch<float> batch = loader.next();
    const double lr = optimizer.param_groups()[0].lr;
    const double lg = geometry_on ? lambda_geo(step, o.resolved_geo_hold(), o.resolved_geo_ramp()) : 0.0;
    const LamStep st = lam_train_step(model, optimizer, batch, o.objective, o.lambda_pixel, lg, o.clip_grad, o.ranks);
    strata::train::StepOutput out{.loss = st.loss};
    if (!std::isfinite(st.loss)) return out;  // the loop stops the run, naming the step
    scheduler.step();
    const LamLosses<float>& l = st.losses;
    if (std::isfinite(l.pixel)) pixel_curve.push_back(l.pixel);
    result.last_pixel = l.pixel;
    result.last_geo = l.geo;
    result.last_feature = l.feature;
    out.metrics = {{"pixel", l.pixel}, {"geo", l.geo}, {"feature", l.feature},
                   {"lambda_pixel", is_feature_objective(o.objective) ? 0.0 : o.lambda_pixel},
                   {"lambda_geo", lg}, {"lr", lr}, {"grad_norm", st.grad_norm}};
    const std::pair<const char*, double> terms[] = {{"pixel", l.pixel}, {"geo", l.geo}, {"feature", l.feature}};
    for (const auto& [k, v] : terms)
      if (std::isfinite(v)) out.shown.emplace_back(k, v);
    return out;
  };

  // ---- train
  const strata::train::LoopResult run = loop.run(step_fn, evaluate);
  take_loop_result(result, run, evals);
  if (run.stopped) return result;  // a checkpoint, no export
  result.pixel_head = strata::train::head_mean(pixel_curve, 10);
  result.pixel_tail = strata::train::tail_mean(pixel_curve, 10);
  const int64_t step = run.steps, first = run.first_step;

  // ---- export
  result.encoder = (fs::path(o.out) / kLamRunEncoder).string();
  if (rank.is_main())
    save_latent_action_encoder(result.encoder, model,
                               {{"generator", kWho},
                                {"preset", o.preset},
                                {"objective", objective_name(o.objective)},
                                {"steps", std::to_string(step)},
                                {"seed", std::to_string(o.seed)},
                                {"trained", o.train ? "true" : "false"},
                                {"precision", std::string(strata::precision_name(o.precision))},
                                {"data", o.data},
                                {"gfm", o.gfm},
                                {"gfm_hash", gfm_hash}});
  o.ranks.barrier();  // the encoder is in place before any rank returns it
  const int64_t ran = step - first;
  if (ran > 0)
    say << kWho << ": " << ran << " steps in " << result.seconds << " s ("
        << static_cast<double>(ran * o.ranks.global(o.batch)) / std::max(result.seconds, 1e-9) << " clips/s); train loss "
              << result.loss_head << " (first 10 steps) -> " << result.loss_tail << " (last 10), L_pixel "
              << result.pixel_head << " -> " << result.pixel_tail << "\n";
  if (eval_batch)
    say << kWho << ": held-out L_pixel with the clip's own Z " << result.eval_start.pixel_own << " -> "
              << result.eval_end.pixel_own << ", with a shuffled clip's Z " << result.eval_start.pixel_shuffled
              << " -> " << result.eval_end.pixel_shuffled << " (copying I^t: " << result.eval_end.pixel_copy << ")\n";
  if (const std::string cost = o.ranks.summary(); !cost.empty()) say << kWho << ": " << cost << "\n";
  say << kWho << ": checkpoint '" << result.checkpoint << "', encoder '" << result.encoder << "'\n";
  return result;
}

}  // namespace geolam
