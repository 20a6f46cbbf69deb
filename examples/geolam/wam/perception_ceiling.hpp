#pragma once
// The perception ceiling: the scripted expert aiming for the bowl where a
// ridge-regression probe reads it from the current frame's E_v tokens. The
// probe learns where the bowl is from frames of layouts of its own (never
// from the demonstrations' actions), and control is the expert's, so the
// row bounds what a policy reading the same tokens could reach: if it falls
// short, perception (E_v, the frames) and not control is what limits it.
//
// The probe: tokens [N, C] flattened, standardized per feature with the
// fitting set's statistics, then to the bowl's base centre (x, y) either
//   linear  a linear map with an L2 penalty `ridge` on its weights, or
//   kernel  kernel ridge regression with a Gaussian kernel of width
//           width_scale × the median distance between fitting features:
//           (K + ridge·n·I) α = Y − mean, estimate k(x)ᵀα + mean. It reads
//           positions a linear map cannot (a bowl moving across a 24-px
//           patch changes its token nonlinearly), at the cost of keeping
//           the n fitting features;
//   mlp     a two-hidden-layer GELU MLP trained with AdamW on minibatches,
//           its last tenth of layouts held out for early stopping: the
//           readout a learned policy's own layers could be, and its cost
//           grows with n linearly, not cubically as the kernel's.
// Its fitting frames come from expert episodes
// of in-domain layouts whose seeds come from a stream of their own, before
// the grasp (the bowl still where it started), the gripper anywhere on its
// way; evaluation_scenes are checked to be disjoint from them.
#include <Eigen/Dense>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/gfm/images.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/robot.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam {

enum class BowlProbeKind { Linear, Kernel, Mlp };
const char* to_string(BowlProbeKind k);
BowlProbeKind bowl_probe_kind_from_string(const std::string& s);  // "linear" | "kernel" | "mlp"

struct BowlProbeOptions {
  int layouts = 500;            // in-domain layouts of the fitting set
  int frames_per_layout = 4;    // frames per layout, spread over the approach
  BowlProbeKind kind = BowlProbeKind::Linear;
  double ridge = 1.0;           // linear: L2 penalty on the weights; kernel: per fitting frame (see above)
  double width_scale = 0.5;     // kernel: the Gaussian's width in median feature distances
  int64_t hidden = 256;         // mlp: width of both hidden layers
  int64_t epochs = 150;         // mlp: at most this many passes over the fitting frames
  int64_t patience = 15;        // mlp: stop after this many epochs without a better held-out error
  double lr = 1e-3;             // mlp: AdamW's learning rate (weight decay: ridge)
  uint64_t seed = 0xCE11'0000;  // the layouts' seed stream
};

inline const char* to_string(BowlProbeKind k) {
  return k == BowlProbeKind::Kernel ? "kernel" : k == BowlProbeKind::Mlp ? "mlp" : "linear";
}
inline BowlProbeKind bowl_probe_kind_from_string(const std::string& s) {
  if (s == "linear") return BowlProbeKind::Linear;
  if (s == "kernel") return BowlProbeKind::Kernel;
  if (s == "mlp") return BowlProbeKind::Mlp;
  throw std::invalid_argument("bowl probe: kind must be 'linear', 'kernel' or 'mlp', got '" + s + "'");
}

// The mlp probe's network: features [B, F] -> GELU -> GELU -> (x, y) [B, 2], standardized.
class BowlMlp : public strata::nn::Module<float> {
 public:
  BowlMlp(int64_t features, int64_t hidden, strata::Generator& gen) {
    namespace nn = strata::nn;
    body_ = register_module("body", std::make_shared<nn::MLP<float>>(features, hidden, gen, nn::MLPActivation::gelu, hidden));
    head_ = register_module("head", std::make_shared<nn::Linear<float>>(hidden, 2, gen));
  }
  strata::Tensor<float> forward(const strata::Tensor<float>& x) const {
    return head_->forward(strata::gelu(body_->forward(x)));
  }

 private:
  std::shared_ptr<strata::nn::MLP<float>> body_;
  std::shared_ptr<strata::nn::Linear<float>> head_;
};

class BowlProbe {
 public:
  // The layout seeds of the fitting set (disjoint from evaluation_scenes: checked by fit()).
  static uint64_t layout_seed(const BowlProbeOptions& o, int i) { return mix_seed(o.seed, static_cast<uint64_t>(i)); }

  static BowlProbe fit(std::shared_ptr<const FrameAutoencoder<float>> ev, const BowlProbeOptions& o) {
    if (o.layouts < 2 || o.frames_per_layout < 1 || !(o.ridge > 0) || !(o.width_scale > 0) || o.hidden < 1 ||
        o.epochs < 1 || o.patience < 1 || !(o.lr > 0))
      throw std::invalid_argument(
          "BowlProbe::fit: need layouts >= 2, frames_per_layout >= 1, ridge > 0, width_scale > 0, hidden >= 1, "
          "epochs >= 1, patience >= 1 and lr > 0");
    if (o.kind == BowlProbeKind::Mlp && o.layouts < 10)
      throw std::invalid_argument("BowlProbe::fit: the mlp probe holds out a tenth of the layouts: need layouts >= 10");
    BowlProbe p;
    p.ev_ = std::move(ev);
    std::vector<Eigen::VectorXd> xs;
    std::vector<Eigen::Vector2d> ys;
    RobotEpisodeConfig c;
    for (int i = 0; i < o.layouts; ++i) {
      const uint64_t seed = layout_seed(o, i);
      check_not_evaluation_scene(seed, "BowlProbe::fit");
      c.scene.task = i % kRobotTasks;
      const RobotEpisode ep = run_expert_episode(c, seed);
      int64_t grasp = ep.frames();
      for (int64_t t = 0; t < ep.frames(); ++t)
        if (ep.phases[static_cast<std::size_t>(t)] == RobotPhase::Grasp) {
          grasp = t;
          break;
        }
      for (int k = 0; k < o.frames_per_layout; ++k) {
        const int64_t t = grasp * k / o.frames_per_layout;
        xs.push_back(p.features(render(ep.states[static_cast<std::size_t>(t)], p.size(), p.size()).rgb));
        ys.emplace_back(ep.layout.bowl_start.x(), ep.layout.bowl_start.y());
      }
    }
    const auto n = static_cast<Eigen::Index>(xs.size()), f = xs.front().size();
    Eigen::MatrixXd X(n, f), Y(n, 2);
    for (Eigen::Index i = 0; i < n; ++i) {
      X.row(i) = xs[static_cast<std::size_t>(i)].transpose();
      Y.row(i) = ys[static_cast<std::size_t>(i)].transpose();
    }
    p.mean_ = X.colwise().mean().transpose();
    p.scale_ = ((X.rowwise() - p.mean_.transpose()).array().square().colwise().mean().sqrt() + 1e-8).matrix().transpose();
    const Eigen::MatrixXd Z = (X.rowwise() - p.mean_.transpose()).array().rowwise() / p.scale_.transpose().array();
    p.y_mean_ = Y.colwise().mean().transpose();
    const Eigen::MatrixXd centred = Y.rowwise() - p.y_mean_.transpose();
    p.kind_ = o.kind;
    if (o.kind == BowlProbeKind::Linear) {
      const Eigen::MatrixXd A = Z.transpose() * Z + o.ridge * Eigen::MatrixXd::Identity(f, f);
      p.w_ = A.ldlt().solve(Z.transpose() * centred);
      return p;
    }
    if (o.kind == BowlProbeKind::Mlp) {
      p.fit_mlp(Z, centred, o);
      return p;
    }
    // The median distance between fitting features (over at most 300 of
    // them) sets the kernel's scale, so width_scale means the same whatever
    // the encoder's feature magnitudes.
    std::vector<double> d;
    const Eigen::Index m = std::min<Eigen::Index>(n, 300);
    for (Eigen::Index i = 0; i < m; ++i)
      for (Eigen::Index j = i + 1; j < m; ++j) d.push_back((Z.row(i) - Z.row(j)).norm());
    std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
    p.width_ = o.width_scale * d[d.size() / 2];
    Eigen::MatrixXd K = gaussian_kernel(Z, Z, p.width_);
    K.diagonal().array() += o.ridge * static_cast<double>(n);
    const Eigen::LLT<Eigen::MatrixXd> llt(K);
    if (llt.info() != Eigen::Success) throw std::runtime_error("BowlProbe::fit: the kernel system is not positive definite");
    p.w_ = llt.solve(centred);  // α [n, 2]
    p.train_ = Z;
    return p;
  }

  // The bowl's base centre read from one frame [S, S, 3] (z = 0: it starts on the table).
  Vec3 predict(const strata::Tensor<uint8_t>& rgb) const {
    const Eigen::VectorXd z = ((features(rgb) - mean_).array() / scale_.array()).matrix();
    Eigen::Vector2d y;
    if (kind_ == BowlProbeKind::Linear) y = w_.transpose() * z + y_mean_;
    else if (kind_ == BowlProbeKind::Kernel)
      y = (gaussian_kernel(z.transpose(), train_, width_).row(0) * w_ + y_mean_.transpose()).transpose();
    else y = mlp_predict(z.transpose()).row(0).transpose() + y_mean_;
    return Vec3(y.x(), y.y(), 0.0);
  }

  BowlProbeKind kind() const { return kind_; }

  int size() const { return static_cast<int>(ev_->config().image_size); }

 private:
  Eigen::VectorXd features(const strata::Tensor<uint8_t>& rgb) const {
    strata::NoGradGuard no_grad;
    const strata::Tensor<float> tokens = ev_->encode(to_images(rgb.unsqueeze(0))).contiguous();
    Eigen::VectorXd v(tokens.numel());
    for (int64_t i = 0; i < tokens.numel(); ++i) v[i] = tokens.data()[i];
    return v;
  }

  // Trains mlp_ on the rows of Z -> centred; the last tenth of the layouts
  // (their frames are contiguous rows) is held out, and the weights of the
  // epoch with the least held-out squared error are kept.
  void fit_mlp(const Eigen::MatrixXd& Z, const Eigen::MatrixXd& centred, const BowlProbeOptions& o) {
    const Eigen::Index n = Z.rows(), f = Z.cols();
    const Eigen::Index held = (o.layouts / 10) * o.frames_per_layout, fit = n - held;
    y_scale_ = centred.topRows(fit).array().square().colwise().mean().sqrt().transpose() + 1e-8;
    strata::Generator gen(mix_seed(o.seed, 0x6D6C70ull /* "mlp" */));
    mlp_ = std::make_shared<BowlMlp>(f, o.hidden, gen);
    strata::optim::AdamW<float> opt(mlp_->parameters(), strata::optim::AdamWOptions{.lr = o.lr, .weight_decay = o.ridge});
    auto rows = [&](const Eigen::MatrixXd& m, const std::vector<Eigen::Index>& idx) {
      std::vector<float> v;
      v.reserve(idx.size() * static_cast<std::size_t>(m.cols()));
      for (Eigen::Index i : idx)
        for (Eigen::Index j = 0; j < m.cols(); ++j) v.push_back(static_cast<float>(m(i, j)));
      return strata::from_vector(v, {static_cast<int64_t>(idx.size()), static_cast<int64_t>(m.cols())});
    };
    const Eigen::MatrixXd target = centred.array().rowwise() / y_scale_.transpose().array();
    std::vector<Eigen::Index> order(static_cast<std::size_t>(fit)), val(static_cast<std::size_t>(held));
    std::iota(order.begin(), order.end(), Eigen::Index{0});
    std::iota(val.begin(), val.end(), fit);
    const strata::Tensor<float> xv = rows(Z, val), yv = rows(target, val);
    constexpr std::size_t kBatch = 256;
    double best = std::numeric_limits<double>::infinity();
    strata::nn::StateDict<float> best_weights;
    int64_t since_best = 0;
    for (int64_t epoch = 0; epoch < o.epochs && since_best < o.patience; ++epoch) {
      const uint64_t base = gen.reserve(order.size());  // Fisher-Yates from the probe's own generator
      for (std::size_t i = order.size(); i > 1; --i)
        std::swap(order[i - 1], order[std::min(i - 1, static_cast<std::size_t>(gen.uniform_at(base, i) * static_cast<double>(i)))]);
      mlp_->train();
      for (std::size_t b = 0; b < order.size(); b += kBatch) {
        const std::vector<Eigen::Index> idx(order.begin() + static_cast<std::ptrdiff_t>(b),
                                            order.begin() + static_cast<std::ptrdiff_t>(std::min(order.size(), b + kBatch)));
        const strata::Tensor<float> loss = strata::mse_loss(mlp_->forward(rows(Z, idx)), rows(target, idx));
        opt.zero_grad();
        loss.backward();
        opt.step();
      }
      mlp_->eval();
      strata::NoGradGuard no_grad;
      const double err = static_cast<double>(strata::mse_loss(mlp_->forward(xv), yv).item());
      if (err < best) {
        best = err;
        since_best = 0;
        best_weights.clear();
        for (const auto& [k, t] : mlp_->state_dict()) best_weights.emplace_back(k, t.clone());
      } else {
        ++since_best;
      }
    }
    mlp_->load_state_dict(best_weights);
    mlp_->eval();
  }

  // standardized features [p, F] -> de-standardized, centred (x, y) [p, 2]
  Eigen::MatrixXd mlp_predict(const Eigen::MatrixXd& z) const {
    strata::NoGradGuard no_grad;
    std::vector<float> v(static_cast<std::size_t>(z.size()));
    for (Eigen::Index i = 0; i < z.rows(); ++i)
      for (Eigen::Index j = 0; j < z.cols(); ++j) v[static_cast<std::size_t>(i * z.cols() + j)] = static_cast<float>(z(i, j));
    const strata::Tensor<float> y = mlp_->forward(strata::from_vector(v, {z.rows(), z.cols()})).contiguous();
    Eigen::MatrixXd out(z.rows(), 2);
    for (Eigen::Index i = 0; i < z.rows(); ++i)
      for (Eigen::Index j = 0; j < 2; ++j) out(i, j) = static_cast<double>(y.data()[i * 2 + j]) * y_scale_[j];
    return out;
  }

  // exp(−|a_i − b_j|² / (2 width²)) for the rows of a [p, F] and b [q, F].
  static Eigen::MatrixXd gaussian_kernel(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, double width) {
    const Eigen::VectorXd na = a.rowwise().squaredNorm(), nb = b.rowwise().squaredNorm();
    Eigen::MatrixXd d2 = (-2.0 * a * b.transpose()).colwise() + na;
    d2.rowwise() += nb.transpose();
    return (-d2.cwiseMax(0.0) / (2.0 * width * width)).array().exp().matrix();
  }

  std::shared_ptr<const FrameAutoencoder<float>> ev_;
  BowlProbeKind kind_ = BowlProbeKind::Linear;
  Eigen::VectorXd mean_, scale_, y_mean_;
  Eigen::MatrixXd w_;      // linear: [F, 2] weights; kernel: [n, 2] dual coefficients
  Eigen::MatrixXd train_;  // kernel: [n, F] standardized fitting features
  double width_ = 1.0;     // kernel: the Gaussian's width
  std::shared_ptr<BowlMlp> mlp_;  // mlp: the trained network (shared: copies of the probe predict alike)
  Eigen::Vector2d y_scale_ = Eigen::Vector2d::Ones();  // mlp: the targets' RMS, which it learns in units of
};

// The expert aiming for the probe's estimate from the frame it is shown.
class PerceptionCeilingPolicy : public Policy {
 public:
  PerceptionCeilingPolicy(BowlProbe probe, int64_t horizon = 16) : probe_(std::move(probe)), expert_(horizon) {}
  std::string name() const override { return "perception ceiling"; }
  strata::Tensor<float> act(const Observation& obs) override {
    if (obs.privileged == nullptr)
      throw std::runtime_error("PerceptionCeilingPolicy: needs the simulator (Observation::privileged)");
    if (!obs.rgb.defined()) throw std::runtime_error("PerceptionCeilingPolicy: needs the frame");
    Vec3 error = probe_.predict(obs.rgb) - obs.privileged->bowl_position();
    error.z() = 0.0;
    return expert_.plan(*obs.privileged, error);
  }

 private:
  BowlProbe probe_;
  ExpertChunkPolicy expert_;
};

}  // namespace geolam
