#pragma once
// Adam and AdamW, the updates of torch.optim.Adam / torch.optim.AdamW, per
// element at update t of a parameter:
//   AdamW only:  p = p * (1 - lr * wd)                 (decoupled weight decay)
//   Adam only:   g = g + wd * p                        (L2 penalty in the gradient)
//   m = beta1 * m + (1 - beta1) * g
//   v = beta2 * v + (1 - beta2) * g * g
//   p = p - (lr / (1 - beta1^t)) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
// State slots: "exp_avg" (m), "exp_avg_sq" (v).
#include <cmath>

#include "../core/parallel.hpp"
#include "optimizer.hpp"

namespace strata::optim {

struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;
};
// AdamW's default weight decay is PyTorch's (0.01).
struct AdamWOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 1e-2;
};

// The shared implementation of Adam and AdamW.
template <class T>
class AdamBase : public Optimizer<T> {
  using Base = Optimizer<T>;

 public:
  const AdamOptions& options() const { return opt_; }

 protected:
  using typename Base::ParamState;
  AdamBase(const char* kind, bool decoupled, std::vector<ParamGroup<T>> groups, AdamOptions opt)
      : Base(kind, {"exp_avg", "exp_avg_sq"}, std::move(groups), opt.lr, opt.weight_decay),
        opt_(opt),
        decoupled_(decoupled) {
    check<ValueError>(opt.beta1 >= 0.0 && opt.beta1 < 1.0 && opt.beta2 >= 0.0 && opt.beta2 < 1.0, kind,
                      ": betas must be in [0, 1), got (", opt.beta1, ", ", opt.beta2, ")");
    check<ValueError>(opt.eps >= 0.0, kind, ": eps must be non-negative, got ", opt.eps);
  }

  void update(const ParamGroup<T>& group, Tensor<T>& p, const Tensor<T>& grad, ParamState& s) override {
    for (auto& slot : s.slots)
      if (!slot.defined()) slot = zeros<T>(p.shape());
    const double t = static_cast<double>(s.step);
    const T b1 = static_cast<T>(opt_.beta1), b2 = static_cast<T>(opt_.beta2);
    const T one_b1 = static_cast<T>(1.0 - opt_.beta1), one_b2 = static_cast<T>(1.0 - opt_.beta2);
    const T step_size = static_cast<T>(group.lr / (1.0 - std::pow(opt_.beta1, t)));
    const T bc2_sqrt = static_cast<T>(std::sqrt(1.0 - std::pow(opt_.beta2, t)));
    const T eps = static_cast<T>(opt_.eps);
    const bool decay = group.weight_decay != 0.0, decoupled = decoupled_;
    const T l2 = static_cast<T>(group.weight_decay);
    const T shrink = static_cast<T>(1.0 - group.lr * group.weight_decay);
    T* w = p.data();
    const T* gp = grad.data();
    T* m = s.slots[0].data();
    T* v = s.slots[1].data();
    int64_t n = p.numel();
    parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) {
        T g = gp[i];
        if (decay) {
          if (decoupled) w[i] = w[i] * shrink;
          else g = g + l2 * w[i];
        }
        m[i] = m[i] * b1 + one_b1 * g;
        v[i] = v[i] * b2 + one_b2 * (g * g);
        T denom = std::sqrt(v[i]) / bc2_sqrt + eps;
        w[i] = w[i] - step_size * (m[i] / denom);
      }
    });
    s.slots[0].bump_version();
    s.slots[1].bump_version();
  }
  std::vector<std::pair<std::string, double>> hyper() const override {
    return {{"beta1", opt_.beta1}, {"beta2", opt_.beta2}, {"eps", opt_.eps}};
  }

 private:
  AdamOptions opt_;
  bool decoupled_;
};

template <class T>
class Adam : public AdamBase<T> {
 public:
  Adam(std::vector<Tensor<T>> params, AdamOptions opt = {})
      : AdamBase<T>("Adam", false, Optimizer<T>::single_group(std::move(params)), opt) {}
  Adam(std::vector<ParamGroup<T>> groups, AdamOptions opt = {})
      : AdamBase<T>("Adam", false, std::move(groups), opt) {}
};

template <class T>
class AdamW : public AdamBase<T> {
 public:
  AdamW(std::vector<Tensor<T>> params, AdamWOptions opt = {})
      : AdamBase<T>("AdamW", true, Optimizer<T>::single_group(std::move(params)), to_adam(opt)) {}
  AdamW(std::vector<ParamGroup<T>> groups, AdamWOptions opt = {})
      : AdamBase<T>("AdamW", true, std::move(groups), to_adam(opt)) {}

 private:
  static AdamOptions to_adam(const AdamWOptions& o) { return {o.lr, o.beta1, o.beta2, o.eps, o.weight_decay}; }
};

}  // namespace strata::optim
