#pragma once
// The state-conditioned action models: the rows that bound the comparison
// from above by giving the policy the simulator's state (privileged_state.hpp)
// instead of the frame.
//
// Flow head (StateHead::Flow), the imitation ceiling: the WAM's own Action
// DiT (action_dit.hpp, paper "Coupled Transition–Control Flow": the same
// action tokens, action encoder, positions, adaLN-Zero conditioning on τ, ℓ
// and q, the same heads, the flow-matching loss of Eq. (action_fm) and N
// Euler steps from τ = 1 to 0, without latent tokens), with the visual
// context C^t of "Transition Targets and Visual Context" replaced by a state
// context:
//   tokens    each privileged quantity (end effector, opening, bowl, plate,
//             goal, task id, holding flag) embedded by a Linear of its own
//             into one token of the Action DiT's width, plus a learned
//             embedding per token ("token_embed")
//   layers    action_depth DiT blocks over the 7 tokens, conditioned on ℓ (as
//             the Video DiT's anchor pass is on its clean time and ℓ); layer
//             i's keys and values after QK-norm are what Action-DiT layer i
//             reads, exactly where it reads C^t_i: [state-context_i ; action]
// The Action DiT is the ActionDiT class itself, configured with a context of
// 1 × 7 tokens (WamConfig::grid_h × grid_w) and latent = false.
//
// MSE head (StateHead::Mse), a diagnostic: an MLP from the standardized state
// to the standardized chunk [H, 4], trained by regression. Regression
// averages the demonstrations' open-to-close jump of the gripper command
// where a flow head samples one side of it; the pair of rows shows whether
// that matters on this task.
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/wam/action_dit.hpp"
#include "geolam/wam/flow_matching.hpp"
#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/wam_blocks.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/wam/wam_loss.hpp"
#include "geolam/world/config_json.hpp"

namespace geolam {

enum class StateHead { Flow, Mse };
inline const char* to_string(StateHead h) { return h == StateHead::Flow ? "flow" : "mse"; }
inline StateHead state_head_from_string(const std::string& s) {
  if (s == "flow") return StateHead::Flow;
  if (s == "mse") return StateHead::Mse;
  throw std::invalid_argument("state head: expected 'flow' or 'mse', got '" + s + "'");
}

struct StateModelConfig {
  std::string head = "flow";  // "flow" (the Action DiT) or "mse" (the MLP)
  // The Action DiT's architecture (wam_preset's action fields); the context
  // fields are set by action_config() whatever they are here.
  WamConfig action;
  int64_t mlp_width = 256;  // mse: hidden width
  int64_t mlp_blocks = 3;   // mse: residual GELU blocks

  StateHead kind() const { return state_head_from_string(head); }

  // The Action DiT's config: latent = false, a context of 1 × kStateTokens,
  // and Video-DiT fields mirroring the action ones (validate() ties them).
  WamConfig action_config() const {
    WamConfig c = action;
    c.latent = false;
    c.grid_h = 1;
    c.grid_w = kStateTokens;
    c.video_depth = c.action_depth;
    c.video_heads = c.action_heads;
    c.video_head_dim = c.action_head_dim;
    return c;
  }

  void validate() const {
    kind();
    action_config().validate();
    if (mlp_width < 1 || mlp_blocks < 0)
      throw std::invalid_argument("StateModelConfig: mlp_width must be >= 1 and mlp_blocks >= 0");
  }
  bool operator==(const StateModelConfig&) const = default;

  template <class Self, class Visit>
  static void fields(Self& c, Visit&& v) {
    v("head", c.head);
    v("action", c.action);
    v("mlp_width", c.mlp_width);
    v("mlp_blocks", c.mlp_blocks);
  }
};
inline void to_json(nlohmann::json& j, const StateModelConfig& c) { j = config_json::write_fields(c); }
inline void from_json(const nlohmann::json& j, StateModelConfig& c) {
  config_json::read_fields(j, c, "StateModelConfig");
  c.validate();
}

// The state context: [B, kStateDim] standardized state and ℓ -> one LayerKV
// [B, heads, kStateTokens, head_dim] per Action-DiT layer.
template <class T = float>
class StateContext : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::vector<std::shared_ptr<strata::nn::Linear<T>>> embed;  // one per quantity
  Tensor token_embed;                                         // [1, kStateTokens, width]
  std::shared_ptr<strata::nn::Embedding<T>> task_embedder;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::DiTBlock<T>, T>> blocks;

  StateContext(const WamConfig& cfg, strata::Generator& gen) : width_(cfg.action_width) {
    namespace nn = strata::nn;
    const int64_t D = cfg.action_width;
    for (const StateQuantity& q : kStateQuantities) {
      embed.push_back(this->register_module(std::string("embed_") + q.name,
                                            std::make_shared<nn::Linear<T>>(q.dims, D, gen)));
      embed.back()->reset_xavier(gen);
    }
    token_embed = this->register_parameter("token_embed", strata::randn<T>({1, kStateTokens, D}, gen) * T(0.02));
    task_embedder = this->register_module("task_embedder", std::make_shared<nn::Embedding<T>>(cfg.num_tasks, D, gen));
    nn::init::normal_(task_embedder->weight, gen, 0.0, 0.02);
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::DiTBlock<T>, T>>());
    const nn::DiTConfig bc = wam_block_config(D, cfg.action_heads, cfg.action_head_dim, cfg.mlp_ratio, cfg.qk_norm);
    for (int64_t i = 0; i < cfg.action_depth; ++i) blocks->push_back(std::make_shared<nn::DiTBlock<T>>(bc, gen));
  }

  // state: [B, kStateDim] (standardized), task: [B] -> the context, one LayerKV per layer
  AnchorContext<T> forward(const Tensor& state, const strata::Tensor<int64_t>& task) const {
    const int64_t B = state.defined() && state.ndim() >= 1 ? state.size(0) : 0;
    wam_detail::require_shape(state, strata::Shape{B, kStateDim}, "StateContext", "the standardized state");
    std::vector<Tensor> tokens;
    for (std::size_t k = 0; k < kStateQuantities.size(); ++k) {
      const StateQuantity& q = kStateQuantities[k];
      tokens.push_back(embed[k]->forward(state.slice(1, q.offset, q.offset + q.dims)).reshape({B, 1, width_}));
    }
    Tensor x = strata::add(strata::cat(tokens, 1), token_embed);
    const Tensor c = task_embedder->forward(task);
    AnchorContext<T> ctx;
    for (const auto& blk : *blocks) {
      auto r = blk->forward_kv(x, c);
      x = r.x;
      ctx.layers.push_back(r.own);
    }
    return ctx;  // as the anchor pass: the last layer's output feeds nothing, only its keys/values are read
  }

 private:
  int64_t width_;
};

// The MSE diagnostic: [B, kStateDim] -> [B, H, action_dim], residual GELU blocks.
template <class T = float>
class StateMlp : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<strata::nn::Linear<T>> input, output;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::MLP<T>, T>> blocks;

  StateMlp(const StateModelConfig& cfg, strata::Generator& gen)
      : horizon_(cfg.action.horizon), action_dim_(cfg.action.action_dim) {
    namespace nn = strata::nn;
    const int64_t W = cfg.mlp_width;
    input = this->register_module("input", std::make_shared<nn::Linear<T>>(kStateDim, W, gen));
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::MLP<T>, T>>());
    for (int64_t i = 0; i < cfg.mlp_blocks; ++i)
      blocks->push_back(std::make_shared<nn::MLP<T>>(W, W, gen, nn::MLPActivation::gelu_tanh, W));
    output = this->register_module("output", std::make_shared<nn::Linear<T>>(W, horizon_ * action_dim_, gen));
  }
  Tensor forward(const Tensor& state) const {
    const int64_t B = state.size(0);
    Tensor h = strata::gelu(input->forward(state), strata::GeluApprox::tanh);
    for (const auto& b : *blocks) h = strata::add(h, b->forward(h));
    return output->forward(h).reshape({B, horizon_, action_dim_});
  }

 private:
  int64_t horizon_, action_dim_;
};

// One batch of the state models, standardized: the clean chunk and, for the
// flow head, its noised version at τ (Eq. (action_fm)).
template <class T = float>
struct StateBatch {
  strata::Tensor<T> state;        // [B, kStateDim]
  strata::Tensor<int64_t> task;   // [B]
  strata::Tensor<T> q;            // [B, proprio_dim]
  strata::Tensor<T> x_act;        // [B, H, 4] clean, padded rows included
  strata::Tensor<T> action_mask;  // [B, H]
  strata::Tensor<T> tau;          // [B]
  strata::Tensor<T> x_tau;        // [B, H, 4] (1 − τ)·x + τ·ε
  strata::Tensor<T> u_act;        // [B, H, 4] ε − x
};

template <class T = float>
class StateActionModel : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;
  std::shared_ptr<StateContext<T>> context;  // flow only
  std::shared_ptr<ActionDiT<T>> action;      // flow only
  std::shared_ptr<StateMlp<T>> mlp;          // mse only

  // The config kept (and saved with the artifact) has action = action_config().
  StateActionModel(const StateModelConfig& cfg, strata::Generator& gen) : cfg_(cfg) {
    cfg_.validate();
    cfg_.action = cfg_.action_config();
    if (cfg_.kind() == StateHead::Flow) {
      const WamConfig a = cfg_.action_config();
      context = this->register_module("state_context", std::make_shared<StateContext<T>>(a, gen));
      action = this->register_module("action_dit", std::make_shared<ActionDiT<T>>(a, gen));
    } else {
      mlp = this->register_module("mlp", std::make_shared<StateMlp<T>>(cfg_, gen));
    }
  }

  // The training loss: the flow head's L_act (masked MSE of û_act against
  // u_act, "over valid tokens"), or the MLP's masked MSE against the clean chunk.
  Tensor loss(const StateBatch<T>& b) const {
    if (mlp) return masked_mse(mlp->forward(b.state), b.x_act, b.action_mask);
    const AnchorContext<T> ctx = context->forward(b.state, b.task);
    return masked_mse(action->forward(ctx, Tensor{}, b.x_tau, b.tau, b.task, b.q).u_act, b.u_act, b.action_mask);
  }

  // The standardized chunk [B, H, 4]: the flow head integrates from eps_act
  // (τ = 1) with `steps` Euler steps on a context computed once; the MLP
  // ignores eps_act and steps.
  Tensor sample(const Tensor& state, const strata::Tensor<int64_t>& task, const Tensor& q, const Tensor& eps_act,
                int64_t steps) const {
    strata::NoGradGuard no_grad;
    if (mlp) return mlp->forward(state);
    const int64_t B = state.size(0);
    const AnchorContext<T> ctx = context->forward(state, task);
    return euler_integrate(eps_act, steps, [&](const Tensor& x, double tau) {
      const Tensor t = strata::full<T>(strata::Shape{B}, static_cast<T>(tau));
      return action->forward(ctx, Tensor{}, x, t, task, q).u_act;
    });
  }

  const StateModelConfig& config() const { return cfg_; }

 private:
  StateModelConfig cfg_;
};

}  // namespace geolam
