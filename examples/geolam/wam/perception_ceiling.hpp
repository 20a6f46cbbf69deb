#pragma once
// The perception ceiling: the scripted expert aiming for the bowl where a
// ridge-regression probe reads it from the current frame's E_v tokens. The
// probe learns where the bowl is from frames of layouts of its own (never
// from the demonstrations' actions), and control is the expert's, so the
// row bounds what a policy reading the same tokens could reach: if it falls
// short, perception (E_v, the frames) and not control is what limits it.
//
// The probe: tokens [N, C] flattened, standardized per feature with the
// fitting set's statistics, then a linear map with an L2 penalty to the
// bowl's base centre (x, y). Its fitting frames come from expert episodes
// of in-domain layouts whose seeds come from a stream of their own, before
// the grasp (the bowl still where it started), the gripper anywhere on its
// way; evaluation_scenes are checked to be disjoint from them.
#include <Eigen/Dense>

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

struct BowlProbeOptions {
  int layouts = 500;            // in-domain layouts of the fitting set
  int frames_per_layout = 4;    // frames per layout, spread over the approach
  double ridge = 1.0;           // L2 penalty on the standardized features
  uint64_t seed = 0xCE11'0000;  // the layouts' seed stream
};

class BowlProbe {
 public:
  // The layout seeds of the fitting set (disjoint from evaluation_scenes: checked by fit()).
  static uint64_t layout_seed(const BowlProbeOptions& o, int i) { return mix_seed(o.seed, static_cast<uint64_t>(i)); }

  static BowlProbe fit(std::shared_ptr<const FrameAutoencoder<float>> ev, const BowlProbeOptions& o) {
    if (o.layouts < 2 || o.frames_per_layout < 1 || !(o.ridge > 0))
      throw std::invalid_argument("BowlProbe::fit: need layouts >= 2, frames_per_layout >= 1 and ridge > 0");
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
    const Eigen::MatrixXd A = Z.transpose() * Z + o.ridge * Eigen::MatrixXd::Identity(f, f);
    p.w_ = A.ldlt().solve(Z.transpose() * (Y.rowwise() - p.y_mean_.transpose()));
    return p;
  }

  // The bowl's base centre read from one frame [S, S, 3] (z = 0: it starts on the table).
  Vec3 predict(const strata::Tensor<uint8_t>& rgb) const {
    const Eigen::VectorXd z = ((features(rgb) - mean_).array() / scale_.array()).matrix();
    const Eigen::Vector2d y = w_.transpose() * z + y_mean_;
    return Vec3(y.x(), y.y(), 0.0);
  }

  int size() const { return static_cast<int>(ev_->config().image_size); }

 private:
  Eigen::VectorXd features(const strata::Tensor<uint8_t>& rgb) const {
    strata::NoGradGuard no_grad;
    const strata::Tensor<float> tokens = ev_->encode(to_images(rgb.unsqueeze(0))).contiguous();
    Eigen::VectorXd v(tokens.numel());
    for (int64_t i = 0; i < tokens.numel(); ++i) v[i] = tokens.data()[i];
    return v;
  }

  std::shared_ptr<const FrameAutoencoder<float>> ev_;
  Eigen::VectorXd mean_, scale_, y_mean_;
  Eigen::MatrixXd w_;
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
