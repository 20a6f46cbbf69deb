#pragma once
// The privileged state of the robot task: what the simulator knows and a
// camera does not have to tell. The rows that bound the comparison from above
// (the imitation ceiling, state_action_model.hpp) read it in place of the
// visual context C^t of the paper's "Transition Targets and Visual Context".
//
//   quantity           dims  source (RobotSim)
//   end effector        3    ee(), world metres
//   gripper opening     1    opening(), [0, 1]
//   bowl pose           3    bowl_position(), its base centre (the bowl never turns)
//   plate pose          3    layout().plate_position (the plate never moves or turns)
//   goal                3    goal(), where the task wants the bowl's base centre
//   task id             1    task(), 0 or 1
//   holding flag        1    holding(), 0 or 1
//
// One state row per frame, [15] in the order above; each quantity is one
// token of the state model (kStateQuantities gives the slices).
//
// Training rows come from the same demonstrations as the WAM rows. The
// feature cache holds E_v tokens, actions and proprioception, not the state,
// so the state is regenerated: every generated robot episode file records its
// generator config and seed (data/episode.hpp), run_expert_episode is a
// function of the two, and replaying its commanded actions through a RobotSim
// reproduces every frame's state. The replay is checked against the file
// (frame count, the proprioception of every frame, the actions), so a
// dataset of another generator version is refused with a sentence rather
// than paired with the wrong states.
#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/data/dataset.hpp"
#include "geolam/data/episode.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/world/robot.hpp"
#include "geolam/world/robot_sim.hpp"

namespace geolam {

struct StateQuantity {
  const char* name;
  int64_t offset, dims;
};

inline constexpr int64_t kStateDim = 15;
inline constexpr std::array<StateQuantity, 7> kStateQuantities{{{"ee", 0, 3},
                                                               {"opening", 3, 1},
                                                               {"bowl", 4, 3},
                                                               {"plate", 7, 3},
                                                               {"goal", 10, 3},
                                                               {"task", 13, 1},
                                                               {"holding", 14, 1}}};
inline constexpr auto kStateTokens = static_cast<int64_t>(kStateQuantities.size());

// The simulator's state now, into out[0 .. kStateDim).
inline void privileged_state(const RobotSim& sim, float* out) {
  const Vec3 plate = sim.layout().plate_position;
  const double v[kStateDim] = {sim.ee().x(),      sim.ee().y(),     sim.ee().z(),     sim.opening(),
                               sim.bowl_position().x(), sim.bowl_position().y(), sim.bowl_position().z(),
                               plate.x(),         plate.y(),        plate.z(),        sim.goal().x(),
                               sim.goal().y(),    sim.goal().z(),   static_cast<double>(sim.task()),
                               sim.holding() ? 1.0 : 0.0};
  for (int64_t i = 0; i < kStateDim; ++i) out[i] = static_cast<float>(v[i]);
}

// [kStateDim] of the simulator's state now.
inline strata::Tensor<float> privileged_state(const RobotSim& sim) {
  strata::Tensor<float> s(strata::Shape{kStateDim});
  privileged_state(sim, s.data());
  return s;
}

// A generated robot episode file's states, [T, kStateDim], by replaying its
// generator (see the top). `where` names the episode in errors.
inline strata::Tensor<float> privileged_states(const Episode& ep, const std::string& where) {
  if (ep.kind != EpisodeKind::Robot || !ep.proprio.defined() || !ep.actions.defined())
    throw std::runtime_error(where + ": not a robot demonstration with actions and proprioception");
  if (!ep.seed || ep.config.is_null())
    throw std::runtime_error(where + ": no generator seed/config in its metadata, so its simulator state cannot be "
                                     "regenerated (the state rows need generated demonstrations)");
  RobotEpisodeConfig cfg;
  try {
    from_json(ep.config, cfg);
  } catch (const std::exception& e) {
    throw std::runtime_error(where + ": its generator config does not parse (" + e.what() + ")");
  }
  const RobotEpisode demo = run_expert_episode(cfg, *ep.seed);
  const int64_t T = ep.num_frames();
  if (demo.frames() != T)
    throw std::runtime_error(where + ": its generator regenerates " + std::to_string(demo.frames()) +
                             " frames, the file has " + std::to_string(T) + " (another generator version?)");
  const strata::Tensor<float> q = ep.proprio.contiguous(), a = ep.actions.contiguous();
  strata::Tensor<float> out(strata::Shape{T, kStateDim});
  RobotSim sim(cfg.scene, *ep.seed);
  for (int64_t t = 0; t < T; ++t) {
    const Proprio p = sim.proprio();
    const Action& act = demo.actions[static_cast<std::size_t>(t)];
    const double arow[4] = {act.delta.x(), act.delta.y(), act.delta.z(), act.gripper};
    for (int i = 0; i < 4; ++i) {
      // Both were stored as floats of these doubles: equal within a float's rounding.
      const double tol = 1e-6 * (1.0 + std::abs(p[i]));
      if (std::abs(static_cast<double>(q.data()[t * 4 + i]) - p[i]) > tol ||
          std::abs(static_cast<double>(a.data()[t * 4 + i]) - arow[i]) > 1e-6 * (1.0 + std::abs(arow[i])))
        throw std::runtime_error(where + ": the regenerated demonstration differs from the file at frame " +
                                 std::to_string(t) + " (another generator version?)");
    }
    privileged_state(sim, out.data() + t * kStateDim);
    sim.step(act);
  }
  return out;
}

// One state tensor per cache episode ([T, kStateDim] for robot episodes,
// undefined for action-free ones), read from the dataset the cache was built
// from; the dataset's content hash must be the cache's.
inline std::vector<strata::Tensor<float>> privileged_states(const FeatureCache& cache, const std::string& dataset_dir) {
  const std::string who = "privileged states: dataset '" + dataset_dir + "'";
  const Dataset data(dataset_dir);
  if (dataset_content_hash(data) != cache.info().dataset_hash)
    throw std::runtime_error(who + " is not the one the feature cache was built from (content hash " +
                             dataset_content_hash(data) + ", the cache's " + cache.info().dataset_hash +
                             "); pass the dataset folder given to geolam_wam cache");
  std::vector<strata::Tensor<float>> out(cache.episodes().size());
  for (std::size_t e = 0; e < cache.episodes().size(); ++e) {
    const CachedEpisode& c = cache.episodes()[e];
    if (!c.is_robot()) continue;
    const std::string where = who + ", episode " + std::to_string(c.index);
    out[e] = privileged_states(data.load(c.index), where);
    if (out[e].size(0) != c.num_frames())
      throw std::runtime_error(where + ": " + std::to_string(out[e].size(0)) + " states for " +
                               std::to_string(c.num_frames()) + " cached frames");
  }
  return out;
}

}  // namespace geolam
