#pragma once
/// @file
/// SGD with momentum, dampening, Nesterov and (L2) weight decay, the update of
/// torch.optim.SGD, in this order per element:
/// @verbatim
///   d = g + wd * p
///   buf = d at the first update, else momentum * buf + (1 - dampening) * d
///   d = nesterov ? d + momentum * buf : buf          (when momentum != 0)
///   p = p - lr * d
/// @endverbatim
#include "../core/parallel.hpp"
#include "optimizer.hpp"

namespace strata::optim {

struct SGDOptions {
  double lr = 1e-3;
  double momentum = 0.0;
  double dampening = 0.0;
  double weight_decay = 0.0;
  bool nesterov = false;
};

template <class T>
class SGD : public Optimizer<T> {
  using Base = Optimizer<T>;

 public:
  SGD(std::vector<Tensor<T>> params, SGDOptions opt) : SGD(Base::single_group(std::move(params)), opt) {}
  /// SGD(params, lr), the PyTorch habit: plain SGD, the other options at their defaults.
  SGD(std::vector<Tensor<T>> params, double lr) : SGD(std::move(params), SGDOptions{.lr = lr}) {}
  SGD(std::vector<ParamGroup<T>> groups, double lr) : SGD(std::move(groups), SGDOptions{.lr = lr}) {}
  SGD(std::vector<ParamGroup<T>> groups, SGDOptions opt)
      : Base("SGD", {"momentum_buffer"}, std::move(groups), opt.lr, opt.weight_decay), opt_(opt) {
    check<ValueError>(opt.momentum >= 0.0, "SGD: momentum must be non-negative, got ", opt.momentum);
    check<ValueError>(!opt.nesterov || (opt.momentum > 0.0 && opt.dampening == 0.0),
                      "SGD: Nesterov momentum needs momentum > 0 and dampening 0, got momentum ", opt.momentum,
                      " and dampening ", opt.dampening);
  }
  const SGDOptions& options() const { return opt_; }

 protected:
  using typename Base::ParamState;
  void update(const ParamGroup<T>& group, Tensor<T>& p, const Tensor<T>& grad, ParamState& s) override {
    const T lr = static_cast<T>(group.lr), wd = static_cast<T>(group.weight_decay);
    const T mom = static_cast<T>(opt_.momentum), keep = static_cast<T>(1.0 - opt_.dampening);
    const bool use_mom = opt_.momentum != 0.0, first = !s.slots[0].defined(), nesterov = opt_.nesterov;
    if (use_mom && first) s.slots[0] = Tensor<T>(p.shape());
    T* w = p.data();
    const T* g = grad.data();
    T* buf = use_mom ? s.slots[0].data() : nullptr;
    int64_t n = p.numel();
    parallel_for(n, elementwise_grain(n), [&](int64_t lo, int64_t hi) {
      for (int64_t i = lo; i < hi; ++i) {
        T d = wd != T(0) ? g[i] + wd * w[i] : g[i];
        if (use_mom) {
          buf[i] = first ? d : mom * buf[i] + keep * d;
          d = nesterov ? d + mom * buf[i] : buf[i];
        }
        w[i] = w[i] - lr * d;
      }
    });
    if (use_mom) s.slots[0].bump_version();
  }
  std::vector<std::pair<std::string, double>> hyper() const override {
    return {{"momentum", opt_.momentum},
            {"dampening", opt_.dampening},
            {"nesterov", opt_.nesterov ? 1.0 : 0.0}};
  }

 private:
  SGDOptions opt_;
};

}  // namespace strata::optim
