#pragma once
// What the latent-action model is trained to reconstruct — GeoLAM's full
// objective and the rows of the paper's ablation "Ablation of latent-action
// supervision" — and the geometry-loss weight schedule λ_geo(n).
//
//   full         λ_pixel·L_pixel + λ_geo(n)·L_geo              (the paper's L(n))
//   pixel        λ_pixel·L_pixel                                (no teacher)
//   feature-f0   MSE(F̂_0, sg(F_0^{t+k}))                       (no decoder, no teacher)
//   feature-f1   MSE(F̂_1, sg(F_1^{t+k}))
//   feature-f01  ½·(MSE(F̂_0, sg(F_0^{t+k})) + MSE(F̂_1, sg(F_1^{t+k})))
// The state encoder reads [F0; F1] in every row; only the target changes.
#include <cstdint>
#include <stdexcept>
#include <string>
#include <strata/optim/schedule.hpp>

namespace geolam {

enum class LamObjective { full, pixel_only, feature_f0, feature_f1, feature_f01 };

inline std::string objective_name(LamObjective o) {
  switch (o) {
    case LamObjective::full: return "full";
    case LamObjective::pixel_only: return "pixel";
    case LamObjective::feature_f0: return "feature-f0";
    case LamObjective::feature_f1: return "feature-f1";
    case LamObjective::feature_f01: return "feature-f01";
  }
  throw std::invalid_argument("objective_name: not a LamObjective value");
}

inline LamObjective parse_objective(const std::string& s) {
  for (LamObjective o : {LamObjective::full, LamObjective::pixel_only, LamObjective::feature_f0,
                         LamObjective::feature_f1, LamObjective::feature_f01})
    if (objective_name(o) == s) return o;
  throw std::invalid_argument("unknown LAM objective '" + s +
                              "'; expected one of full, pixel, feature-f0, feature-f1, feature-f01");
}

inline bool is_feature_objective(LamObjective o) {
  return o == LamObjective::feature_f0 || o == LamObjective::feature_f1 || o == LamObjective::feature_f01;
}

// λ_geo(n): 0 for the first `hold` steps, then linear to 1 over `ramp` steps
// (the paper: hold 10k, ramp 1k). λ_geo(hold) = 0, λ_geo(hold + ramp) = 1;
// ramp = 0 switches the loss on at step `hold`.
inline double lambda_geo(int64_t step, int64_t hold, int64_t ramp) {
  if (hold < 0 || ramp < 0)
    throw std::invalid_argument("lambda_geo: hold and ramp must be non-negative, got " + std::to_string(hold) +
                                " and " + std::to_string(ramp));
  if (ramp == 0) return step >= hold ? 1.0 : 0.0;
  return strata::optim::PiecewiseLinear::ramp(hold, hold + ramp)(step);
}

}  // namespace geolam
