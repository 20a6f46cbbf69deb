#pragma once
/// @file
/// Custom autograd functions: a user supplies the forward and the backward of
/// a new op, and it joins the graph like a built-in one.
///
/// @code
///   Tensor<double> cube(const Tensor<double>& x) {
///     return strata::autograd::custom_function<double>(
///         "cube", {x},
///         [](const auto& in) { return in[0] * in[0] * in[0]; },
///         [](const auto& in, const auto& /*out*/, const auto& g) {
///           return strata::autograd::Grads<double>{g * in[0] * in[0] * 3.0};
///         });
///   }
/// @endcode
///
/// The forward runs without recording a graph. The backward receives the
/// inputs (checked against in-place modification), the output and the
/// output's gradient, and returns one gradient per input (an undefined Tensor
/// for "none"). If the backward is written with strata ops from the inputs and
/// the gradient it can be differentiated again. The output it receives is
/// DETACHED (keeping it attached would make the graph a cycle): a backward
/// that computes from it is right to first order but not to second, so such a
/// function must pass double_differentiable = false, as must one whose
/// backward uses raw kernels; create_graph through it then raises an error.
/// gradgradcheck finds a function that forgot to.
#include <string>
#include <vector>

#include "node.hpp"

namespace strata::autograd {

struct CustomFunctionOptions {
  bool double_differentiable = true;
};

template <class T, class Forward, class Backward>
Tensor<T> custom_function(const char* name, std::vector<Tensor<T>> inputs, Forward forward, Backward backward,
                          CustomFunctionOptions opt = {}) {
  static_assert(is_differentiable_v<T>, "custom_function: autograd needs float or double");
  Tensor<T> out;
  {
    NoGradGuard ng;
    std::vector<Tensor<T>> detached;
    for (const auto& x : inputs) detached.push_back(x.detach());
    out = forward(static_cast<const std::vector<Tensor<T>>&>(detached));
    check(out.defined(), name, ": the forward of a custom function returned an undefined tensor");
    // A fresh handle, so recording never rewrites an input's graph node.
    out = out.detach();
  }
  std::vector<SavedTensor<T>> saved;
  for (const auto& x : inputs) saved.emplace_back(x);
  std::string op = name;
  return record_inputs(
      name, out, inputs,
      [saved = std::move(saved), out_saved = SavedTensor<T>(out.detach()), op, backward, n = inputs.size()](
          const Tensor<T>& g, Needs) {
        std::vector<Tensor<T>> in;
        for (const auto& s : saved) in.push_back(s.get(op));
        Grads<T> grads = backward(static_cast<const std::vector<Tensor<T>>&>(in), out_saved.get(op), g);
        check(grads.size() == n, op, ": custom backward returned ", grads.size(), " gradients for ", n, " inputs");
        for (std::size_t i = 0; i < n; ++i)
          check<ShapeError>(!grads[i].defined() || grads[i].shape() == in[i].shape(), op, ": custom backward gave input ",
                            i, " a gradient of shape ", grads[i].defined() ? grads[i].shape() : Shape{},
                            ", expected ", in[i].shape());
        return grads;
      },
      opt.double_differentiable);
}

}  // namespace strata::autograd
