#pragma once
// The options of one latent-action training run (lam_trainer.hpp), their
// presets and checks.
//
// Schedules, scaled from the paper's 200k-step run (AdamW, lr 1e-4, batch
// 2048; L_pixel alone for 10k steps, then λ_geo ramped 0 -> 1 over 1k):
//   λ_geo hold = 5% of the steps, ramp = 0.5% (at least 1 step), unless given;
//   learning rate: linear warmup over 5% of the steps, then a half cosine to
//   10% of the peak (the paper gives no schedule; this is the GFM pretrainer's).
//
// Learning rates. The paper's 1e-4 is for batch 2048 over 200k steps; the
// tiny preset runs a few hundred steps of 16 clips. Measured on 16 human clips
// at 32x32 (600 steps, batch 16, pixel objective; held-out L_pixel with the
// clip's own Z vs a shuffled clip's Z): lr 1e-4 -> 0.01050 vs 0.01068 and a
// training loss falling 0.0189 -> 0.0164; 1e-3 -> 0.01060 vs 0.01096;
// 2e-3 -> 0.01030 vs 0.01076 (loss 0.0189 -> 0.0143); 5e-3 -> 0.01077 vs
// 0.01112; 1e-2 collapses (Z unused, 0.01094 for both). Hence 2e-3 for tiny,
// with clipping at norm 1; small (batch 32) uses 1e-3.
//
// Balancing L_pixel and L_geo (Eq. training_objective; the paper gives no
// λ_pixel). M* is standardized per channel with training-split statistics
// (lam_data.hpp), as LARYBench and most regression heads standardize their
// targets, so L_geo is O(1) per element (the mean predictor scores 1). L_pixel
// is an MSE of images in [0, 1] and stays ~0.015. λ_pixel then follows the
// usual multi-task practice of weighting the terms so their gradients on the
// shared layers are of one size (the premise of GradNorm, Chen et al. 2018;
// fixed here from one measurement rather than adapted online). Measured at
// tiny (demo data, seeds 0 and 1), gradient norms at the shared encoder
// (E_s, IDM, compression) once λ_geo = 1: |∇L_geo| / |∇L_pixel| had a median
// of 40 (26 to 59 over six runs; 2 with raw M*, whose L_geo sat at its floor of
// ~0.02). λ_pixel = 40 makes the ratio 0.7–1.2 (median per run). It also
// cuts to ~46x (from ~2000x) the burst at the switch-on, when the untrained
// h_geo's error reaches the IDM. Held-out L_pixel with the clip's own Z,
// full objective, seeds 0/1: 0.01101/0.01286 raw with λ_pixel = 1,
// 0.01124/0.01169 standardized with λ_pixel = 1, 0.01084/0.01111 standardized
// with λ_pixel = 40. The pixel-only objective gave 0.01169/0.01107. Under AdamW
// the weights act only through this ratio (and through clipping).
#include <algorithm>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/train/parallel.hpp>

#include "../data/endpoints.hpp"
#include "lam_objective.hpp"

namespace geolam {

// λ_pixel of L(n) = λ_pixel·L_pixel + λ_geo(n)·L_geo by default (the balance note above; λ_geo ramps 0 -> 1).
inline constexpr double kDefaultLambdaPixel = 40.0;

struct LamTrainOptions {
  std::string data;    // dataset folder (geolam_data generate / from-videos)
  std::string tokens;  // token folder (geolam_tokenizer); empty: no teacher, L_geo off
  std::string gfm;     // pretrained GFM weights (geolam_pretrain_gfm); loaded frozen
  std::string out;     // run folder: checkpoints/, metrics.jsonl, encoder.safetensors
  std::string preset = "tiny";  // LamConfig preset (lam_config.hpp)
  std::string config;           // optional JSON file overlaying LamConfig keys on the preset
  LamObjective objective = LamObjective::full;

  int64_t steps = 300, batch = 16;
  double lr = 2e-3;
  uint64_t seed = 0;               // initialization and batch order
  double lambda_pixel = kDefaultLambdaPixel;
  int64_t geo_hold = -1, geo_ramp = -1;  // λ_geo schedule; -1: scaled from the paper (see above)
  int64_t warmup = -1;                   // lr warmup steps; -1: 5% of the steps
  double min_lr_ratio = 0.1;
  double weight_decay = 0.01;  // AdamW's default; none on biases and norms
  double clip_grad = 1.0;      // max global gradient norm; 0: off

  // data
  std::vector<int64_t> strides = paper_strides();  // endpoint strides without tokens
  double holdout_fraction = 0.2;                   // episodes held out for evaluation
  uint64_t split_seed = 0;                         // the held-out split (the same for every training seed)
  int64_t eval_clips = 32;                         // held-out clips evaluated
  int64_t prefetch = 2;                            // batches made ahead on a background thread

  // run
  int64_t checkpoint_every = 0;  // 0: only at the end and on SIGINT/SIGTERM
  int keep_checkpoints = 2;
  std::string resume = "none";   // "none", "auto" (newest in the run folder) or a checkpoint path
  int64_t eval_every = 0;        // 0: at the start and the end only
  int64_t log_every = 25;        // progress lines when stderr is not a terminal
  int threads = 0;               // 0: the default (physical cores)
  bool progress = true;
  bool train = true;  // false: save the random initialization (the ablation's "random IDM" row)
  // Called after every optimizer step with the number of steps done (tests, the ablation runner).
  std::function<void(int64_t)> on_step;
  // Alone, or one rank of a data-parallel job (strata/train/parallel.hpp):
  // each rank draws `batch` clips a step, or batch / ranks with
  // ranks.fixed_global_batch.
  strata::train::Ranks<float> ranks;
  // The model's matrix products (strata/ops/autocast.hpp); the optimizer and its state stay fp32.
  strata::Precision precision = strata::Precision::fp32;

  int64_t resolved_geo_hold() const { return geo_hold >= 0 ? geo_hold : steps / 20; }
  int64_t resolved_geo_ramp() const { return geo_ramp >= 0 ? geo_ramp : std::max<int64_t>(1, steps / 200); }
  int64_t resolved_warmup() const {
    const int64_t w = warmup >= 0 ? warmup : steps / 20;
    return std::min(w, steps - 1);  // a short run still decays
  }

  // Throws std::invalid_argument naming the first option out of range.
  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("LamTrainOptions: " + what);
    };
    need(!data.empty(), "data (a dataset folder) is required");
    need(!gfm.empty(), "gfm (a pretrained geometric model file) is required");
    need(!out.empty(), "out (the run folder) is required");
    need(steps >= 1, "steps must be at least 1, got " + std::to_string(steps));
    need(batch >= 1, "batch must be at least 1, got " + std::to_string(batch));
    ranks.check(batch);
    need(lr > 0 && lr < 1, "lr must be in (0, 1), got " + std::to_string(lr));
    need(lambda_pixel >= 0, "lambda_pixel must be non-negative");
    need(geo_hold >= -1 && geo_ramp >= -1, "geo_hold and geo_ramp must be >= 0 (or -1 for the scaled default)");
    need(warmup >= -1, "warmup must be >= 0 (or -1 for the default)");
    need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio must be in [0, 1]");
    need(weight_decay >= 0, "weight_decay must be non-negative");
    need(clip_grad >= 0, "clip_grad must be non-negative");
    need(holdout_fraction >= 0 && holdout_fraction < 1, "holdout_fraction must be in [0, 1)");
    need(eval_clips >= 0, "eval_clips must be non-negative");
    need(prefetch >= 0, "prefetch must be non-negative");
    need(checkpoint_every >= 0, "checkpoint_every must be non-negative");
    need(keep_checkpoints >= 1, "keep_checkpoints must be at least 1");
    need(eval_every >= 0, "eval_every must be non-negative");
    need(log_every >= 1, "log_every must be at least 1");
    need(threads >= 0, "threads must be non-negative");
    count_endpoint_pairs(0, strides);  // checks the strides
  }
};

// The training defaults of a preset (the model's come from lam_preset):
// tiny trains in about half a minute on two cores (300 steps, ~10 steps/s).
// small, measured with `geolam_lam train --preset small --threads 2` on a quiet
// machine (load ~1.3): 0.26 s per step of 32 clips with the full objective,
// 0.19 s with feature-f01 (no decoder). Its 400 steps take ~1.7 min. The
// ablation (`ablate --preset small --seeds 2`: 5 trained rows x 2 seeds x 400
// steps, plus the untrained row and 12 encoder probes of ~16 s each at the
// probe defaults on 8 + 8 episodes) comes to ~15 min of training and ~18 min
// in all, inside a 60-minute budget on 2 cores.
// benchmarks/geolam_lam.cpp measured 1.6 s per step at load 6. At that
// speed the same run takes ~100 min, so run it when the machine is not
// shared; the presets are not changed.
inline LamTrainOptions lam_train_preset(const std::string& name) {
  LamTrainOptions o;
  o.preset = name;
  if (name == "tiny") return o;
  if (name == "small") {
    o.steps = 400;
    o.batch = 32;
    o.lr = 1e-3;
    return o;
  }
  throw std::invalid_argument("lam_train_preset: unknown preset '" + name + "'; expected tiny or small");
}

}  // namespace geolam
