#pragma once
// Two figures: a PNG of a rollout (frames with the executed chunk drawn) and
// one of decoded one-step estimates of the future latents
// (x̂ = V_{+,s} − s·û_vid):
//
// (a) save_rollout_strip: one closed-loop trial through the evaluation
//     harness (world/rollout.hpp); at every replan the frame is rendered
//     again at a larger size and the chunk is drawn on it by projecting the
//     end-effector path with the scene's camera (render.hpp's project()):
//     the path is simulated on a copy of the simulator, so the drawn
//     executed prefix (yellow) is exactly what the harness then executes;
//     the rest of the chunk, planned but not executed, is drawn in cyan.
//     The last cell is the final state of the trial.
// (b) save_one_step_estimates: per held-out clip, the anchor, and for each
//     future frame the true future and the one-step estimate x̂ at a chosen
//     s (the straight path's x = x_s − s·u, from "V_{+,s} = (1−s)V_+ + sε_v
//     [...] target velocity u_vid = ε_v − V_+"), each
//     inverse-standardized and decoded by E_v's decoder: the only place the
//     decoder is used ("The frozen video decoder is used only for
//     qualitative visualization").
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train/image.hpp>

#include "geolam/data/standardizer.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/world_action_model.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/robot_sim.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam {

// ---------------------------------------------------------------- (a) rollout strip

struct RolloutStripOptions {
  int frame_size = 128;      // pixels of each drawn frame (rendered again from the simulator's state)
  int64_t max_frames = 16;   // replans shown (all when fewer; else evenly spaced, first and last kept), plus the final state
  int64_t per_row = 8;       // cells per row of the PNG
  int64_t execute = 5;       // the harness's executed prefix
  int64_t max_steps = 200;
  FrameOptions frames;       // what the policy sees
};

namespace wam_visualize_detail {

using Rgb = std::array<uint8_t, 3>;

// A 2x2 dot at pixel (x, y) of img [H, W, 3], clipped to the image.
inline void dot(strata::Tensor<uint8_t>& img, double x, double y, const Rgb& c) {
  const int64_t H = img.size(0), W = img.size(1);
  for (int64_t dy = 0; dy < 2; ++dy)
    for (int64_t dx = 0; dx < 2; ++dx) {
      const auto px = static_cast<int64_t>(std::floor(x)) + dx - 1, py = static_cast<int64_t>(std::floor(y)) + dy - 1;
      if (px < 0 || py < 0 || px >= W || py >= H) continue;
      std::copy(c.begin(), c.end(), img.data() + (py * W + px) * 3);
    }
}

inline void line(strata::Tensor<uint8_t>& img, std::pair<double, double> a, std::pair<double, double> b,
                 const Rgb& c) {
  const double n = std::ceil(std::max(std::abs(b.first - a.first), std::abs(b.second - a.second)));
  for (double i = 0; i <= n; ++i) {
    const double t = n > 0 ? i / n : 0.0;
    dot(img, a.first + t * (b.first - a.first), a.second + t * (b.second - a.second), c);
  }
}

// World points -> pixels of a size x size frame of `camera` (points behind the camera dropped).
inline std::vector<std::pair<double, double>> to_pixels(const Camera& camera, const std::vector<Vec3>& pts, int size) {
  std::vector<std::pair<double, double>> out;
  for (const Vec3& p : pts) {
    double u = 0, v = 0;
    if (project(camera, p, &u, &v, nullptr)) out.emplace_back(u * size, v * size);
  }
  return out;
}

inline void polyline(strata::Tensor<uint8_t>& img, const std::vector<std::pair<double, double>>& p, const Rgb& c) {
  for (std::size_t i = 1; i < p.size(); ++i) line(img, p[i - 1], p[i], c);
}

// Wraps the evaluated policy: records, at each replan, the frame and the chunk's end-effector path.
class RecordingPolicy : public Policy {
 public:
  struct Replan {
    strata::Tensor<uint8_t> rgb;       // [S, S, 3]
    std::vector<Vec3> executed, rest;  // end-effector path: start + executed prefix; then the unexecuted rest
    Camera camera;
  };

  RecordingPolicy(Policy& inner, const RolloutStripOptions& o) : inner_(inner), o_(o) {}
  std::string name() const override { return inner_.name(); }
  void reset() override { inner_.reset(); }
  bool wants_frames() const override { return inner_.wants_frames(); }

  strata::Tensor<float> act(const Observation& obs) override {
    strata::Tensor<float> chunk = inner_.act(obs);
    if (obs.privileged == nullptr)
      throw std::runtime_error("save_rollout_strip: the harness gave no simulator to draw the path with");
    const strata::Tensor<float> c = chunk.contiguous();
    if (c.ndim() != 2 || c.size(1) != 4) return chunk;  // the harness reports the bad chunk
    RobotSim plan = *obs.privileged;
    Replan r;
    const SceneState state = plan.state();
    r.rgb = render(state, o_.frame_size, o_.frame_size).rgb;
    r.camera = state.camera;
    r.executed.push_back(plan.ee());
    for (int64_t h = 0; h < c.size(0); ++h) {
      const Action a = action_from_row(c.data() + 4 * h);
      if (h < o_.execute) executed_.push_back(a);
      plan.step(a);
      (h < o_.execute ? r.executed : r.rest).push_back(plan.ee());
    }
    if (!r.rest.empty()) r.rest.insert(r.rest.begin(), r.executed.back());
    replans_.push_back(std::move(r));
    return chunk;
  }

  const std::vector<Replan>& replans() const { return replans_; }
  const std::vector<Action>& executed() const { return executed_; }

 private:
  Policy& inner_;
  RolloutStripOptions o_;
  std::vector<Replan> replans_;
  std::vector<Action> executed_;  // every executed action, in order (the last prefix may be cut by success)
};

}  // namespace wam_visualize_detail

// Runs `policy` on `scene` once and writes the strip to `path`; returns the trial.
inline TrialResult save_rollout_strip(const std::string& path, Policy& policy, const RobotScene& scene,
                                      const RolloutStripOptions& o = {}) {
  namespace d = wam_visualize_detail;
  if (o.frame_size < 8 || o.max_frames < 1 || o.per_row < 1)
    throw std::invalid_argument("save_rollout_strip: frame_size must be >= 8, max_frames and per_row >= 1");
  d::RecordingPolicy rec(policy, o);
  const EvalResult r = evaluate(rec, {scene}, o.execute, o.max_steps, o.frames);
  const TrialResult& trial = r.trials.front();
  const auto& replans = rec.replans();
  std::vector<std::size_t> shown;
  const auto n = static_cast<int64_t>(replans.size());
  const int64_t k = std::min<int64_t>(n, o.max_frames);
  for (int64_t i = 0; i < k; ++i)
    shown.push_back(static_cast<std::size_t>(k == 1 ? 0 : i * (n - 1) / (k - 1)));
  std::vector<strata::Tensor<uint8_t>> cells;
  for (std::size_t i : shown) {
    strata::Tensor<uint8_t> img = replans[i].rgb.contiguous();
    d::polyline(img, d::to_pixels(replans[i].camera, replans[i].rest, o.frame_size), {60, 220, 255});
    const auto ex = d::to_pixels(replans[i].camera, replans[i].executed, o.frame_size);
    d::polyline(img, ex, {255, 220, 0});
    if (!ex.empty()) d::dot(img, ex.front().first, ex.front().second, {255, 40, 40});  // where the replan starts
    cells.push_back(img.unsqueeze(0));
  }
  // The final state: replay the executed actions up to where the trial stopped.
  RobotSim sim(scene.config, scene.seed);
  for (const Action& a : rec.executed()) {
    if (sim.steps() >= trial.steps) break;
    sim.step(a);
  }
  cells.push_back(render(sim.state(), o.frame_size, o.frame_size).rgb.unsqueeze(0));
  const strata::Tensor<uint8_t> batch = strata::cat(cells, 0);  // [k + 1, S, S, 3]
  strata::train::save_image_grid(path, batch, {.nrow = o.per_row, .padding = 2, .pad_value = 255});
  return trial;
}

// ---------------------------------------------------------------- (b) decoded one-step estimates

struct OneStepEstimates {
  double s = 0.5;
  int64_t samples = 0;
  std::vector<double> token_mse;  // per future frame: mean (x̂ − V_+)² in standardized token units
  std::vector<double> noisy_mse;  // the same for the noisy input V_{+,s} itself (what x̂ should improve on)
};

// v0 [B, Nv, Cv] and v_plus [B, T, Nv, Cv] standardized (as WamBatch holds
// them), task [B]. Draws ε_v from `seed`, forms V_{+,s}, runs the joint
// Video-DiT pass and writes B rows of
//   anchor | true I_{+,1} | x̂_1 | true I_{+,2} | x̂_2 | ...
// (every image decoded by E_v after inverse standardization).
inline OneStepEstimates save_one_step_estimates(const std::string& path, const WorldActionModel<float>& model,
                                                const Standardizer<float>& video_stats,
                                                const FrameAutoencoder<float>& ev, const strata::Tensor<float>& v0,
                                                const strata::Tensor<float>& v_plus,
                                                const strata::Tensor<int64_t>& task, double s = 0.5,
                                                uint64_t seed = 0) {
  if (!(s > 0.0 && s <= 1.0)) throw std::invalid_argument("save_one_step_estimates: s must be in (0, 1]");
  if (!v_plus.defined() || v_plus.ndim() != 4)
    throw std::invalid_argument("save_one_step_estimates: expected the future tokens [B, T, Nv, Cv]");
  strata::NoGradGuard no_grad;
  const int64_t B = v_plus.size(0), Tf = v_plus.size(1), Nv = v_plus.size(2), Cv = v_plus.size(3);
  strata::Generator gen(seed);
  const strata::Tensor<float> eps = strata::randn<float>(v_plus.shape(), gen);
  const strata::Tensor<float> sb = strata::full<float>(strata::Shape{B}, static_cast<float>(s));
  const strata::Tensor<float> v_s = flow_interpolate(v_plus, eps, sb);           // V_{+,s}
  const strata::Tensor<float> u = model.video->forward(v0, v_s, sb, task).u_vid;  // û_vid
  const strata::Tensor<float> x_hat = (v_s - static_cast<float>(s) * u).contiguous();  // [B, T, Nv, Cv]
  OneStepEstimates out;
  out.s = s;
  out.samples = B;
  const strata::Tensor<float> vp = v_plus.contiguous(), vs = v_s.contiguous();
  for (int64_t f = 0; f < Tf; ++f) {
    double e = 0, en = 0;
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < Nv * Cv; ++i) {
        const int64_t j = (b * Tf + f) * Nv * Cv + i;
        e += std::pow(static_cast<double>(x_hat.data()[j] - vp.data()[j]), 2);
        en += std::pow(static_cast<double>(vs.data()[j] - vp.data()[j]), 2);
      }
    out.token_mse.push_back(e / static_cast<double>(B * Nv * Cv));
    out.noisy_mse.push_back(en / static_cast<double>(B * Nv * Cv));
  }
  // Tokens [N, Nv, Cv] standardized -> images [N, S, S, 3]
  auto decode = [&](const strata::Tensor<float>& tokens) {
    return ev.decode(video_stats.inverse_transform(tokens.reshape({-1, Nv, Cv}))).permute({0, 2, 3, 1}).contiguous();
  };
  const strata::Tensor<float> anchor = decode(v0), truth = decode(vp), est = decode(x_hat);  // [B(·T), S, S, 3]
  std::vector<strata::Tensor<float>> cells;
  for (int64_t b = 0; b < B; ++b) {
    cells.push_back(anchor.narrow(0, b, 1));
    for (int64_t f = 0; f < Tf; ++f) {
      cells.push_back(truth.narrow(0, b * Tf + f, 1));
      cells.push_back(est.narrow(0, b * Tf + f, 1));
    }
  }
  strata::train::save_image_grid(path, strata::cat(cells, 0), {.nrow = 1 + 2 * Tf, .padding = 2, .pad_value = 255});
  return out;
}

// The same from a batch of held-out clips (WamClipSource::batch).
inline OneStepEstimates save_one_step_estimates(const std::string& path, const WorldActionModel<float>& model,
                                                const Standardizer<float>& video_stats,
                                                const FrameAutoencoder<float>& ev, const WamBatch& batch,
                                                double s = 0.5, uint64_t seed = 0) {
  return save_one_step_estimates(path, model, video_stats, ev, batch.inputs.v0, batch.v_plus, batch.inputs.task, s,
                                 seed);
}

}  // namespace geolam
