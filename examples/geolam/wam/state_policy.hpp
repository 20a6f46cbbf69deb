#pragma once
// A state-conditioned model (state_action_model.hpp) as a closed-loop policy:
// at each replan it reads the simulator's state (Observation::privileged,
// privileged_state.hpp), standardizes it with the training statistics,
// samples the chunk (the flow head with N Euler steps from τ = 1 to 0 as
// WamPolicy does; the MLP in one pass), inverse-standardizes it, and the
// harness executes its first `execute` steps (world/rollout.hpp). It never
// looks at frames. The τ = 1 noise of replan r is drawn from
// Generator(mix_seed(seed, r)), r counted from reset(), as WamPolicy's.
#include <cstdint>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>

#include <strata/strata.hpp>

#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/state_artifact.hpp"
#include "geolam/world/robot_scene.hpp"
#include "geolam/world/rollout.hpp"

namespace geolam {

struct StatePolicyOptions {
  int64_t euler_steps = 10;  // N (flow head)
  uint64_t seed = 0;         // of the τ = 1 noise
};

class StatePolicy : public Policy {
 public:
  StatePolicy(StateArtifact artifact, StatePolicyOptions options = {})
      : artifact_(std::move(artifact)), options_(options) {
    if (!artifact_.model) throw std::invalid_argument("StatePolicy: the artifact holds no model");
    if (options_.euler_steps < 1)
      throw std::invalid_argument("StatePolicy: euler_steps must be >= 1, got " + std::to_string(options_.euler_steps));
    artifact_.model->eval();
  }

  std::string name() const override {
    auto it = artifact_.metadata.find("row");
    return it != artifact_.metadata.end() && !it->second.empty() ? it->second
                                                                 : std::string("state-") + artifact_.model->config().head;
  }
  void reset() override { replans_ = 0; }
  bool wants_frames() const override { return false; }

  // The standardized model inputs of one observation: state [1, kStateDim], q [1, 4], ℓ [1].
  struct Inputs {
    strata::Tensor<float> state, q;
    strata::Tensor<int64_t> task;
  };
  Inputs inputs(const Observation& obs) const {
    if (obs.privileged == nullptr)
      throw std::runtime_error("StatePolicy: needs the simulator's state (Observation::privileged)");
    const WamConfig& c = artifact_.model->config().action;
    if (!obs.proprio.defined() || obs.proprio.numel() != c.proprio_dim)
      throw std::invalid_argument("StatePolicy::act: expected proprioception [" + std::to_string(c.proprio_dim) + "]");
    if (obs.task < 0 || obs.task >= c.num_tasks)
      throw std::invalid_argument("StatePolicy::act: task " + std::to_string(obs.task) + " outside [0, " +
                                  std::to_string(c.num_tasks) + ")");
    const StateStandardization& st = artifact_.stats;
    return {st.state.transform(privileged_state(*obs.privileged).reshape({1, kStateDim})).contiguous(),
            st.proprio.transform(obs.proprio.reshape({1, c.proprio_dim})).contiguous(),
            strata::from_vector<int64_t>({static_cast<int64_t>(obs.task)}, {1})};
  }

  // [H, 4] in real units: dx, dy, dz (world, metres), gripper command.
  strata::Tensor<float> act(const Observation& obs) override {
    strata::NoGradGuard no_grad;
    const WamConfig& c = artifact_.model->config().action;
    const Inputs in = inputs(obs);
    strata::Generator gen(mix_seed(options_.seed, static_cast<uint64_t>(replans_)));
    const strata::Tensor<float> eps = strata::randn<float>({1, c.horizon, c.action_dim}, gen);
    const strata::Tensor<float> x = artifact_.model->sample(in.state, in.task, in.q, eps, options_.euler_steps);
    ++replans_;
    return artifact_.stats.action.inverse_transform(x).select(0, 0).contiguous();
  }

  const StateArtifact& artifact() const { return artifact_; }
  int64_t replans() const { return replans_; }

 private:
  StateArtifact artifact_;
  StatePolicyOptions options_;
  int64_t replans_ = 0;
};

inline std::unique_ptr<StatePolicy> load_state_policy(const std::string& path, StatePolicyOptions options = {}) {
  if (!std::filesystem::is_regular_file(path))
    throw std::runtime_error("load_state_policy: no state-policy artifact at '" + path +
                             "' (train_state_policy writes <run>/state.safetensors)");
  return std::make_unique<StatePolicy>(load_state_artifact(path), options);
}

}  // namespace geolam
