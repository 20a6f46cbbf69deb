#pragma once
// Held-out evaluation of a latent-action model, the check that counts
// rather than a falling training loss (the residual FDM starts by copying F^t,
// so L_pixel falls whether or not Z carries the action):
//
//   own       L_pixel of Î^{t+k} predicted from I^t and the clip's own code
//   shuffled  the same with the code of another clip of the batch (clip i
//             takes clip i+1's: a derangement, so no clip keeps its own)
//   copy      MSE(I^t, I^{t+k}): what "nothing moves" would score
// own < shuffled means Z carries what changes between the endpoints.
//
// And for L_geo, on M* standardized with the training split's statistics:
//   geo               L_geo of ĥ_geo(Z) against M*
//   geo_mean          L_geo of the training mean, i.e. of predicting 0 in
//                     standardized units: the floor any code must beat
//   geo_channels[c]   L_geo restricted to token channel c (d3d_x ... dm,
//                     kTokenChannelNames); geo is their mean
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <strata/strata.hpp>

#include "lam_batch.hpp"
#include "latent_action_model.hpp"

namespace geolam {

struct LamEval {
  double pixel_own = std::numeric_limits<double>::quiet_NaN();
  double pixel_shuffled = std::numeric_limits<double>::quiet_NaN();
  double pixel_copy = std::numeric_limits<double>::quiet_NaN();
  double geo = std::numeric_limits<double>::quiet_NaN();  // L_geo on the batch (NaN without tokens)
  double geo_mean = std::numeric_limits<double>::quiet_NaN();  // L_geo of the training mean (predicting 0)
  std::vector<double> geo_channels;                             // L_geo per token channel (empty without tokens)
};

// Masked MSE per channel of m_hat [B, R, C] against tokens [B, R, C], over the
// regions valid [B, R] marks (LatentActionModel::geometry_loss, channel by
// channel): their mean over channels is that loss.
template <class T>
std::vector<double> geometry_loss_per_channel(const strata::Tensor<T>& m_hat, const strata::Tensor<T>& tokens,
                                              const strata::Tensor<T>& valid) {
  const int64_t rows = m_hat.size(0) * m_hat.size(1), ch = m_hat.size(2);
  const std::vector<T> p = m_hat.contiguous().to_vector(), t = tokens.contiguous().to_vector(),
                       v = valid.contiguous().to_vector();
  std::vector<double> sum(static_cast<std::size_t>(ch), 0.0);
  int64_t count = 0;
  for (int64_t i = 0; i < rows; ++i) {
    if (v[static_cast<std::size_t>(i)] == T(0)) continue;
    ++count;
    for (int64_t c = 0; c < ch; ++c) {
      const auto k = static_cast<std::size_t>(i * ch + c);
      const double d = static_cast<double>(p[k]) - static_cast<double>(t[k]);
      sum[static_cast<std::size_t>(c)] += d * d;
    }
  }
  for (double& x : sum) x /= static_cast<double>(std::max<int64_t>(count, 1));
  return sum;
}

// code: [B, A, c] -> [B, A, c] with row i = row (i + 1) mod B
template <class T>
strata::Tensor<T> roll_batch(const strata::Tensor<T>& code) {
  const int64_t b = code.size(0);
  if (b < 2) return code;
  return strata::cat<T>({code.slice(0, 1, b), code.slice(0, 0, 1)}, 0);
}

template <class T>
LamEval evaluate_lam(const LatentActionModel<T>& model, const LamBatch<T>& batch) {
  strata::NoGradGuard no_grad;
  batch.check(model.config().regions(), model.config().token_channels);
  LamEval e;
  const strata::Tensor<T> code = model.encode(batch.image_t, batch.image_tk);
  e.pixel_own = static_cast<double>(strata::mse_loss(model.predict_image(batch.image_t, code), batch.image_tk).item());
  if (batch.image_t.size(0) >= 2)
    e.pixel_shuffled = static_cast<double>(
        strata::mse_loss(model.predict_image(batch.image_t, roll_batch(code)), batch.image_tk).item());
  e.pixel_copy = static_cast<double>(strata::mse_loss(batch.image_t, batch.image_tk).item());
  if (batch.has_geometry()) {
    const strata::Tensor<T> m_hat = model.predict_geometry(model.lift(code));
    e.geo = static_cast<double>(model.geometry_loss(m_hat, batch.tokens, batch.valid).item());
    e.geo_mean = static_cast<double>(
        model.geometry_loss(strata::zeros_like(m_hat), batch.tokens, batch.valid).item());
    e.geo_channels = geometry_loss_per_channel(m_hat, batch.tokens, batch.valid);
  }
  return e;
}

}  // namespace geolam
