#pragma once
/// @file
/// Optimizer<T>: parameter groups (per-group lr and weight decay), zero_grad,
/// step, and a state dict of plain named tensors plus a small metadata struct,
/// so a checkpoint writer can store it in safetensors (tensors) and JSON
/// (metadata). Names are stable:
/// @verbatim
///   "step"                      optimizer steps taken (scalar)
///   "state.<g>.<i>.step"        updates of parameter i of group g (scalar)
///   "state.<g>.<i>.<slot>"      per-parameter buffers ("exp_avg", "momentum_buffer", ...)
/// @endverbatim
/// A parameter that never received a gradient has no "state.<g>.<i>.*" entries
/// (as in PyTorch, its buffers are created at its first update).
///
/// @code
///   auto groups = optim::param_groups_no_decay(model.named_parameters(), 0.1);
///   optim::AdamW<float> opt(groups, {.lr = 3e-4});
///   loss.backward(); opt.step(); opt.zero_grad();
/// @endcode
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "../autograd/grad_mode.hpp"
#include "../core/factories.hpp"
#include "../ops/tensor_ops.hpp"
#include "../nn/module.hpp"

namespace strata::optim {

template <class T>
using NamedTensors = nn::NamedTensors<T>;

/// An unset hyperparameter of a group: takes the optimizer's default.
inline constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();

template <class T>
struct ParamGroup {
  ParamGroup() = default;
  ParamGroup(std::vector<Tensor<T>> params_, double lr_ = kUnset, double weight_decay_ = kUnset,
             std::vector<std::string> names_ = {})
      : params(std::move(params_)), lr(lr_), weight_decay(weight_decay_), names(std::move(names_)) {}

  std::vector<Tensor<T>> params;
  double lr = kUnset;
  double weight_decay = kUnset;
  std::vector<std::string> names;  // optional; same length as params when given
};

/// The usual rule: biases and 1-D parameters (norm weights and biases) get no
/// weight decay. Group 0 is decayed, group 1 is not; an empty group is left out.
template <class T>
std::vector<ParamGroup<T>> param_groups_no_decay(const NamedTensors<T>& named, double weight_decay) {
  ParamGroup<T> decay, no_decay;
  decay.weight_decay = weight_decay;
  no_decay.weight_decay = 0.0;
  auto ends_with = [](const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  for (const auto& [name, p] : named) {
    bool skip = p.ndim() <= 1 || name == "bias" || ends_with(name, ".bias");
    ParamGroup<T>& g = skip ? no_decay : decay;
    g.params.push_back(p);
    g.names.push_back(name);
  }
  std::vector<ParamGroup<T>> out;
  if (!decay.params.empty()) out.push_back(std::move(decay));
  if (!no_decay.params.empty()) out.push_back(std::move(no_decay));
  return out;
}

struct GroupMeta {
  double lr = 0.0;
  double weight_decay = 0.0;
  int64_t num_params = 0;
  std::vector<std::string> names;
};

/// What does not belong in a tensor: exact counters and hyperparameters.
struct OptimizerMeta {
  std::string kind;  // "SGD", "Adam", "AdamW"
  int64_t step = 0;
  std::vector<GroupMeta> groups;
  std::vector<std::pair<std::string, double>> hyper;  // optimizer-wide options, for the record
};

template <class T>
struct OptimizerState {
  NamedTensors<T> tensors;  // alias the live state (as PyTorch's); clone them to keep a snapshot
  OptimizerMeta meta;
};

template <class T>
class Optimizer {
  static_assert(is_differentiable_v<T>, "Optimizer: parameters must be float or double");

 public:
  virtual ~Optimizer() = default;
  Optimizer(const Optimizer&) = delete;
  Optimizer& operator=(const Optimizer&) = delete;

  /// set_to_none (the default, as PyTorch 2) drops the gradients; otherwise they are zero-filled.
  void zero_grad(bool set_to_none = true) {
    NoGradGuard ng;
    for (auto& g : groups_)
      for (auto& p : g.params) {
        if (set_to_none) p.zero_grad();
        else if (p.grad().defined()) p.grad().zero_();
      }
  }

  /// Updates every parameter that has a gradient. All gradients are checked
  /// before any parameter changes.
  void step() {
    NoGradGuard ng;
    for (std::size_t gi = 0; gi < groups_.size(); ++gi)
      for (std::size_t i = 0; i < groups_[gi].params.size(); ++i) {
        const Tensor<T>& p = groups_[gi].params[i];
        Tensor<T> grad = p.grad();
        check<ShapeError>(!grad.defined() || grad.shape() == p.shape(), kind_, ".step: gradient of group ", gi,
                          " parameter ", i, " has shape ", grad.defined() ? grad.shape() : Shape{},
                          " but the parameter has shape ", p.shape());
      }
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) {
      auto& g = groups_[gi];
      for (std::size_t i = 0; i < g.params.size(); ++i) {
        Tensor<T> p = g.params[i];
        Tensor<T> grad = p.grad();
        if (!grad.defined()) continue;
        ParamState& s = state_[gi][i];
        if (s.slots.empty()) s.slots.resize(slot_names_.size());
        ++s.step;
        update(g, p, grad.contiguous(), s);
        p.bump_version();
      }
    }
    ++step_;
  }

  std::vector<ParamGroup<T>>& param_groups() { return groups_; }
  const std::vector<ParamGroup<T>>& param_groups() const { return groups_; }
  int64_t step_count() const { return step_; }
  const std::string& kind() const { return kind_; }

  OptimizerState<T> state_dict() const {
    OptimizerState<T> out;
    out.meta.kind = kind_;
    out.meta.step = step_;
    out.meta.hyper = hyper();
    out.tensors.emplace_back("step", full<T>(Shape{}, static_cast<T>(step_)));
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) {
      const auto& g = groups_[gi];
      out.meta.groups.push_back({g.lr, g.weight_decay, static_cast<int64_t>(g.params.size()), g.names});
      for (std::size_t i = 0; i < g.params.size(); ++i) {
        const ParamState& s = state_[gi][i];
        if (s.step == 0) continue;
        std::string prefix = "state." + std::to_string(gi) + "." + std::to_string(i) + ".";
        out.tensors.emplace_back(prefix + "step", full<T>(Shape{}, static_cast<T>(s.step)));
        for (std::size_t k = 0; k < slot_names_.size(); ++k)
          if (s.slots[k].defined()) out.tensors.emplace_back(prefix + slot_names_[k], s.slots[k].detach());
      }
    }
    return out;
  }

  /// Copies the state in (nothing aliases `st` afterwards) and restores each
  /// group's lr and weight decay. Validates everything before changing anything.
  void load_state_dict(const OptimizerState<T>& st) {
    const std::string op = kind_ + ".load_state_dict";
    check<ValueError>(st.meta.kind == kind_, op, ": the state is from a ", st.meta.kind, " optimizer");
    check<ValueError>(st.meta.groups.size() == groups_.size(), op, ": the state has ", st.meta.groups.size(),
                      " parameter groups, the optimizer has ", groups_.size());
    for (std::size_t gi = 0; gi < groups_.size(); ++gi)
      check<ValueError>(st.meta.groups[gi].num_params == static_cast<int64_t>(groups_[gi].params.size()), op,
                        ": group ", gi, " has ", st.meta.groups[gi].num_params, " parameters in the state, ",
                        groups_[gi].params.size(), " in the optimizer");
    std::map<std::string, const Tensor<T>*> given;
    for (const auto& [k, v] : st.tensors) {
      check<ValueError>(given.emplace(k, &v).second, op, ": duplicate key '", k, "'");
    }
    auto scalar_count = [&](const std::string& key) -> int64_t {
      const Tensor<T>& t = *given.at(key);
      check<ShapeError>(t.numel() == 1, op, ": '", key, "' must hold one value, got shape ", t.shape());
      double v = static_cast<double>(t.contiguous().data()[0]);
      check<ValueError>(std::isfinite(v) && v >= 0 && v == std::floor(v), op, ": '", key,
                        "' is not a count: ", v);
      // A float holds integers exactly only up to 2^24; the metadata's exact
      // count wins wherever it is the value the tensor rounds to.
      if (static_cast<T>(st.meta.step) == static_cast<T>(v)) return st.meta.step;
      return static_cast<int64_t>(v);
    };
    check<ValueError>(given.count("step") == 1, op, ": missing key 'step'");
    check<ValueError>(scalar_count("step") == st.meta.step, op, ": 'step' disagrees with the metadata step ",
                      st.meta.step);
    std::set<std::string> used{"step"};
    std::vector<std::vector<ParamState>> fresh(groups_.size());
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) {
      fresh[gi].resize(groups_[gi].params.size());
      for (std::size_t i = 0; i < groups_[gi].params.size(); ++i) {
        std::string prefix = "state." + std::to_string(gi) + "." + std::to_string(i) + ".";
        if (!given.count(prefix + "step")) continue;
        used.insert(prefix + "step");
        ParamState& s = fresh[gi][i];
        s.step = scalar_count(prefix + "step");
        check<ValueError>(s.step > 0, op, ": '", prefix, "step' is 0");
        s.slots.resize(slot_names_.size());
        const Tensor<T>& p = groups_[gi].params[i];
        for (std::size_t k = 0; k < slot_names_.size(); ++k) {
          auto it = given.find(prefix + slot_names_[k]);
          if (it == given.end()) continue;
          used.insert(it->first);
          check<ShapeError>(it->second->shape() == p.shape(), op, ": '", it->first, "' has shape ",
                            it->second->shape(), " but the parameter has shape ", p.shape());
          s.slots[k] = it->second->detach().contiguous().clone().detach();
        }
      }
    }
    for (const auto& kv : given)
      check<ValueError>(used.count(kv.first) == 1, op, ": unexpected key '", kv.first, "'");
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) {
      groups_[gi].lr = st.meta.groups[gi].lr;
      groups_[gi].weight_decay = st.meta.groups[gi].weight_decay;
    }
    state_ = std::move(fresh);
    step_ = st.meta.step;
  }

 protected:
  struct ParamState {
    int64_t step = 0;               // updates of this parameter so far (including the current one in update())
    std::vector<Tensor<T>> slots;   // one per slot name; undefined until the update creates it
  };

  Optimizer(std::string kind, std::vector<std::string> slot_names, std::vector<ParamGroup<T>> groups,
            double default_lr, double default_weight_decay)
      : kind_(std::move(kind)), slot_names_(std::move(slot_names)), groups_(std::move(groups)) {
    check<ValueError>(!groups_.empty(), kind_, ": no parameter groups given");
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) {
      auto& g = groups_[gi];
      if (std::isnan(g.lr)) g.lr = default_lr;
      if (std::isnan(g.weight_decay)) g.weight_decay = default_weight_decay;
      check<ValueError>(g.lr >= 0.0, kind_, ": group ", gi, " has a negative learning rate ", g.lr);
      check<ValueError>(g.weight_decay >= 0.0, kind_, ": group ", gi, " has a negative weight decay ",
                        g.weight_decay);
      check<ValueError>(g.names.empty() || g.names.size() == g.params.size(), kind_, ": group ", gi, " has ",
                        g.names.size(), " names for ", g.params.size(), " parameters");
      for (std::size_t i = 0; i < g.params.size(); ++i) {
        const Tensor<T>& p = g.params[i];
        check<ValueError>(p.defined(), kind_, ": group ", gi, " parameter ", i, " is an undefined tensor");
        check<ValueError>(p.is_leaf(), kind_, ": group ", gi, " parameter ", i,
                          " is not a leaf tensor (optimize the leaf, not a result computed from it)");
        check<ValueError>(p.is_contiguous(), kind_, ": group ", gi, " parameter ", i, " of shape ", p.shape(),
                          " is not contiguous; optimizers update parameters in place over their data");
      }
    }
    for (std::size_t a = 0; a < groups_.size(); ++a)
      for (std::size_t i = 0; i < groups_[a].params.size(); ++i)
        for (std::size_t b = a; b < groups_.size(); ++b)
          for (std::size_t j = (b == a ? i + 1 : 0); j < groups_[b].params.size(); ++j)
            check<ValueError>(!groups_[a].params[i].is_same(groups_[b].params[j]), kind_,
                              ": a parameter appears twice (group ", a, " index ", i, " and group ", b, " index ",
                              j, ")");
    state_.resize(groups_.size());
    for (std::size_t gi = 0; gi < groups_.size(); ++gi) state_[gi].resize(groups_[gi].params.size());
  }

  static std::vector<ParamGroup<T>> single_group(std::vector<Tensor<T>> params) {
    std::vector<ParamGroup<T>> g(1);
    g[0].params = std::move(params);
    return g;
  }

  /// One parameter's update, with grad mode off. p is contiguous; grad is a
  /// contiguous tensor of p's shape; s.step already counts this update.
  virtual void update(const ParamGroup<T>& group, Tensor<T>& p, const Tensor<T>& grad, ParamState& s) = 0;
  virtual std::vector<std::pair<std::string, double>> hyper() const = 0;

 private:
  std::string kind_;
  std::vector<std::string> slot_names_;
  std::vector<ParamGroup<T>> groups_;
  std::vector<std::vector<ParamState>> state_;
  int64_t step_ = 0;
};

}  // namespace strata::optim
