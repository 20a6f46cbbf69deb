#pragma once
// LARYBench's regression probe: flattened latent code -> standardized action.
//   x (standardized per dimension) -> LayerNorm -> Linear -> ReLU -> 2 × [h + ReLU(Linear(LayerNorm(h)))]
//     -> LayerNorm -> Linear
// trained with the Huber loss (δ = 1) and AdamW on targets standardized with
// training-split statistics; the metric is the MSE on the standardized
// validation targets (1 ≈ the training-mean predictor). The head starts at
// zero, i.e. at the training mean, and probe_fit.hpp's early stopping keeps
// the best step on held-back training episodes.
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/probe/probe_fit.hpp"
#include "geolam/data/standardizer.hpp"
#include "geolam/probe/probe_metrics.hpp"

namespace geolam {

class RegressionProbe : public strata::nn::Module<float> {
 public:
  RegressionProbe(int64_t in, int64_t hidden, int64_t out, strata::Generator& gen, int64_t blocks = 2) {
    using namespace strata::nn;
    in_norm_ = register_module("in_norm", std::make_shared<LayerNorm<float>>(in));
    in_proj_ = register_module("in_proj", std::make_shared<Linear<float>>(in, hidden, gen));
    for (int64_t b = 0; b < blocks; ++b) {
      block_norm_.push_back(register_module("block" + std::to_string(b) + "_norm", std::make_shared<LayerNorm<float>>(hidden)));
      block_proj_.push_back(register_module("block" + std::to_string(b) + "_proj", std::make_shared<Linear<float>>(hidden, hidden, gen)));
    }
    out_norm_ = register_module("out_norm", std::make_shared<LayerNorm<float>>(hidden));
    head_ = register_module("head", std::make_shared<Linear<float>>(hidden, out, gen));
    head_->reset_zeros();
  }
  // x: [B, in] -> [B, out]
  strata::Tensor<float> forward(const strata::Tensor<float>& x) const {
    strata::Tensor<float> h = strata::relu(in_proj_->forward(in_norm_->forward(x)));
    for (std::size_t b = 0; b < block_proj_.size(); ++b)
      h = h + strata::relu(block_proj_[b]->forward(block_norm_[b]->forward(h)));
    return head_->forward(out_norm_->forward(h));
  }

 private:
  std::shared_ptr<strata::nn::LayerNorm<float>> in_norm_, out_norm_;
  std::shared_ptr<strata::nn::Linear<float>> in_proj_, head_;
  std::vector<std::shared_ptr<strata::nn::LayerNorm<float>>> block_norm_;
  std::vector<std::shared_ptr<strata::nn::Linear<float>>> block_proj_;
};

struct RegressionProbeOptions {
  int64_t hidden = 256;
  double huber_delta = 1.0;
  ProbeFitOptions fit{};
};

struct RegressionProbeResult {
  double val_mse = std::nan("");           // mean over the target columns
  std::vector<double> val_mse_per_dim;     // standardized, per target column
  double train_mse = std::nan("");
};

namespace probe_detail {

inline strata::Tensor<float> flatten_codes(const strata::Tensor<float>& codes) {
  if (!codes.defined() || codes.ndim() < 2) throw std::invalid_argument("probe: expected codes [N, ...]");
  return codes.contiguous().reshape({codes.size(0), -1});
}

}  // namespace probe_detail

// codes: [N, ...] (flattened per row), targets: [N, D] raw; the val split
// likewise. Standardization uses the training split's statistics only.
inline RegressionProbeResult fit_regression_probe(const strata::Tensor<float>& train_codes,
                                                  const strata::Tensor<float>& train_targets,
                                                  const strata::Tensor<float>& val_codes,
                                                  const strata::Tensor<float>& val_targets,
                                                  const RegressionProbeOptions& o = {}) {
  const strata::Tensor<float> ctr = probe_detail::flatten_codes(train_codes), cva = probe_detail::flatten_codes(val_codes);
  if (ctr.size(0) < 1 || cva.size(0) < 1 || train_targets.size(0) != ctr.size(0) || val_targets.size(0) != cva.size(0) ||
      ctr.size(1) != cva.size(1))
    throw std::invalid_argument("fit_regression_probe: codes and targets disagree (train " + ctr.shape().str() + " vs " +
                                train_targets.shape().str() + ", val " + cva.shape().str() + " vs " +
                                val_targets.shape().str() + ")");
  // Inputs standardized per code dimension, as the linear probe's are: the
  // probe's first LayerNorm normalizes each row as a whole, which leaves a
  // dimension that varies little across clips beside one that varies much
  // (an untrained IDM's codes are such a mix: the MLP read them worse than the
  // linear probe did).
  const Standardizer<float> sx = Standardizer<float>::fit(ctr);
  const strata::Tensor<float> xtr = sx.transform(ctr), xva = sx.transform(cva);
  const Standardizer<float> st = Standardizer<float>::fit(train_targets);
  const strata::Tensor<float> ytr = st.transform(train_targets), yva = st.transform(val_targets);
  strata::Generator gen(o.fit.seed * 2 + 1);
  RegressionProbe probe(xtr.size(1), o.hidden, ytr.size(1), gen);
  fit_probe(
      probe, xtr.size(0), o.fit,
      [&](const strata::Tensor<int64_t>& ix) {
        return strata::huber_loss(probe.forward(strata::index_select(xtr, 0, ix)), strata::index_select(ytr, 0, ix),
                                  strata::Reduction::mean, o.huber_delta);
      },
      [&](const strata::Tensor<int64_t>& ix) {
        return mean_of(column_mse(probe.forward(strata::index_select(xtr, 0, ix)), strata::index_select(ytr, 0, ix)));
      });
  RegressionProbeResult r;
  strata::NoGradGuard no_grad;
  r.val_mse_per_dim = column_mse(probe.forward(xva), yva);
  r.val_mse = mean_of(r.val_mse_per_dim);
  r.train_mse = mean_of(column_mse(probe.forward(xtr), ytr));
  return r;
}

}  // namespace geolam
