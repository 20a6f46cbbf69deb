#pragma once
/// @file
/// Graph nodes. Every recorded op leaves one Node<T> behind: the edges to the
/// nodes of its inputs and a backward closure that maps the gradient of the
/// op's output to the gradients of its inputs. Backward closures are written
/// with differentiable ops, so running them with grad mode on records the
/// graph of the backward pass (double backward) for free.
#include <atomic>
#include <cmath>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "../core/iterate.hpp"
#include "../core/profiler.hpp"
#include "../core/tensor.hpp"
#include "grad_mode.hpp"

namespace strata::autograd {

template <class T>
using Grads = std::vector<Tensor<T>>;

/// Which inputs of an op need a gradient (an op may skip the others).
class Needs {
 public:
  explicit Needs(uint32_t bits = 0) : bits_(bits) {}
  bool operator[](std::size_t i) const { return (bits_ >> i) & 1u; }
  uint32_t bits() const { return bits_; }

 private:
  uint32_t bits_;
};

inline uint64_t next_sequence_nr() {
  static std::atomic<uint64_t> seq{0};
  return seq.fetch_add(1, std::memory_order_relaxed);
}

/// A node of the autograd graph, one per recorded op: the edges to its inputs' nodes and its backward, apply().
template <class T>
struct Node {
  std::vector<std::shared_ptr<Node<T>>> next;  // one per input; null when that input needs no gradient
  uint64_t sequence_nr = next_sequence_nr();   // later ops run first in backward
  /// The output whose gradient backward() also stores (Tensor::retain_grad);
  /// weak, so the graph does not keep the tensor alive.
  std::weak_ptr<TensorImpl<T>> retained_output;
  virtual ~Node() = default;
  virtual std::string name() const = 0;
  virtual Grads<T> apply(const Tensor<T>& grad_output) = 0;
  /// False for ops whose backward is a raw kernel: create_graph through them is an error.
  virtual bool supports_double_backward() const { return true; }
  /// Frees what was saved for backward (the graph after a backward without retain_graph).
  virtual void release() {}
  virtual bool released() const { return false; }
};

/// A tensor saved for backward, with the storage version at save time, so that
/// an in-place write made in between is caught instead of used.
template <class T>
class SavedTensor {
 public:
  SavedTensor() = default;
  explicit SavedTensor(const Tensor<T>& t) : t_(t), version_(t.defined() ? t.version() : 0) {}
  const Tensor<T>& get(const std::string& op) const {
    if (t_.defined() && t_.version() != version_)
      throw Error(op + ": a tensor saved for backward was modified in place after it was saved (version " +
                  std::to_string(version_) + " then, " + std::to_string(t_.version()) +
                  " now); clone() it before the in-place op");
    return t_;
  }

 private:
  Tensor<T> t_;
  uint64_t version_ = 0;
};

/// The node every built-in op uses: a name and a backward closure.
template <class T, class F>
class FunctionNode final : public Node<T> {
 public:
  FunctionNode(std::string name, F fn, Needs needs, bool double_differentiable)
      : name_(std::move(name)), fn_(std::move(fn)), needs_(needs), double_(double_differentiable) {}
  std::string name() const override { return name_; }
  Grads<T> apply(const Tensor<T>& g) override {
    if (!fn_)
      throw Error(name_ + ": backward through a graph that was already freed; pass retain_graph=true to the first "
                          "backward() to run it again");
    return (*fn_)(g, needs_);
  }
  bool supports_double_backward() const override { return double_; }
  void release() override { fn_.reset(); }
  bool released() const override { return !fn_; }

 private:
  std::string name_;
  std::optional<F> fn_;
  Needs needs_;
  bool double_;
};

/// The sink for a leaf: adds the incoming gradient to leaf.grad.
template <class T>
class AccumulateGrad final : public Node<T> {
 public:
  explicit AccumulateGrad(std::shared_ptr<TensorImpl<T>> leaf) : leaf_(std::move(leaf)) {}
  std::string name() const override { return "AccumulateGrad"; }
  Grads<T> apply(const Tensor<T>& g) override;  // in engine.hpp (needs add)
  const std::shared_ptr<TensorImpl<T>>& leaf() const { return leaf_; }

 private:
  std::shared_ptr<TensorImpl<T>> leaf_;
};

namespace detail {
template <class T>
bool has_nonfinite(const Tensor<T>& t) {
  bool bad = false;
  strata::detail::for_each_run<1>(t.shape(), {t.strides()}, 0, t.numel(), [&](auto off, auto inner, int64_t len) {
    const T* p = t.data() + off[0];
    for (int64_t i = 0; i < len; ++i) bad |= !std::isfinite(p[i * inner[0]]);
  });
  return bad;
}

// True while a backward closure runs. Anomaly mode then skips the forward
// check of the ops inside it: the engine checks the gradients the closure
// returns and names the backward, so sqrt at 0 reports "the backward of sqrt",
// not an rsqrt the user never called (PyTorch names SqrtBackward0 likewise).
inline bool& in_backward_flag() {
  thread_local bool on = false;
  return on;
}

template <class T>
std::shared_ptr<Node<T>> edge_of(const Tensor<T>& t) {
  if (!t.defined() || !t.requires_grad()) return nullptr;
  if (t.grad_fn()) return t.grad_fn();
  // One sink per leaf while a graph holds it (as PyTorch's grad_accumulator):
  // the engine then sums every path's gradient before the leaf sees it, and
  // its post-accumulate hooks run once per pass. Ops recorded on several
  // threads may reach the same leaf at once.
  static std::mutex m;
  std::lock_guard<std::mutex> lock(m);
  if (std::shared_ptr<Node<T>> sink = t.impl().grad_accumulator.lock()) return sink;
  std::shared_ptr<Node<T>> sink = std::make_shared<AccumulateGrad<T>>(t.impl_ptr());
  t.impl().grad_accumulator = sink;
  return sink;
}
}  // namespace detail

/// Records `out` as the result of op `name` applied to `inputs` (any range of
/// Tensor<T>). backward(grad_out, needs) returns one gradient per input
/// (undefined where needs[i] is false). Does nothing when grad mode is off, no
/// input requires a gradient, or T is not differentiable. `out` must be a
/// tensor the op just created.
template <class T, class Inputs, class F>
Tensor<T> record_inputs(const char* name, Tensor<T> out, const Inputs& inputs, F backward,
                        bool double_differentiable = true) {
  if constexpr (is_differentiable_v<T>) {
    if (is_anomaly_enabled() && !detail::in_backward_flag() && detail::has_nonfinite(out))
      throw Error(std::string("anomaly: the forward of ") + name + " produced a NaN or Inf");
    if (!is_grad_enabled()) return out;
    uint32_t bits = 0;
    std::size_t i = 0;
    for (const auto& t : inputs) {
      if (t.defined() && t.requires_grad()) {
        check(i < 32, name, ": an op records at most 32 inputs that require grad");
        bits |= 1u << i;
      }
      ++i;
    }
    if (!bits) return out;
    auto node = std::make_shared<FunctionNode<T, F>>(name, std::move(backward), Needs(bits), double_differentiable);
    node->next.reserve(i);
    for (const auto& t : inputs) node->next.push_back(detail::edge_of(t));
    out.impl().requires_grad = true;
    out.impl().grad_fn = std::move(node);
  }
  return out;
}

template <class T, class F>
Tensor<T> record(const char* name, Tensor<T> out, std::initializer_list<Tensor<T>> inputs, F backward,
                 bool double_differentiable = true) {
  return record_inputs(name, std::move(out), inputs, std::move(backward), double_differentiable);
}

}  // namespace strata::autograd
