#pragma once
/// @file
/// EMA<T>: an exponential moving average of a module's parameters, for
/// evaluation with smoothed weights.
/// @verbatim
///   shadow = d * shadow + (1 - d) * param,   d = min(decay, (1 + n) / (10 + n))
/// @endverbatim
/// where n counts the updates before this one (the warm-up keeps early,
/// mostly random weights from dominating; warmup = false uses d = decay).
///
/// @code
///   optim::EMA<float> ema(model, 0.999);
///   for (...) { ...; opt.step(); ema.update(model); }
///   { auto guard = ema.swap_into(model); evaluate(model); }  // originals back here
/// @endcode
#include <algorithm>
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "../autograd/grad_mode.hpp"
#include "../core/parallel.hpp"
#include "../ops/tensor_ops.hpp"
#include "../nn/module.hpp"

namespace strata::optim {

struct EMAState {
  int64_t num_updates = 0;
  double decay = 0.0;
};

template <class T>
class EMA {
  static_assert(is_differentiable_v<T>, "EMA: parameters must be float or double");

 public:
  /// The shadow starts as a copy of the module's parameters.
  EMA(const nn::Module<T>& module, double decay, bool warmup = true) : decay_(decay), warmup_(warmup) {
    check<ValueError>(decay >= 0.0 && decay <= 1.0, "EMA: decay must be in [0, 1], got ", decay);
    NoGradGuard ng;
    for (const auto& [name, p] : module.named_parameters()) {
      check<ValueError>(p.is_contiguous(), "EMA: parameter '", name, "' is not contiguous");
      shadow_.emplace_back(name, p.detach().clone().detach());
    }
  }

  /// The decay the next update will use.
  double current_decay() const {
    if (!warmup_) return decay_;
    double n = static_cast<double>(updates_);
    return std::min(decay_, (1.0 + n) / (10.0 + n));
  }

  void update(const nn::Module<T>& module) {
    check<ValueError>(!swapped_, "EMA.update: the EMA weights are swapped into a module; update after the guard ends");
    auto params = matched(module, "EMA.update");
    NoGradGuard ng;
    const double d = current_decay();
    const T keep = static_cast<T>(d), take = static_cast<T>(1.0 - d);
    for (std::size_t k = 0; k < params.size(); ++k) {
      T* s = shadow_[k].second.data();
      const T* p = params[k].data();
      int64_t n = params[k].numel();
      parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
        for (int64_t i = lo; i < hi; ++i) s[i] = keep * s[i] + take * p[i];
      });
      shadow_[k].second.bump_version();
    }
    ++updates_;
  }

  /// Overwrites the module's parameters with the EMA weights.
  void copy_to(const nn::Module<T>& module) const {
    check<ValueError>(!swapped_, "EMA.copy_to: the EMA weights are swapped into a module");
    auto params = matched(module, "EMA.copy_to");
    NoGradGuard ng;
    for (std::size_t k = 0; k < params.size(); ++k) {
      std::copy_n(shadow_[k].second.data(), params[k].numel(), params[k].data());
      params[k].bump_version();
    }
  }

  /// Puts the EMA weights into the module until the guard is destroyed, then
  /// the module's own weights come back (exactly: the values are swapped, not
  /// recomputed). Do not step an optimizer on the module meanwhile.
  class SwapGuard {
   public:
    SwapGuard(SwapGuard&& o) noexcept : ema_(std::exchange(o.ema_, nullptr)), params_(std::move(o.params_)) {}
    SwapGuard& operator=(SwapGuard&&) = delete;
    SwapGuard(const SwapGuard&) = delete;
    SwapGuard& operator=(const SwapGuard&) = delete;
    ~SwapGuard() { restore(); }
    /// Restores early (the destructor then does nothing).
    void restore() noexcept {
      if (!ema_) return;
      ema_->swap_values(params_);
      ema_->swapped_ = false;
      ema_ = nullptr;
    }

   private:
    friend class EMA;
    SwapGuard(EMA* ema, std::vector<Tensor<T>> params) : ema_(ema), params_(std::move(params)) {
      ema_->swap_values(params_);
      ema_->swapped_ = true;
    }
    EMA* ema_;
    std::vector<Tensor<T>> params_;
  };

  [[nodiscard]] SwapGuard swap_into(const nn::Module<T>& module) {
    check<ValueError>(!swapped_, "EMA.swap_into: the EMA weights are already swapped into a module");
    return SwapGuard(this, matched(module, "EMA.swap_into"));
  }

  int64_t num_updates() const { return updates_; }
  double decay() const { return decay_; }
  /// The shadow weights under the module's parameter names (live handles).
  const nn::NamedTensors<T>& shadow() const { return shadow_; }

  /// Tensors "shadow.<parameter name>"; the count and decay in EMAState.
  std::pair<nn::NamedTensors<T>, EMAState> state_dict() const {
    check<ValueError>(!swapped_, "EMA.state_dict: the EMA weights are swapped into a module");
    nn::NamedTensors<T> out;
    for (const auto& [n, s] : shadow_) out.emplace_back("shadow." + n, s.detach());
    return {out, EMAState{updates_, decay_}};
  }
  void load_state_dict(const nn::NamedTensors<T>& tensors, const EMAState& st) {
    check<ValueError>(!swapped_, "EMA.load_state_dict: the EMA weights are swapped into a module");
    check<ValueError>(st.num_updates >= 0, "EMA.load_state_dict: negative update count ", st.num_updates);
    std::map<std::string, const Tensor<T>*> given;
    for (const auto& [k, v] : tensors) given[k] = &v;
    check<ValueError>(given.size() == shadow_.size(), "EMA.load_state_dict: ", given.size(),
                      " tensors given for ", shadow_.size(), " parameters");
    for (const auto& [n, s] : shadow_) {
      auto it = given.find("shadow." + n);
      check<ValueError>(it != given.end(), "EMA.load_state_dict: missing key 'shadow.", n, "'");
      check<ShapeError>(it->second->shape() == s.shape(), "EMA.load_state_dict: 'shadow.", n, "' has shape ",
                        it->second->shape(), " but the parameter has shape ", s.shape());
    }
    NoGradGuard ng;
    for (auto& [n, s] : shadow_) s.copy_(*given.at("shadow." + n));
    updates_ = st.num_updates;
    decay_ = st.decay;
  }

 private:
  // The module's parameters in shadow order, checked against the shadow.
  std::vector<Tensor<T>> matched(const nn::Module<T>& module, const char* op) const {
    auto named = module.named_parameters();
    check<ValueError>(named.size() == shadow_.size(), op, ": the module has ", named.size(),
                      " parameters, the EMA tracks ", shadow_.size());
    std::vector<Tensor<T>> out;
    for (std::size_t k = 0; k < named.size(); ++k) {
      const auto& [name, p] = named[k];
      check<ValueError>(name == shadow_[k].first, op, ": parameter ", k, " is '", name, "' in the module but '",
                        shadow_[k].first, "' in the EMA");
      check<ShapeError>(p.shape() == shadow_[k].second.shape(), op, ": '", name, "' has shape ", p.shape(),
                        " in the module but ", shadow_[k].second.shape(), " in the EMA");
      check<ValueError>(p.is_contiguous(), op, ": parameter '", name, "' is not contiguous");
      out.push_back(p);
    }
    return out;
  }
  void swap_values(std::vector<Tensor<T>>& params) noexcept {
    for (std::size_t k = 0; k < params.size(); ++k) {
      T* p = params[k].data();
      std::swap_ranges(p, p + params[k].numel(), shadow_[k].second.data());
      params[k].bump_version();
      shadow_[k].second.bump_version();
    }
  }

  nn::NamedTensors<T> shadow_;
  double decay_;
  bool warmup_;
  int64_t updates_ = 0;
  bool swapped_ = false;
};

}  // namespace strata::optim
