#pragma once
// Pretraining of the GFM stand-in on frames with exact geometry:
//   L = w_depth · L1(depth) + w_normal · (1 - cos)(normals) + w_rgb · MSE(reconstruct(img), img)
// with depth and normals masked to the pixels that hit a surface, optimized
// by common/scheduled_adamw.hpp (AdamW, warmup + cosine, clipping).
#include <algorithm>
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <strata/strata.hpp>

#include "../common/scheduled_adamw.hpp"
#include "../world/config_json.hpp"
#include "geometric_model.hpp"
#include "gfm_losses.hpp"

namespace geolam {

struct GfmTrainOptions {
  int64_t steps = 300;
  int64_t batch = 8;
  double lr = 2e-3;
  double min_lr_ratio = 0.1;  // the cosine ends at lr · min_lr_ratio
  int64_t warmup = 20;        // steps of linear warmup (capped at steps - 1, so a short run still decays)
  double weight_decay = 0.05;
  double clip_grad = 1.0;     // max global gradient norm; 0 = no clipping
  double depth_weight = 1.0;
  double normal_weight = 1.0;
  double rgb_weight = 10.0;   // the RGB MSE is an order of magnitude smaller than the other two
  double human_fraction = 0.4;  // rendered frames: share from human clips,
  double robot_fraction = 0.2;  // from robot demonstrations (the rest: static tabletop scenes)
  uint64_t seed = 0;

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("GfmTrainOptions: " + what);
    };
    need(steps >= 1, "steps must be at least 1, got " + std::to_string(steps));
    need(batch >= 1, "batch must be at least 1, got " + std::to_string(batch));
    need(lr > 0, "lr must be positive");
    need(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio must be in [0, 1]");
    need(warmup >= 0, "warmup must be non-negative");
    need(weight_decay >= 0, "weight_decay must be non-negative");
    need(clip_grad >= 0, "clip_grad must be non-negative");
    need(depth_weight >= 0 && normal_weight >= 0 && rgb_weight >= 0 && depth_weight + normal_weight + rgb_weight > 0,
         "the loss weights must be non-negative and not all zero");
    need(human_fraction >= 0 && robot_fraction >= 0 && human_fraction + robot_fraction <= 1,
         "human_fraction and robot_fraction must be non-negative and sum to at most 1");
  }
};

// Training defaults that go with gfm_preset(name): tiny trains in well under a
// minute on two cores, small in about half an hour (about 1 s per step).
inline GfmTrainOptions gfm_train_preset(const std::string& name) {
  GfmTrainOptions o;
  if (name == "tiny") return o;
  if (name == "small") {
    o.steps = 2000;
    o.batch = 16;
    o.lr = 1e-3;
    o.warmup = 100;
    return o;
  }
  throw std::invalid_argument("gfm_train_preset: unknown preset '" + name + "'; expected tiny or small");
}

inline void to_json(nlohmann::json& j, const GfmTrainOptions& o) {
  j = {{"steps", o.steps},
       {"batch", o.batch},
       {"lr", o.lr},
       {"min_lr_ratio", o.min_lr_ratio},
       {"warmup", o.warmup},
       {"weight_decay", o.weight_decay},
       {"clip_grad", o.clip_grad},
       {"depth_weight", o.depth_weight},
       {"normal_weight", o.normal_weight},
       {"rgb_weight", o.rgb_weight},
       {"human_fraction", o.human_fraction},
       {"robot_fraction", o.robot_fraction},
       {"seed", o.seed}};
}

// Overlays the keys present in j (unknown keys and wrong types are errors).
inline void from_json(const nlohmann::json& j, GfmTrainOptions& o) {
  constexpr const char* what = "GfmTrainOptions";
  nlohmann::json known;
  to_json(known, o);
  config_json::check_keys(j, known, what);
  config_json::read(j, "steps", o.steps, what);
  config_json::read(j, "batch", o.batch, what);
  config_json::read(j, "lr", o.lr, what);
  config_json::read(j, "min_lr_ratio", o.min_lr_ratio, what);
  config_json::read(j, "warmup", o.warmup, what);
  config_json::read(j, "weight_decay", o.weight_decay, what);
  config_json::read(j, "clip_grad", o.clip_grad, what);
  config_json::read(j, "depth_weight", o.depth_weight, what);
  config_json::read(j, "normal_weight", o.normal_weight, what);
  config_json::read(j, "rgb_weight", o.rgb_weight, what);
  config_json::read(j, "human_fraction", o.human_fraction, what);
  config_json::read(j, "robot_fraction", o.robot_fraction, what);
  config_json::read(j, "seed", o.seed, what);
  o.validate();
}

// One batch of pretraining targets.
struct GfmBatch {
  strata::Tensor<float> images;   // [B, 3, S, S] in [0, 1]
  strata::Tensor<float> depth;    // [B, S, S] camera z, metres; 0 = no surface (and for frames without geometry)
  strata::Tensor<float> normals;  // [B, 3, S, S] unit, camera frame; 0 where depth is 0
  int64_t size() const { return images.defined() ? images.size(0) : 0; }
};

template <class T>
struct GfmLosses {
  strata::Tensor<T> total;  // weighted sum, differentiable
  double depth = 0, normal = 0, rgb = 0;
};

// The three losses of a batch through one encoder pass.
template <class T>
GfmLosses<T> gfm_losses(const GeometricModel<T>& model, const GfmBatch& b, const GfmTrainOptions& o) {
  const int64_t s = model.config().image_size;
  if (!b.images.defined() || !b.depth.defined() || !b.normals.defined() ||
      b.images.shape() != strata::Shape{b.size(), 3, s, s} || b.depth.shape() != strata::Shape{b.size(), s, s} ||
      b.normals.shape() != strata::Shape{b.size(), 3, s, s})
    throw std::invalid_argument("gfm_losses: expected images [B, 3, S, S], depth [B, S, S] and normals [B, 3, S, S] "
                                "with S = " + std::to_string(s));
  ShallowFeatures<T> f = model.shallow(b.images);
  strata::Tensor<T> fd = model.deep(f.f1);
  strata::Tensor<T> mask = depth_mask(b.depth);
  strata::Tensor<T> ld = masked_l1(model.depth(fd), b.depth, mask);
  strata::Tensor<T> ln = masked_cosine_loss(model.normals(fd), b.normals, mask);
  strata::Tensor<T> lr = strata::mse_loss(model.decode_rgb(f.f0, f.f1, fd), b.images);
  GfmLosses<T> out;
  out.total = strata::add(strata::add(strata::mul(ld, strata::scalar<T>(static_cast<T>(o.depth_weight))),
                                      strata::mul(ln, strata::scalar<T>(static_cast<T>(o.normal_weight)))),
                          strata::mul(lr, strata::scalar<T>(static_cast<T>(o.rgb_weight))));
  out.depth = static_cast<double>(ld.item());
  out.normal = static_cast<double>(ln.item());
  out.rgb = static_cast<double>(lr.item());
  return out;
}

// Owns the optimizer and the schedule of one pretraining run.
class GfmPretrainer {
 public:
  struct Step {
    double loss, depth, normal, rgb, lr, grad_norm;
  };

  // ranks: alone, or one rank of a data-parallel job (its gradients averaged).
  GfmPretrainer(GeometricModel<float>& model, const GfmTrainOptions& o, strata::train::Ranks<float> ranks = {})
      : model_(model),
        ranks_(ranks),
        opt_(validated(o)),
        train_(model.named_parameters(), {.lr = o.lr,
                                          .min_lr_ratio = o.min_lr_ratio,
                                          .warmup = o.warmup,
                                          .steps = o.steps,
                                          .weight_decay = o.weight_decay,
                                          .clip_grad = o.clip_grad}) {}

  // One optimizer step on `batch`; the losses are those before the update
  // (the total's mean over the ranks).
  Step step(const GfmBatch& batch) {
    GfmLosses<float> l = gfm_losses(model_, batch, opt_);
    const double loss = ranks_.mean(static_cast<double>(l.total.item()));
    const ScheduledAdamW::Update u = train_.step(l.total, ranks_);
    return {loss, l.depth, l.normal, l.rgb, u.lr, u.grad_norm};
  }

  strata::optim::AdamW<float>& optimizer() { return train_.optimizer(); }
  strata::optim::LRScheduler<float>& scheduler() { return train_.scheduler(); }
  const GfmTrainOptions& options() const { return opt_; }

 private:
  static const GfmTrainOptions& validated(const GfmTrainOptions& o) {
    o.validate();
    return o;
  }

  GeometricModel<float>& model_;
  strata::train::Ranks<float> ranks_;
  GfmTrainOptions opt_;
  ScheduledAdamW train_;
};

}  // namespace geolam
