#pragma once
/// @file
/// nn::Module: a named registry of parameters, buffers and submodules, with
/// PyTorch's habits: dotted names ("blocks.0.attn.qkv.weight"), train()/eval(),
/// state_dict()/load_state_dict(), and freeze() — a frozen module's parameters
/// take no gradient, but gradient still flows through the module to its inputs.
///
/// @code
///   struct Affine : strata::nn::Module<float> {
///     Tensor<float> w, b;
///     Affine(int64_t n) {
///       w = register_parameter("weight", strata::ones<float>({n}));
///       b = register_parameter("bias", strata::zeros<float>({n}));
///     }
///     Tensor<float> forward(const Tensor<float>& x) const { return x * w + b; }
///   };
/// @endcode
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "../autograd/grad_mode.hpp"
#include "../ops/tensor_ops.hpp"

namespace strata::nn {

template <class T>
using NamedTensors = std::vector<std::pair<std::string, Tensor<T>>>;

/// Ordered name -> tensor, as PyTorch's state_dict.
template <class T>
using StateDict = NamedTensors<T>;

template <class T = float>
class Module {
 public:
  Module() = default;
  Module(const Module&) = delete;  // a module owns its parameters; share it by pointer
  Module& operator=(const Module&) = delete;
  virtual ~Module() = default;

  // ---- registration (returns a handle to the same tensor, for a member field)
  Tensor<T> register_parameter(const std::string& name, Tensor<T> p) {
    check_name(name);
    p = p.detach();  // a fresh leaf over the same storage
    p.requires_grad_(!frozen_);
    params_.emplace_back(name, p);
    return p;
  }
  Tensor<T> register_buffer(const std::string& name, Tensor<T> b) {
    check_name(name);
    buffers_.emplace_back(name, b.detach());
    return buffers_.back().second;
  }
  template <class M>
  std::shared_ptr<M> register_module(const std::string& name, std::shared_ptr<M> m) {
    check_name(name);
    check(m != nullptr, "register_module: module '", name, "' is null");
    children_.emplace_back(name, m);
    return m;
  }

  // ---- traversal
  NamedTensors<T> named_parameters(bool recurse = true) const {
    NamedTensors<T> out;
    collect(out, "", recurse, [](const Module& m) -> const NamedTensors<T>& { return m.params_; });
    return out;
  }
  std::vector<Tensor<T>> parameters(bool recurse = true) const {
    std::vector<Tensor<T>> out;
    for (auto& [n, p] : named_parameters(recurse)) out.push_back(p);
    return out;
  }
  NamedTensors<T> named_buffers(bool recurse = true) const {
    NamedTensors<T> out;
    collect(out, "", recurse, [](const Module& m) -> const NamedTensors<T>& { return m.buffers_; });
    return out;
  }
  const std::vector<std::pair<std::string, std::shared_ptr<Module>>>& named_children() const { return children_; }
  int64_t num_parameters() const {
    int64_t n = 0;
    for (const auto& p : parameters()) n += p.numel();
    return n;
  }

  // ---- modes
  virtual void train(bool on = true) {
    training_ = on;
    for (auto& [n, c] : children_) c->train(on);
  }
  void eval() { train(false); }
  bool is_training() const { return training_; }

  /// Frozen: parameters stop requiring grad (so take none); activations that
  /// require grad still carry gradient through the module's ops.
  void freeze(bool on = true) {
    frozen_ = on;
    for (auto& [n, p] : params_) {
      p.requires_grad_(!on);
      if (on) p.zero_grad();
    }
    for (auto& [n, c] : children_) c->freeze(on);
  }
  void unfreeze() { freeze(false); }
  bool is_frozen() const { return frozen_; }

  void zero_grad() {
    for (auto& p : parameters()) p.zero_grad();
  }

  // ---- state
  StateDict<T> state_dict() const {
    StateDict<T> out = named_parameters();
    for (auto& nb : named_buffers()) out.push_back(nb);
    return out;
  }
  /// Copies values into the existing tensors (handles held by members stay
  /// valid). strict: every key must match both ways.
  void load_state_dict(const StateDict<T>& sd, bool strict = true) {
    std::map<std::string, const Tensor<T>*> given;
    for (const auto& [k, v] : sd) given[k] = &v;
    std::vector<std::string> missing;
    NoGradGuard ng;
    for (auto& [k, t] : state_dict()) {
      auto it = given.find(k);
      if (it == given.end()) {
        missing.push_back(k);
        continue;
      }
      check<ShapeError>(it->second->shape() == t.shape(), "load_state_dict: '", k, "' has shape ",
                        it->second->shape(), " in the state dict but ", t.shape(), " in the module");
      Tensor<T> dst = t;
      dst.copy_(*it->second);
      given.erase(it);
    }
    if (strict) {
      check<ValueError>(missing.empty(), "load_state_dict: missing key '", missing.empty() ? "" : missing[0], "'",
                        missing.size() > 1 ? " (and " + std::to_string(missing.size() - 1) + " more)" : "");
      check<ValueError>(given.empty(), "load_state_dict: unexpected key '", given.empty() ? "" : given.begin()->first,
                        "'", given.size() > 1 ? " (and " + std::to_string(given.size() - 1) + " more)" : "");
    }
  }

 private:
  void check_name(const std::string& name) const {
    check<ValueError>(!name.empty() && name.find('.') == std::string::npos,
                      "register: name '", name, "' must be non-empty and contain no '.'");
    auto taken = [&](const auto& list) {
      for (const auto& e : list)
        if (e.first == name) return true;
      return false;
    };
    check<ValueError>(!taken(params_) && !taken(buffers_) && !taken(children_), "register: name '", name,
                      "' is already used in this module");
  }
  template <class Get>
  void collect(NamedTensors<T>& out, const std::string& prefix, bool recurse, Get get) const {
    for (const auto& [n, t] : get(*this)) out.emplace_back(prefix + n, t);
    if (!recurse) return;
    for (const auto& [n, c] : children_) c->collect(out, prefix + n + ".", true, get);
  }

  NamedTensors<T> params_, buffers_;
  std::vector<std::pair<std::string, std::shared_ptr<Module>>> children_;
  bool training_ = true;
  bool frozen_ = false;
};

/// A list of submodules named "0", "1", ... (PyTorch's ModuleList).
template <class M, class T = float>
class ModuleList : public Module<T> {
 public:
  std::shared_ptr<M> push_back(std::shared_ptr<M> m) {
    items_.push_back(this->register_module(std::to_string(items_.size()), m));
    return m;
  }
  std::size_t size() const { return items_.size(); }
  const std::shared_ptr<M>& operator[](std::size_t i) const { return items_.at(i); }
  auto begin() const { return items_.begin(); }
  auto end() const { return items_.end(); }

 private:
  std::vector<std::shared_ptr<M>> items_;
};

}  // namespace strata::nn
