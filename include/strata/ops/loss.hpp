#pragma once
/// @file
/// Losses with PyTorch's formulas and defaults (reduction = mean):
/// mse_loss, l1_loss, huber_loss, cross_entropy (label smoothing, ignore_index).
/// All are composed from differentiable ops, so they support double backward.
#include <cstdint>
#include <vector>

#include "tensor_ops.hpp"
#include "elementwise.hpp"
#include "reduce.hpp"
#include "softmax.hpp"

namespace strata {

enum class Reduction { none, mean, sum };

namespace detail {
template <class T>
Tensor<T> reduce_loss(const Tensor<T>& l, Reduction r) {
  switch (r) {
    case Reduction::none: return l;
    case Reduction::sum: return sum(l);
    case Reduction::mean: break;
  }
  return mean(l);
}
}  // namespace detail

/// a, b: broadcastable -> [] (or broadcast(a, b) with Reduction::none); (a - b)²
template <class T>
Tensor<T> mse_loss(const Tensor<T>& a, const Tensor<T>& b, Reduction r = Reduction::mean) {
  profiler::Scope scope("mse_loss");
  Tensor<T> d = sub(a, b);
  return detail::reduce_loss(mul(d, d), r);
}

/// a, b: broadcastable -> []; |a - b|
template <class T>
Tensor<T> l1_loss(const Tensor<T>& a, const Tensor<T>& b, Reduction r = Reduction::mean) {
  profiler::Scope scope("l1_loss");
  return detail::reduce_loss(abs(sub(a, b)), r);
}

/// a, b: broadcastable -> []; 0.5·d² where |d| < delta, else delta·(|d| - delta/2)
template <class T>
Tensor<T> huber_loss(const Tensor<T>& a, const Tensor<T>& b, Reduction r = Reduction::mean, double delta = 1.0) {
  profiler::Scope scope("huber_loss");
  check<ValueError>(delta > 0, "huber_loss: delta must be positive, got ", delta);
  T dl = static_cast<T>(delta);
  Tensor<T> d = sub(a, b);
  Tensor<T> ad = abs(d);
  Tensor<T> quad = mul(mul(d, d), detail::scalar_tensor(T(0.5)));
  Tensor<T> lin = mul(sub(ad, detail::scalar_tensor(static_cast<T>(0.5 * delta))), detail::scalar_tensor(dl));
  return detail::reduce_loss(where(lt(ad, dl), quad, lin), r);
}

/// The same with delta first, for huber_loss(a, b, 0.5).
template <class T>
Tensor<T> huber_loss(const Tensor<T>& a, const Tensor<T>& b, double delta, Reduction r = Reduction::mean) {
  return huber_loss(a, b, r, delta);
}

struct CrossEntropyOptions {
  double label_smoothing = 0.0;
  int64_t ignore_index = -100;
  Reduction reduction = Reduction::mean;
};

/// logits: [N, C] or [N, C, d...] (or [C]), target: [N] or [N, d...] (or [])
/// class indices -> [] (or target's shape with Reduction::none).
/// loss_i = (1-ε)·(-log_softmax(x)_i[t_i]) + ε·mean_c(-log_softmax(x)_i[c]);
/// positions whose target is ignore_index count neither in the sum nor the mean.
template <class T>
Tensor<T> cross_entropy(const Tensor<T>& logits, const Tensor<int64_t>& target, CrossEntropyOptions opt = {}) {
  profiler::Scope scope("cross_entropy");
  check<ShapeError>(logits.ndim() >= 1, "cross_entropy: logits must have a class dimension, got shape ",
                    logits.shape());
  if (logits.ndim() == 1) {
    check<ShapeError>(target.ndim() == 0, "cross_entropy: for logits of shape ", logits.shape(),
                      " the target must be a scalar, got shape ", target.shape());
    Tensor<T> l = cross_entropy(logits.unsqueeze(0), target.reshape({1}), opt);
    return opt.reduction == Reduction::none ? l.reshape({}) : l;
  }
  Shape tshape;
  for (int d = 0; d < logits.ndim(); ++d)
    if (d != 1) tshape.push_back(logits.shape()[d]);
  check<ShapeError>(target.shape() == tshape, "cross_entropy: target of shape ", target.shape(),
                    " does not match logits of shape ", logits.shape(), " (expected ", tshape, ")");
  const double eps = opt.label_smoothing;
  check<ValueError>(eps >= 0.0 && eps <= 1.0, "cross_entropy: label_smoothing must be in [0, 1], got ", eps);
  const int64_t N = logits.shape()[0], C = logits.shape()[1], R = N == 0 || C == 0 ? 0 : logits.numel() / (N * C);
  std::vector<int64_t> t = target.to_vector();
  for (int64_t v : t)
    check<ValueError>(v == opt.ignore_index || (v >= 0 && v < C), "cross_entropy: target value ", v,
                      " is out of range for ", C, " classes (ignore_index is ", opt.ignore_index, ")");
  // The target as a one-hot mask (all zero where ignored) and a 0/1 validity mask.
  Tensor<T> onehot = zeros<T>(logits.shape());
  Tensor<T> valid(tshape);
  int64_t count = 0;
  for (int64_t n = 0; n < N; ++n)
    for (int64_t r = 0; r < R; ++r) {
      int64_t v = t[static_cast<std::size_t>(n * R + r)];
      bool ok = v != opt.ignore_index;
      valid.data()[n * R + r] = ok ? T(1) : T(0);
      if (ok) {
        onehot.data()[(n * C + v) * R + r] = T(1);
        ++count;
      }
    }
  Tensor<T> lsm = log_softmax(logits, 1);
  Tensor<T> loss = neg(sum(mul(lsm, onehot), 1));
  if (eps > 0) {
    Tensor<T> smooth = mul(neg(sum(lsm, 1)), valid);
    loss = add(mul(loss, detail::scalar_tensor(static_cast<T>(1.0 - eps))),
               mul(smooth, detail::scalar_tensor(static_cast<T>(eps / static_cast<double>(C)))));
  }
  switch (opt.reduction) {
    case Reduction::none: return loss;
    case Reduction::sum: return sum(loss);
    case Reduction::mean: break;
  }
  // All targets ignored: 0/0 = NaN, as in PyTorch.
  return div(sum(loss), detail::scalar_tensor(static_cast<T>(count)));
}

}  // namespace strata
