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
//           the n fitting features. Its fitting frames come from expert episodes
// of in-domain layouts whose seeds come from a stream of their own, before
// the grasp (the bowl still where it started), the gripper anywhere on its
// way; evaluation_scenes are checked to be disjoint from them.
#include <Eigen/Dense>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <set>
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

enum class BowlProbeKind { Linear, Kernel };
const char* to_string(BowlProbeKind k);
BowlProbeKind bowl_probe_kind_from_string(const std::string& s);  // "linear" | "kernel"

struct BowlProbeOptions {
  int layouts = 500;            // in-domain layouts of the fitting set
  int frames_per_layout = 4;    // frames per layout, spread over the approach
  BowlProbeKind kind = BowlProbeKind::Linear;
  double ridge = 1.0;           // linear: L2 penalty on the weights; kernel: per fitting frame (see above)
  double width_scale = 0.5;     // kernel: the Gaussian's width in median feature distances
  uint64_t seed = 0xCE11'0000;  // the layouts' seed stream
};

inline const char* to_string(BowlProbeKind k) { return k == BowlProbeKind::Kernel ? "kernel" : "linear"; }
inline BowlProbeKind bowl_probe_kind_from_string(const std::string& s) {
  if (s == "linear") return BowlProbeKind::Linear;
  if (s == "kernel") return BowlProbeKind::Kernel;
  throw std::invalid_argument("bowl probe: kind must be 'linear' or 'kernel', got '" + s + "'");
}

class BowlProbe {
 public:
  // The layout seeds of the fitting set (disjoint from evaluation_scenes: checked by fit()).
  static uint64_t layout_seed(const BowlProbeOptions& o, int i) { return mix_seed(o.seed, static_cast<uint64_t>(i)); }

  static BowlProbe fit(std::shared_ptr<const FrameAutoencoder<float>> ev, const BowlProbeOptions& o) {
    if (o.layouts < 2 || o.frames_per_layout < 1 || !(o.ridge > 0) || !(o.width_scale > 0))
      throw std::invalid_argument(
          "BowlProbe::fit: need layouts >= 2, frames_per_layout >= 1, ridge > 0 and width_scale > 0");
    std::set<uint64_t> eval;
    for (Domain d : {Domain::InDomain, Domain::OutOfDomain})
      for (const RobotScene& s : evaluation_scenes(d, 1000)) eval.insert(s.seed);
    BowlProbe p;
    p.ev_ = std::move(ev);
    std::vector<Eigen::VectorXd> xs;
    std::vector<Eigen::Vector2d> ys;
    RobotEpisodeConfig c;
    for (int i = 0; i < o.layouts; ++i) {
      const uint64_t seed = layout_seed(o, i);
      if (eval.count(seed) != 0)
        throw std::runtime_error("BowlProbe::fit: layout seed " + std::to_string(seed) + " is an evaluation scene's");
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
    const Eigen::Vector2d y = kind_ == BowlProbeKind::Linear
                                  ? Eigen::Vector2d(w_.transpose() * z + y_mean_)
                                  : Eigen::Vector2d(gaussian_kernel(z.transpose(), train_, width_).row(0) * w_ +
                                                    y_mean_.transpose())
                                        .transpose();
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
