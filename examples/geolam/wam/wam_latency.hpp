#pragma once
// Inference latency per replanning step (ms, median), with the cached anchor
// vs the anchor recomputed at every Euler step: what reusing the one anchor
// pass per replan, as the paper does, saves. One replanning step is a whole
// WamPolicy::act(): E_v on the current frame, the anchor pass(es), N Euler
// steps of the Action DiT and the inverse standardization. It runs on the
// calling thread setting (strata::set_num_threads; `geolam_wam latency
// --threads 2` gives the 2-core figure).
//
// The two variants see the same observations and the same noise in
// alternation, so drift of the machine's load affects both alike; their
// chunks must agree (max_chunk_difference: caching changes no result).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/wam/wam_policy.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/robot_sim.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam {

struct LatencyReport {
  double cached_ms = 0.0;      // median ms per replanning step, one anchor pass per replan
  double recomputed_ms = 0.0;  // median ms per replanning step, an anchor pass at every Euler step
  int64_t replans = 0;         // timed replanning steps per variant
  int threads = 1;             // strata::get_num_threads() during the measurement
  int64_t euler_steps = 10;
  double max_chunk_difference = 0.0;  // max |cached − recomputed| over every chunk element
};

// A fixed set of observations: the first frame of the first n in-domain
// evaluation scenes (evaluation_scenes, so every model is timed on the same ones).
inline std::vector<Observation> latency_observations(int64_t n = 8, const FrameOptions& frames = {}) {
  if (n < 1) throw std::invalid_argument("latency_observations: n must be >= 1, got " + std::to_string(n));
  std::vector<Observation> out;
  RobotSim sim;
  for (const RobotScene& scene : evaluation_scenes(Domain::InDomain, static_cast<int>(n))) {
    sim.reset(scene.config, scene.seed);
    Observation o;
    o.rgb = render(sim.state(), frames.width, frames.height, frames.render).rgb;
    o.proprio = strata::Tensor<float>(strata::Shape{4});
    const Proprio q = sim.proprio();
    for (int i = 0; i < 4; ++i) o.proprio.data()[i] = static_cast<float>(q[i]);
    o.task = sim.task();
    out.push_back(std::move(o));  // no privileged simulator: the WAM never reads it
  }
  return out;
}

inline double median_of(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 == 1 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

// Times `repeats` passes over `observations` with each variant, after one
// untimed warm-up call each.
inline LatencyReport measure_wam_latency(const WamArtifact& artifact, std::shared_ptr<FrameAutoencoder<float>> ev,
                                         const std::vector<Observation>& observations, int64_t euler_steps = 10,
                                         int64_t repeats = 3) {
  if (observations.empty()) throw std::invalid_argument("measure_wam_latency: no observations");
  if (repeats < 1) throw std::invalid_argument("measure_wam_latency: repeats must be >= 1");
  WamPolicyOptions o;
  o.euler_steps = euler_steps;
  WamPolicy cached(artifact, ev, o);
  o.recompute_anchor = true;
  WamPolicy recomputed(artifact, ev, o);
  cached.act(observations.front());  // warm-up: first-touch allocations, caches
  recomputed.act(observations.front());
  std::vector<double> a, b;
  LatencyReport r;
  for (int64_t rep = 0; rep < repeats; ++rep) {
    cached.reset();
    recomputed.reset();
    for (const Observation& obs : observations) {
      const strata::Tensor<float> x = cached.act(obs);
      a.push_back(cached.last_ms());
      const strata::Tensor<float> y = recomputed.act(obs);
      b.push_back(recomputed.last_ms());
      for (int64_t i = 0; i < x.numel(); ++i)
        r.max_chunk_difference =
            std::max(r.max_chunk_difference, static_cast<double>(std::abs(x.data()[i] - y.data()[i])));
    }
  }
  r.cached_ms = median_of(a);
  r.recomputed_ms = median_of(b);
  r.replans = static_cast<int64_t>(a.size());
  r.threads = strata::get_num_threads();
  r.euler_steps = euler_steps;
  return r;
}

}  // namespace geolam
