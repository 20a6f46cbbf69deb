#pragma once
/// @file
/// The backward pass: a topological walk of the graph from the root, latest op
/// first, summing the gradients that reach each node before running it.
#include <atomic>
#include <optional>
#include <queue>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "../core/iterate.hpp"
#include "node.hpp"

namespace strata::autograd {

namespace detail {
// Gradients reaching a tensor through several paths are summed.
template <class T>
Tensor<T> accumulate(const Tensor<T>& a, const Tensor<T>& b) {
  if (!a.defined()) return b;
  return a + b;
}

// Adds g to the gradient stored on `t` (a leaf, or a non-leaf that retains
// its gradient). may_steal: g is not used after this (a leaf's incoming
// gradient); a retained output's g still flows on through the graph.
template <class T>
void store_grad(Tensor<T> t, const Tensor<T>& g, bool may_steal) {
  check<ShapeError>(g.shape() == t.shape(), "backward: gradient of shape ", g.shape(),
                    " reached a tensor of shape ", t.shape());
  Tensor<T> old(t.impl().grad);
  // The stored gradient never aliases a tensor of the graph: copy on first
  // arrival, unless nothing else can see g (this handle is its only one, it
  // is all of its own storage and has no history): then it is stored as it
  // is, as PyTorch steals such a gradient.
  const bool sole = may_steal && !is_grad_enabled() && !g.requires_grad() && g.impl_ptr().use_count() == 1 &&
                    g.storage().use_count() == 1 && g.offset() == 0 && g.is_contiguous() &&
                    g.storage()->nbytes() == static_cast<std::size_t>(g.numel()) * sizeof(T);
  if (!old.defined()) t.set_grad(sole ? g : is_grad_enabled() ? g.clone() : g.detach().clone());
  else if (is_grad_enabled()) t.set_grad(old + g);
  else t.set_grad((old + g).detach());
}
}  // namespace detail

template <class T>
Grads<T> AccumulateGrad<T>::apply(const Tensor<T>& g) {
  const Tensor<T> leaf(leaf_);
  detail::store_grad(leaf, g, /*may_steal=*/true);
  const auto hooks = leaf_->post_accumulate_grad_hooks;  // a copy: a hook may add or remove hooks
  for (const auto& [id, hook] : hooks) hook(leaf);
  return {};
}

template <class T>
void run_backward(const Tensor<T>& root, const Tensor<T>& seed, BackwardOptions opt) {
  check(root.requires_grad(), "backward: the tensor does not require grad and has no grad_fn "
                              "(did you forget requires_grad_(), or compute it under NoGradGuard?)");
  check<ShapeError>(seed.shape() == root.shape(), "backward: seed gradient has shape ", seed.shape(),
                    " but the tensor has shape ", root.shape());
  std::shared_ptr<Node<T>> start = strata::autograd::detail::edge_of(root);
  // Count, for every node, the edges that will deliver a gradient to it.
  std::unordered_map<Node<T>*, int> deps;
  std::vector<Node<T>*> stack{start.get()};
  std::unordered_set<Node<T>*> seen{start.get()};
  while (!stack.empty()) {
    Node<T>* n = stack.back();
    stack.pop_back();
    for (auto& e : n->next) {
      if (!e) continue;
      ++deps[e.get()];
      if (seen.insert(e.get()).second) stack.push_back(e.get());
    }
  }
  GradModeGuard mode(opt.create_graph);
  auto later_first = [](Node<T>* a, Node<T>* b) { return a->sequence_nr < b->sequence_nr; };
  std::priority_queue<Node<T>*, std::vector<Node<T>*>, decltype(later_first)> ready(later_first);
  std::unordered_map<Node<T>*, Tensor<T>> pending;
  pending[start.get()] = seed;
  ready.push(start.get());
  std::vector<Node<T>*> ran;
  while (!ready.empty()) {
    Node<T>* n = ready.top();
    ready.pop();
    Tensor<T> g = std::move(pending[n]);
    pending.erase(n);
    Grads<T> grads;
    if (g.defined()) {  // a node no gradient reached only passes its turn on to its inputs
      if (opt.create_graph && !n->supports_double_backward())
        throw Error("backward: " + n->name() +
                    " has no double-backward rule, so create_graph=true cannot differentiate through it");
      std::optional<profiler::Scope> scope;
      if (profiler::enabled()) scope.emplace(n->name() + " backward", profiler::Phase::backward);
      struct InBackward {  // restores the flag on exceptions too
        bool prev = std::exchange(detail::in_backward_flag(), true);
        ~InBackward() { detail::in_backward_flag() = prev; }
      } in_backward;
      if (auto out = n->retained_output.lock()) detail::store_grad(Tensor<T>(out), g, /*may_steal=*/false);
      grads = n->apply(g);
    }
    ran.push_back(n);
    for (std::size_t i = 0; i < n->next.size(); ++i) {
      Node<T>* e = n->next[i].get();
      if (!e) continue;
      if (i < grads.size() && grads[i].defined()) {
        if (is_anomaly_enabled() && detail::has_nonfinite(grads[i]))
          throw Error("anomaly: the backward of " + n->name() + " produced a NaN or Inf (gradient of input " +
                      std::to_string(i) + ")");
        pending[e] = detail::accumulate(pending[e], grads[i]);
      }
      if (--deps[e] == 0) ready.push(e);
    }
  }
  // The graph of a create_graph backward points into this graph, so it stays (as in PyTorch).
  if (!opt.retain_graph && !opt.create_graph)
    for (Node<T>* n : ran) n->release();
}

}  // namespace strata::autograd

namespace strata {

template <class T>
Tensor<T>& Tensor<T>::retain_grad() {
  static_assert(is_differentiable_v<T>, "retain_grad: autograd needs a float or double tensor");
  check(requires_grad(), "retain_grad: the tensor does not require grad, so no gradient reaches it");
  if (!is_leaf()) {
    impl().retains_grad = true;
    grad_fn()->retained_output = impl_ptr();
  }
  return *this;
}

template <class T>
int64_t Tensor<T>::register_post_accumulate_grad_hook(std::function<void(const Tensor&)> hook) {
  static_assert(is_differentiable_v<T>, "register_post_accumulate_grad_hook: autograd needs a float or double tensor");
  check(is_leaf() && requires_grad(), "register_post_accumulate_grad_hook: only a leaf that requires grad "
                                      "accumulates a gradient");
  check(static_cast<bool>(hook), "register_post_accumulate_grad_hook: the hook is empty");
  static std::atomic<int64_t> next_id{0};  // never reused, so a stale id removes nothing
  const int64_t id = next_id.fetch_add(1, std::memory_order_relaxed);
  impl().post_accumulate_grad_hooks.emplace_back(id, std::move(hook));
  return id;
}

template <class T>
void Tensor<T>::remove_post_accumulate_grad_hook(int64_t id) {
  auto& hooks = impl().post_accumulate_grad_hooks;
  std::erase_if(hooks, [id](const auto& h) { return h.first == id; });
}

template <class T>
void Tensor<T>::backward(autograd::BackwardOptions opt) const {
  static_assert(is_differentiable_v<T>, "backward: autograd needs a float or double tensor");
  check<ShapeError>(numel() == 1, "backward: implicit seed needs a one-element tensor, got shape ", shape(),
                    "; pass a seed gradient");
  Tensor<T> seed(shape());
  seed.data()[0] = T(1);
  autograd::run_backward(*this, seed, opt);
}

template <class T>
void Tensor<T>::backward(const Tensor<T>& seed, autograd::BackwardOptions opt) const {
  static_assert(is_differentiable_v<T>, "backward: autograd needs a float or double tensor");
  autograd::run_backward(*this, seed, opt);
}

}  // namespace strata
