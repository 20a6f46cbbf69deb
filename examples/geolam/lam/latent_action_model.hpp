#pragma once
// GeoLAM's latent-action model (section "Geometric Latent Action Learning"),
// built on a frozen GFM:
//
//   F_{0:1}^τ = sg(E_gfm^{0:1}(I^τ))                 features()       (τ = t, t+k)
//   S^τ = E_s(F_{0:1}^τ)                              state()
//   code = compress(CA(Q_a + P_a, T_idm(φ_m(S^{t+k} − S^t))))   encode_states()
//   Z^t = lift(code)                                  (B_det = compress, then lift)
//   Ŝ^{t+k} = T_fdm(S^t; Z^t),  F̂_ℓ = F_ℓ^t + h_ℓ(Ŝ)  predict_features()
//   Î^{t+k} = decode_rgb(F̂_0, F̂_1, deep(F̂_1))        decode()         (frozen, differentiable)
//   M̂ = h_geo(Z^t)                                    predict_geometry()
//   L(n) = λ_pixel·L_pixel + λ_geo(n)·L_geo           losses()         (paper, "4D Geometric Teacher")
//
// The GFM is held, not registered: named_parameters(), state_dict() and
// checkpoints are the LAM's own trainable parameters, and train()/eval() on
// the LAM leave the GFM in eval mode. The constructor freezes the GFM.
// The teacher's tokens enter only L_geo through h_geo, which reads Z; no
// path leads from M* to the FDM.
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <strata/strata.hpp>
#include <utility>
#include <vector>

#include "../gfm/geometric_model.hpp"
#include "bottleneck.hpp"
#include "fdm.hpp"
#include "geo_projector.hpp"
#include "idm.hpp"
#include "lam_batch.hpp"
#include "lam_config.hpp"
#include "lam_objective.hpp"
#include "state_encoder.hpp"

namespace geolam {

template <class T = float>
struct LamLosses {
  strata::Tensor<T> total;  // scalar to minimize: λ_pixel·L_pixel + λ_geo(n)·L_geo, or the feature loss
  double pixel = std::numeric_limits<double>::quiet_NaN();  // the terms' values (NaN = not computed)
  double geo = std::numeric_limits<double>::quiet_NaN();
  double feature = std::numeric_limits<double>::quiet_NaN();
};

// Everything one pass computes, for tests, probes and figures.
template <class T = float>
struct LamForward {
  ShallowFeatures<T> f_t, f_tk;  // F^t, F^{t+k}: [B, N, C] each, no graph
  strata::Tensor<T> s_t, s_tk;   // S^t, S^{t+k}: [B, N, D]
  strata::Tensor<T> code;        // [B, A, code_dim]
  strata::Tensor<T> z;           // Z^t: [B, A, D]
  ShallowFeatures<T> f_hat;      // F̂_0, F̂_1: [B, N, C] (a level is undefined when not asked for)
  strata::Tensor<T> image;       // Î^{t+k}: [B, 3, S, S]; undefined when not decoded
};

// Which predicted levels a pass needs: the pixel loss needs both (the
// decoder reads both), a feature objective only its own.
struct LamLevels {
  bool f0 = true, f1 = true, decode = true;
  static LamLevels for_objective(LamObjective o) {
    switch (o) {
      case LamObjective::feature_f0: return {true, false, false};
      case LamObjective::feature_f1: return {false, true, false};
      case LamObjective::feature_f01: return {true, true, false};
      default: return {};
    }
  }
};

template <class T = float>
class LatentActionModel : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;

  std::shared_ptr<StateEncoder<T>> state_encoder;
  std::shared_ptr<InverseDynamics<T>> idm;
  std::shared_ptr<DeterministicBottleneck<T>> bottleneck;
  std::shared_ptr<ForwardDynamics<T>> fdm;
  std::shared_ptr<ResidualHeads<T>> residual;
  std::shared_ptr<GeoProjector<T>> geo;

  LatentActionModel(const LamConfig& config, std::shared_ptr<GeometricModel<T>> gfm, strata::Generator& gen)
      : cfg_(config), gfm_(std::move(gfm)) {
    cfg_.validate();
    if (!gfm_) throw std::invalid_argument("LatentActionModel: the geometric model is null");
    gfm_->freeze();
    gfm_->eval();
    const GfmConfig& g = gfm_->config();
    const int64_t grid = square_grid(g.tokens(), "LatentActionModel");
    state_encoder = this->register_module("state_encoder", std::make_shared<StateEncoder<T>>(g.width, cfg_.width, gen));
    idm = this->register_module("idm", std::make_shared<InverseDynamics<T>>(cfg_, grid, gen));
    bottleneck = this->register_module("bottleneck",
                                       std::make_shared<DeterministicBottleneck<T>>(cfg_.width, cfg_.code_dim, gen));
    fdm = this->register_module("fdm", std::make_shared<ForwardDynamics<T>>(cfg_, grid, gen));
    residual = this->register_module("residual", std::make_shared<ResidualHeads<T>>(cfg_.width, g.width, gen));
    geo = this->register_module("geo", std::make_shared<GeoProjector<T>>(cfg_, gen));
  }

  const LamConfig& config() const { return cfg_; }
  const GeometricModel<T>& gfm() const { return *gfm_; }
  const std::shared_ptr<GeometricModel<T>>& gfm_ptr() const { return gfm_; }

  // The trainable parameters (everything but the frozen GFM), for the
  // optimizer and checkpoints. The same as named_parameters().
  std::vector<std::pair<std::string, Tensor>> trainable_named_parameters() const { return this->named_parameters(); }

  // img: [B, 3, S, S] -> F_{0:1} = sg(E_gfm^{0:1}(I)), each [B, N, C]
  ShallowFeatures<T> features(const Tensor& img) const {
    strata::NoGradGuard sg;  // the frozen GFM builds no graph for plain images anyway; this makes sg explicit
    return gfm_->shallow(img);
  }
  // f: F_{0:1} -> S [B, N, D]
  Tensor state(const ShallowFeatures<T>& f) const { return state_encoder->forward(f); }

  // s_t, s_tk: [B, N, D] -> code [B, A, code_dim]. The IDM reads S^{t+k} − S^t only.
  Tensor encode_states(const Tensor& s_t, const Tensor& s_tk) const {
    if (s_t.shape() != s_tk.shape())
      throw std::invalid_argument("LatentActionModel::encode_states: S^t " + s_t.shape().str() + " and S^{t+k} " +
                                  s_tk.shape().str() + " differ in shape");
    return bottleneck->compress(idm->forward(strata::sub(s_tk, s_t)));
  }

  // The compact latent action, the 4×32 code before the lift:
  // image_t, image_tk: [B, 3, S, S] -> [B, A, code_dim]
  Tensor encode(const Tensor& image_t, const Tensor& image_tk) const {
    check_pair(image_t, image_tk, "encode");
    return encode_states(state(features(image_t)), state(features(image_tk)));
  }

  // code: [B, A, code_dim] -> Z [B, A, D]
  Tensor lift(const Tensor& code) const {
    if (code.ndim() != 3 || code.size(1) != cfg_.num_actions || code.size(2) != cfg_.code_dim)
      throw std::invalid_argument("LatentActionModel: expected a code [B, " + std::to_string(cfg_.num_actions) + ", " +
                                  std::to_string(cfg_.code_dim) + "], got " + code.shape().str());
    return bottleneck->lift(code);
  }

  // F̂_ℓ^{t+k} = F_ℓ^t + h_ℓ(T_fdm(S^t; Z)) for the levels asked for.
  // f_t: [B, N, C] each, s_t: [B, N, D], z: [B, A, D] -> {F̂_0, F̂_1}
  ShallowFeatures<T> predict_features(const ShallowFeatures<T>& f_t, const Tensor& s_t, const Tensor& z,
                                      LamLevels levels = {}) const {
    Tensor s_hat = fdm->forward(s_t, z);
    ShallowFeatures<T> out;
    if (levels.f0 || levels.decode) out.f0 = residual->forward(0, f_t.f0, s_hat);
    if (levels.f1 || levels.decode) out.f1 = residual->forward(1, f_t.f1, s_hat);
    return out;
  }

  // F̂_0, F̂_1: [B, N, C] -> Î [B, 3, S, S]: the frozen deep propagator and
  // RGB decoder, differentiable with respect to the predicted features.
  Tensor decode(const ShallowFeatures<T>& f_hat) const {
    return gfm_->decode_rgb(f_hat.f0, f_hat.f1, gfm_->deep(f_hat.f1));
  }

  // Î^{t+k} from I^t and a code: image_t [B, 3, S, S], code [B, A, code_dim] -> [B, 3, S, S]
  Tensor predict_image(const Tensor& image_t, const Tensor& code) const {
    ShallowFeatures<T> f_t = features(image_t);
    Tensor z = lift(code);
    if (z.size(0) != f_t.f0.size(0))
      throw std::invalid_argument("LatentActionModel::predict_image: " + std::to_string(image_t.size(0)) +
                                  " images but " + std::to_string(code.size(0)) + " codes");
    return decode(predict_features(f_t, state(f_t), z));
  }

  // z: [B, A, D] -> M̂ [B, R, channels]
  Tensor predict_geometry(const Tensor& z) const { return geo->forward(z); }

  // The whole pass from a pair of endpoints.
  LamForward<T> forward(const Tensor& image_t, const Tensor& image_tk, LamLevels levels = {}) const {
    check_pair(image_t, image_tk, "forward");
    LamForward<T> r;
    r.f_t = features(image_t);
    r.f_tk = features(image_tk);
    r.s_t = state(r.f_t);
    r.s_tk = state(r.f_tk);
    r.code = encode_states(r.s_t, r.s_tk);
    r.z = bottleneck->lift(r.code);
    r.f_hat = predict_features(r.f_t, r.s_t, r.z, levels);
    if (levels.decode) r.image = decode(r.f_hat);
    return r;
  }

  // L_geo = MSE(M̂, sg(M*)) over the valid regions only (the trainer passes M*
  // standardized per channel, lam_data.hpp): each valid region
  // counts its `channels` squared errors, invalid regions count nothing
  // (whatever their M* holds); 0 when no region of the batch is valid.
  // m_hat: [B, R, ch], tokens: [B, R, ch], valid: [B, R] of 0/1 -> []
  Tensor geometry_loss(const Tensor& m_hat, const Tensor& tokens, const Tensor& valid) const {
    const int64_t b = m_hat.size(0), r = m_hat.size(1), ch = m_hat.size(2);
    std::vector<T> target(static_cast<std::size_t>(b * r * ch), T(0)), mask(static_cast<std::size_t>(b * r), T(0));
    const std::vector<T> tv = tokens.to_vector(), vv = valid.to_vector();
    int64_t count = 0;
    for (int64_t i = 0; i < b * r; ++i) {
      const T v = vv[static_cast<std::size_t>(i)];
      if (v != T(0) && v != T(1))
        throw std::invalid_argument("LatentActionModel: valid must hold 0 or 1, got " + std::to_string(double(v)) +
                                    " at region " + std::to_string(i % r) + " of clip " + std::to_string(i / r));
      if (v == T(0)) continue;
      ++count;
      mask[static_cast<std::size_t>(i)] = T(1);
      for (int64_t c = 0; c < ch; ++c) target[static_cast<std::size_t>(i * ch + c)] = tv[static_cast<std::size_t>(i * ch + c)];
    }
    // sg(M*): the target is a constant copy, masked so an invalid region's values never enter.
    Tensor d = strata::mul(strata::sub(m_hat, strata::from_vector<T>(target, {b, r, ch})),
                           strata::from_vector<T>(mask, {b, r, 1}));
    const T denom = static_cast<T>(std::max<int64_t>(count, 1) * ch);
    return strata::div(strata::sum(strata::mul(d, d)), strata::scalar<T>(denom));
  }

  // The training loss of one batch. full: λ_pixel·L_pixel + λ_geo·L_geo
  // (Eq. training_objective; L_geo is computed whenever the batch carries
  // M*, and enters the total only when λ_geo > 0); pixel: λ_pixel·L_pixel;
  // feature-*: the feature MSE of lam_objective.hpp (λ's unused).
  LamLosses<T> losses(const LamBatch<T>& batch, LamObjective objective, double lambda_pixel, double lambda_geo) const {
    batch.check(cfg_.regions(), cfg_.token_channels);
    LamLevels levels = LamLevels::for_objective(objective);
    LamForward<T> f = forward(batch.image_t, batch.image_tk, levels);
    LamLosses<T> out;
    if (is_feature_objective(objective)) {
      // MSE(F̂_ℓ, sg(F_ℓ^{t+k})) on the named levels only
      std::vector<Tensor> terms;
      if (levels.f0) terms.push_back(strata::mse_loss(f.f_hat.f0, f.f_tk.f0));
      if (levels.f1) terms.push_back(strata::mse_loss(f.f_hat.f1, f.f_tk.f1));
      Tensor total = terms[0];
      if (terms.size() == 2) total = strata::mul(strata::add(terms[0], terms[1]), strata::scalar<T>(T(0.5)));
      out.feature = static_cast<double>(total.item());
      out.total = total;
      return out;
    }
    Tensor pixel = strata::mse_loss(f.image, batch.image_tk);  // L_pixel = MSE(Î^{t+k}, I^{t+k})
    out.pixel = static_cast<double>(pixel.item());
    out.total = strata::mul(pixel, strata::scalar<T>(static_cast<T>(lambda_pixel)));
    if (objective == LamObjective::full && batch.has_geometry()) {
      Tensor g = geometry_loss(predict_geometry(f.z), batch.tokens, batch.valid);
      out.geo = static_cast<double>(g.item());
      if (lambda_geo > 0)  // + λ_geo(n)·L_geo
        out.total = strata::add(out.total, strata::mul(g, strata::scalar<T>(static_cast<T>(lambda_geo))));
    }
    return out;
  }

 private:
  void check_pair(const Tensor& a, const Tensor& b, const char* fn) const {
    if (!a.defined() || !b.defined() || a.shape() != b.shape())
      throw std::invalid_argument(std::string("LatentActionModel::") + fn +
                                  ": expected I^t and I^{t+k} of the same shape [B, 3, S, S], got " +
                                  (a.defined() ? a.shape().str() : std::string("undefined")) + " and " +
                                  (b.defined() ? b.shape().str() : std::string("undefined")));
  }

  LamConfig cfg_;
  std::shared_ptr<GeometricModel<T>> gfm_;
};

}  // namespace geolam
