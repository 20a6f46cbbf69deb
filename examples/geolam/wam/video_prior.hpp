#pragma once
// The video prior (the paper's "Video DiT" initialization): a stand-in for the paper's
// Wan2.2-5B initialization of the video branch ("we initialize the video
// branch from Wan2.2-5B"). One video-only flow-matching stage trains a
// VideoDiT on action-free clips with the clean anchor, and is saved once;
// every row of the comparison initializes its Video DiT from the same file.
//
//   clips    every anchor of every split.prior episode (human clips, videos
//            and the training demos' frames; never a held-out demo), the
//            futures as the WAM's clips (wam_clips.hpp, clamped); ℓ is the
//            robot episode's task, 0 for action-free video
//   loss     L_vid alone, video flow matching: V_{+,s} = (1 − s)·V_+ + s·ε_v,
//            target u_vid = ε_v − V_+, V_0 clean at the fixed clean time
//   scale    the video statistics of split.prior (wam_data.hpp), the same
//            for the prior and every WAM row, saved with the prior
//   update   ScheduledAdamW on every parameter except the task embedder
//
// Why the task embedder is left out: there is no task in action-free video.
// Fast-WAM's Wan prior is text-conditioned; ours is unconditioned, so ℓ is
// left at its initialization (the DiT class-embedding N(0, 0.02²)) for the
// WAM stage to learn, instead of learning here from which demos a frame
// happens to come from.
//
// File: one safetensors file, F32 tensors
//   video_dit.<name>   the VideoDiT's state dict (as WorldActionModel names it)
//   stats.video.mean, stats.video.std   [Cv]
// metadata
//   format "geolam-video-prior", format_version "1",
//   wam_config           the WamConfig as JSON (its video fields must match the loader's)
//   video_prior_options  the VideoPriorOptions as JSON (split, spec, seeds)
//   ev_hash, cache_hash  of the E_v and the feature cache it was trained on
//   loss_head, loss_tail, steps
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <numeric>
#include <stdexcept>
#include <string>
#include <strata/io.hpp>
#include <utility>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "geolam/common/module_file.hpp"
#include "geolam/common/scheduled_adamw.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/video_dit.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_loss.hpp"
#include "geolam/world/config_json.hpp"
#include "geolam/world/robot_scene.hpp"

namespace geolam {

inline constexpr const char* kVideoPriorFormat = "geolam-video-prior";
inline constexpr const char* kVideoPriorFormatVersion = "1";
inline constexpr const char* kVideoPriorConfigKey = "wam_config";
inline constexpr const char* kVideoPriorOptionsKey = "video_prior_options";

struct VideoPriorOptions {
  int64_t steps = 200, batch = 16;
  double lr = 1e-3, min_lr_ratio = 0.1;  // the cosine ends at lr · min_lr_ratio
  int64_t warmup = 20;                   // capped at steps - 1
  double weight_decay = 0.05, clip_grad = 1.0;  // clip_grad: max global gradient norm; 0 = no clipping
  uint64_t seed = 0;                     // initialization, clip order and noise
  double holdout_fraction = 0.1;         // the WAM's split (wam_split): its held-out demos stay unseen
  uint64_t split_seed = 0;
  WamClipSpec spec;                      // the future offsets (k, H and execute are not used here)

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("VideoPriorOptions: " + what);
    };
    need(steps >= 1, "steps must be at least 1, got " + std::to_string(steps));
    need(batch >= 1, "batch must be at least 1, got " + std::to_string(batch));
    need(lr > 0, "lr must be positive");
    need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio must be in [0, 1]");
    need(warmup >= 0, "warmup must be non-negative");
    need(weight_decay >= 0, "weight_decay must be non-negative");
    need(clip_grad >= 0, "clip_grad must be non-negative");
    need(holdout_fraction >= 0 && holdout_fraction < 1, "holdout_fraction must be in [0, 1)");
    spec.validate();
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
    v("seed", o.seed);
    v("holdout_fraction", o.holdout_fraction);
    v("split_seed", o.split_seed);
    v("spec", o.spec);
  }
};

inline void to_json(nlohmann::json& j, const VideoPriorOptions& o) { j = config_json::write_fields(o); }
// Overlays the keys present in j (unknown keys, wrong types and invalid results are errors).
inline void from_json(const nlohmann::json& j, VideoPriorOptions& o) {
  config_json::read_fields(j, o, "VideoPriorOptions");
  o.validate();
}

// The prior's step count for a WamConfig preset (wam_preset): tiny keeps the
// default (200 steps), small runs five times as long (its Video DiT is about
// ten times larger). Both are estimates sized to the run lengths of the
// presets, not tuned.
inline int64_t video_prior_preset_steps(const std::string& preset) {
  if (preset == "tiny") return VideoPriorOptions{}.steps;
  if (preset == "small") return 1000;
  throw std::invalid_argument("video_prior_preset_steps: unknown preset '" + preset + "'; expected tiny or small");
}

struct VideoPriorResult {
  std::string path;
  int64_t steps;
  double loss_head, loss_tail;  // mean L_vid of the first / last video_prior_window(steps) steps
  double seconds;
};

// Steps averaged for loss_head and loss_tail: a tenth of the run, 1 to 20.
inline int64_t video_prior_window(int64_t steps) { return std::clamp<int64_t>(steps / 10, 1, 20); }

// One batch of the prior: the Video DiT's inputs at the drawn s and the target.
struct VideoPriorBatch {
  strata::Tensor<float> v0;        // [B, Nv, Cv]    standardized V_0 (clean)
  strata::Tensor<float> v_plus_s;  // [B, T, Nv, Cv] (1 − s)·V_+ + s·ε_v
  strata::Tensor<float> s;         // [B]
  strata::Tensor<int64_t> task;    // [B]
  strata::Tensor<float> u_vid;     // [B, T, Nv, Cv] ε_v − V_+
};

// The prior's clips and statistics, and its batches as a pure function of
// (options, step): the clip order of a Sampler seeded from options.seed, the
// noise of mix_seed(options.seed, step).
class VideoPriorData {
 public:
  VideoPriorData(const FeatureCache& cache, const WamConfig& model, const VideoPriorOptions& options);

  const WamSplit& split() const { return split_; }
  const std::vector<WamClipIndex>& clips() const { return clips_; }
  const Standardizer<float>& video() const { return video_; }

  // The clip indices of step `step` (epochs of a shuffled order, full batches).
  std::vector<int64_t> indices(int64_t step) const;
  // clips()[idx[i]] for each i, noised with the draw of (seed, step).
  VideoPriorBatch batch(const std::vector<int64_t>& idx, uint64_t seed, int64_t step) const;
  VideoPriorBatch batch(int64_t step) const { return batch(indices(step), options_.seed, step); }

 private:
  const FeatureCache* cache_;
  VideoPriorOptions options_;
  WamSplit split_;
  std::vector<WamClipIndex> clips_;
  Standardizer<float> video_;
  strata::train::Sampler order_;
};

// L_vid = E‖û_vid − u_vid‖² on one prior batch (differentiable).
strata::Tensor<float> video_prior_loss(const VideoDiT<float>& video, const VideoPriorBatch& batch);

// The prior's freshly initialized Video DiT for `seed` (what training starts from).
std::shared_ptr<VideoDiT<float>> video_prior_init(const WamConfig& cfg, uint64_t seed);

// Trains the prior on the one training loop (strata::train::TrainLoop; `loop`
// sets its name, progress bar, metrics and, with a checkpoint folder, resume;
// the steps come from options) and saves it at out_path. On several ranks
// (`ranks`) the batch stays options.batch clips a step, split over the ranks
// (it must divide): a step's clips are a function of the step.
VideoPriorResult train_video_prior(const FeatureCache& cache, const WamConfig& cfg, const VideoPriorOptions& options,
                                   const std::string& out_path,
                                   const std::function<void(int64_t step, double loss)>& progress = {},
                                   strata::train::LoopOptions loop = {.name = "video prior", .progress = false},
                                   const strata::train::Ranks<float>& ranks = {});

// Writes a prior file atomically; `extra` adds metadata, the keys above win.
void save_video_prior(const std::string& path, const VideoDiT<float>& video, const Standardizer<float>& video_stats,
                      const std::string& ev_hash, const std::string& cache_hash, const VideoPriorOptions& options,
                      strata::io::Metadata extra = {});

// Everything a prior file holds besides the weights.
struct VideoPriorFile {
  WamConfig config;              // the prior's architecture
  VideoPriorOptions options;     // how it was trained (split, spec)
  Standardizer<float> video;     // the video statistics it was trained with
  strata::io::Metadata metadata;
};

// loads the prior's weights into `video` (checks: format "geolam-video-prior", its WamConfig's video
// fields equal cfg's, its ev_hash equals cache.info().ev_hash); returns the file's metadata
strata::io::Metadata load_video_prior(const std::string& path, VideoDiT<float>& video, const FeatureCache& cache);
// The same, returning the statistics and options too (a WAM run can check
// they are its own).
VideoPriorFile load_video_prior_file(const std::string& path, VideoDiT<float>& video, const FeatureCache& cache);

// ---------------------------------------------------------------- inline definitions

namespace video_prior_detail {

// Generator streams of options.seed (steps use mix_seed(seed, step) for the
// noise, far below these).
inline constexpr uint64_t kInitStream = 0x5650'494eull;   // "VPIN"
inline constexpr uint64_t kOrderStream = 0x5650'4f52ull;  // "VPOR"

// The WamConfig fields the Video DiT is built from.
inline const std::vector<std::string>& video_fields() {
  static const std::vector<std::string> f{"video_channels", "grid_h",    "grid_w",   "future_frames",
                                          "video_width",    "video_depth", "video_heads", "video_head_dim",
                                          "mlp_ratio",      "freq_dim",  "qk_norm",  "num_tasks"};
  return f;
}

inline strata::train::Sampler order(int64_t clips, const VideoPriorOptions& o) {
  const int64_t b = std::max<int64_t>(1, std::min(o.batch, clips));
  return strata::train::Sampler(clips, {.batch_size = b, .shuffle = true, .drop_last = true,
                                        .seed = mix_seed(o.seed, kOrderStream)});
}

}  // namespace video_prior_detail

inline VideoPriorData::VideoPriorData(const FeatureCache& cache, const WamConfig& model,
                                      const VideoPriorOptions& options)
    : cache_(&cache), options_(options), order_(0, {}) {
  options_.validate();
  model.validate();
  check_video_fit(cache, model, options_.spec, "video prior");
  split_ = wam_split(cache, options_.holdout_fraction, options_.split_seed);
  clips_ = wam_cache_clips(cache, split_.prior, options_.spec);
  if (clips_.empty())
    throw std::runtime_error("video prior: the feature cache has no frames to train on (" +
                             std::to_string(split_.prior.size()) + " action-free or training episodes)");
  video_ = fit_video_standardizer(cache, split_.prior);
  order_ = video_prior_detail::order(static_cast<int64_t>(clips_.size()), options_);
}

inline std::vector<int64_t> VideoPriorData::indices(int64_t step) const {
  if (step < 0) throw std::invalid_argument("VideoPriorData::indices: step must be >= 0");
  const int64_t per_epoch = order_.batches_per_epoch();
  return order_.batch(step / per_epoch, step % per_epoch);
}

inline VideoPriorBatch VideoPriorData::batch(const std::vector<int64_t>& idx, uint64_t seed, int64_t step) const {
  const WamVideoClips v = gather_wam_video(*cache_, clips_, idx, video_);
  strata::Generator gen(mix_seed(seed, static_cast<uint64_t>(step)));
  VideoPriorBatch b;
  b.s = strata::rand<float>(strata::Shape{v.v0.size(0)}, gen);  // s ~ U[0, 1]
  const strata::Tensor<float> eps = strata::randn<float>(v.v_plus.shape(), gen);
  b.v0 = v.v0;
  b.v_plus_s = flow_interpolate(v.v_plus, eps, b.s);
  b.u_vid = flow_target(v.v_plus, eps);
  b.task = v.task;
  return b;
}

inline strata::Tensor<float> video_prior_loss(const VideoDiT<float>& video, const VideoPriorBatch& b) {
  return masked_mse(video.forward(b.v0, b.v_plus_s, b.s, b.task).u_vid, b.u_vid);
}

inline std::shared_ptr<VideoDiT<float>> video_prior_init(const WamConfig& cfg, uint64_t seed) {
  strata::Generator gen(mix_seed(seed, video_prior_detail::kInitStream));
  return std::make_shared<VideoDiT<float>>(cfg, gen);
}

inline void save_video_prior(const std::string& path, const VideoDiT<float>& video,
                             const Standardizer<float>& video_stats, const std::string& ev_hash,
                             const std::string& cache_hash, const VideoPriorOptions& options,
                             strata::io::Metadata extra) {
  if (!video_stats.fitted() || video_stats.mean().shape() != strata::Shape{video.config().video_channels})
    throw std::invalid_argument("save_video_prior: the video statistics must be fitted per channel, [" +
                                std::to_string(video.config().video_channels) + "]");
  module_file::NamedTensors tensors;
  for (const auto& [name, t] : video.state_dict()) tensors.emplace_back("video_dit." + name, t);
  for (const auto& [name, t] : video_stats.named_tensors()) tensors.emplace_back("stats.video." + name, t);
  module_file::save(path, tensors, std::move(extra),
                    {{"format", kVideoPriorFormat},
                     {"format_version", kVideoPriorFormatVersion},
                     {kVideoPriorConfigKey, nlohmann::json(video.config()).dump()},
                     {kVideoPriorOptionsKey, nlohmann::json(options).dump()},
                     {"ev_hash", ev_hash},
                     {"cache_hash", cache_hash}});
}

inline VideoPriorResult train_video_prior(const FeatureCache& cache, const WamConfig& cfg,
                                          const VideoPriorOptions& o, const std::string& out_path,
                                          const std::function<void(int64_t step, double loss)>& progress,
                                          strata::train::LoopOptions loop, const strata::train::Ranks<float>& ranks) {
  const auto start = std::chrono::steady_clock::now();
  const VideoPriorData data(cache, cfg, o);  // validates o, cfg and their fit to the cache
  const strata::train::RunRank rank = ranks.rank();
  const int64_t global = static_cast<int64_t>(data.indices(0).size());
  if (global % rank.size != 0)
    throw std::runtime_error("video prior: a batch of " + std::to_string(global) + " clips does not split over " +
                             std::to_string(rank.size) + " ranks");
  const int64_t share = global / rank.size;
  // Each rank draws its own noise; rank 0 the single process's.
  const uint64_t noise_seed = o.seed ^ (0x9E3779B97F4A7C15ull * static_cast<uint64_t>(rank.rank));
  std::shared_ptr<VideoDiT<float>> video = video_prior_init(cfg, o.seed);
  // Unconditioned prior: ℓ takes no update here (see the top of this file).
  video->task_embedder->freeze();
  ranks.replicate(*video);  // after the freeze: the frozen embedder is in no bucket
  strata::nn::NamedTensors<float> params;
  for (const auto& [name, p] : video->named_parameters())
    if (name.rfind("task_embedder.", 0) != 0) params.emplace_back(name, p);
  ScheduledAdamW train(params, {.lr = o.lr,
                                .min_lr_ratio = o.min_lr_ratio,
                                .warmup = o.warmup,
                                .steps = o.steps,
                                .weight_decay = o.weight_decay,
                                .clip_grad = o.clip_grad});
  strata::train::Resumable<float> state{
      .model = video.get(), .optimizer = &train.optimizer(), .scheduler = &train.scheduler()};
  loop.steps = o.steps;
  strata::train::use_ranks(loop, ranks.parallel);
  nlohmann::json identity = {{"model", cfg}, {"options", o}, {"cache_hash", cache.hash()}};
  if (rank.size > 1) identity["world_size"] = rank.size;
  strata::train::TrainLoop<float> runner(std::move(loop), state, identity);
  video->train();
  const strata::train::LoopResult run = runner.run([&](int64_t step) {  // the batch is a function of the step
    const std::vector<int64_t> all = data.indices(step);
    const std::vector<int64_t> mine(all.begin() + rank.rank * share, all.begin() + (rank.rank + 1) * share);
    const strata::Tensor<float> loss = video_prior_loss(*video, data.batch(mine, noise_seed, step));
    const double l = ranks.mean(static_cast<double>(loss.item()));
    train.step(loss, ranks);
    if (progress) progress(step, l);
    return strata::train::StepOutput{.loss = l};
  });
  video->eval();
  video->task_embedder->unfreeze();
  if (run.stopped)
    throw std::runtime_error("video prior: stopped by signal " + std::to_string(run.signal) + " at step " +
                             std::to_string(run.steps) + "; nothing saved at '" + out_path + "'");
  const auto w = static_cast<std::size_t>(video_prior_window(o.steps));
  VideoPriorResult r;
  r.path = out_path;
  r.steps = o.steps;
  r.loss_head = strata::train::head_mean(run.losses, w);
  r.loss_tail = strata::train::tail_mean(run.losses, w);
  if (rank.is_main())
    save_video_prior(out_path, *video, data.video(), cache.info().ev_hash, cache.hash(), o,
                     {{"loss_head", std::to_string(r.loss_head)},
                      {"loss_tail", std::to_string(r.loss_tail)},
                      {"steps", std::to_string(o.steps)}});
  ranks.barrier();  // the prior is in place before any rank returns
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

inline VideoPriorFile load_video_prior_file(const std::string& path, VideoDiT<float>& video,
                                            const FeatureCache& cache) {
  const std::string where = "load_video_prior: '" + path + "': ";
  const std::string kind = "a video prior file";
  strata::io::SafetensorsFile file(path);  // throws strata::IoError for bytes that are not safetensors
  module_file::check_format(file, kVideoPriorFormat, kVideoPriorFormatVersion, where, kind, "train_video_prior");
  VideoPriorFile out;
  out.config = module_file::parse_config<WamConfig>(module_file::required(file, kVideoPriorConfigKey, where, kind),
                                                    kVideoPriorConfigKey, where);
  out.options = module_file::parse_config<VideoPriorOptions>(
      module_file::required(file, kVideoPriorOptionsKey, where, kind), kVideoPriorOptionsKey, where);
  // The architecture: every WamConfig field the Video DiT is built from.
  const nlohmann::json have = out.config, want = video.config();
  std::string diff;
  for (const std::string& f : video_prior_detail::video_fields())
    if (have.at(f) != want.at(f))
      diff += (diff.empty() ? "" : ", ") + f + " " + have.at(f).dump() + " (the model: " + want.at(f).dump() + ")";
  if (!diff.empty())
    throw std::runtime_error(where + "the prior's Video DiT differs from the model's: " + diff +
                             "; train a prior with this WamConfig (geolam_wam prior) or use the prior's config");
  // The features it was trained on: the same E_v, or its tokens mean something else.
  const std::string& ev = module_file::required(file, "ev_hash", where, kind);
  if (ev != cache.info().ev_hash)
    throw std::runtime_error(where + "the prior was trained on the tokens of E_v " + module_file::printable(ev) +
                             ", the feature cache's E_v is " + module_file::printable(cache.info().ev_hash) +
                             "; train the prior on this cache");
  module_file::required(file, "cache_hash", where, kind);
  // The tensors, strictly: the model's state dict and the video statistics.
  const int64_t cv = video.config().video_channels;
  module_file::NamedTensors expected;
  for (const auto& [name, t] : video.state_dict()) expected.emplace_back("video_dit." + name, t);
  expected.emplace_back("stats.video.mean", strata::zeros<float>({cv}));
  expected.emplace_back("stats.video.std", strata::zeros<float>({cv}));
  module_file::TensorRules rules;
  rules.unexpected_hint = "not a tensor of a video prior";
  const module_file::NamedTensors read = module_file::read_tensors(file, expected, where, rules);
  strata::nn::StateDict<float> weights;
  std::map<std::string, strata::Tensor<float>> stats;
  for (const auto& [name, t] : read) {
    if (name.rfind("video_dit.", 0) == 0)
      weights.emplace_back(name.substr(10), t);
    else
      stats.emplace(name.substr(12), t);  // "stats.video." + mean/std
  }
  try {
    out.video = Standardizer<float>::from_tensors(stats.at("mean"), stats.at("std"), where + "stats.video");
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(e.what());
  }
  video.load_state_dict(weights);
  out.metadata = file.metadata();
  return out;
}

inline strata::io::Metadata load_video_prior(const std::string& path, VideoDiT<float>& video,
                                             const FeatureCache& cache) {
  return load_video_prior_file(path, video, cache).metadata;
}

}  // namespace geolam
