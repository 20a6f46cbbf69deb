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
#include <cmath>
#include <limits>
#include <strata/strata.hpp>

#include "lam_batch.hpp"
#include "latent_action_model.hpp"

namespace geolam {

struct LamEval {
  double pixel_own = std::numeric_limits<double>::quiet_NaN();
  double pixel_shuffled = std::numeric_limits<double>::quiet_NaN();
  double pixel_copy = std::numeric_limits<double>::quiet_NaN();
  double geo = std::numeric_limits<double>::quiet_NaN();  // L_geo on the batch (NaN without tokens)
};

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
  if (batch.has_geometry())
    e.geo = static_cast<double>(
        model.geometry_loss(model.predict_geometry(model.lift(code)), batch.tokens, batch.valid).item());
  return e;
}

}  // namespace geolam
