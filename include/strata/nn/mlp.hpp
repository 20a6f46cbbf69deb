#pragma once
/// @file
/// nn::MLP, the transformer feed-forward block, in timm's naming:
/// @verbatim
///   gelu / gelu_tanh: fc2(gelu(fc1(x)))                  "fc1", "fc2"
///   swiglu:           fc2(silu(fc1_g(x)) * fc1_x(x))     "fc1_g", "fc1_x", "fc2"
/// @endverbatim
/// (SwiGLU: Shazeer, "GLU Variants Improve Transformer", 2020.)
#include <memory>

#include "../ops/activation.hpp"
#include "linear.hpp"

namespace strata::nn {

enum class MLPActivation { gelu, gelu_tanh, swiglu };

template <class T = float>
class MLP : public Module<T> {
 public:
  std::shared_ptr<Linear<T>> fc1, fc1_g, fc1_x, fc2;  // fc1 for GELU; fc1_g, fc1_x for SwiGLU

  /// out_features 0 means in_features.
  MLP(int64_t in_features, int64_t hidden_features, Generator& gen, MLPActivation act = MLPActivation::gelu,
      int64_t out_features = 0, bool bias = true)
      : act_(act) {
    check<ValueError>(in_features > 0 && hidden_features > 0 && out_features >= 0,
                      "MLP: sizes must be positive, got in=", in_features, ", hidden=", hidden_features,
                      ", out=", out_features);
    int64_t out = out_features > 0 ? out_features : in_features;
    if (act == MLPActivation::swiglu) {
      fc1_g = this->register_module("fc1_g", std::make_shared<Linear<T>>(in_features, hidden_features, gen, bias));
      fc1_x = this->register_module("fc1_x", std::make_shared<Linear<T>>(in_features, hidden_features, gen, bias));
    } else {
      fc1 = this->register_module("fc1", std::make_shared<Linear<T>>(in_features, hidden_features, gen, bias));
    }
    fc2 = this->register_module("fc2", std::make_shared<Linear<T>>(hidden_features, out, gen, bias));
  }
  /// x: [..., in] -> [..., out]
  Tensor<T> forward(const Tensor<T>& x) const {
    switch (act_) {
      case MLPActivation::swiglu: return fc2->forward(mul(silu(fc1_g->forward(x)), fc1_x->forward(x)));
      case MLPActivation::gelu_tanh: return fc2->forward(gelu(fc1->forward(x), GeluApprox::tanh));
      default: return fc2->forward(gelu(fc1->forward(x)));
    }
  }
  Tensor<T> operator()(const Tensor<T>& x) const { return forward(x); }
  MLPActivation activation() const { return act_; }

  /// Every Linear of the block: xavier-uniform weights, zero biases (DiT's init).
  void reset_xavier(Generator& gen) {
    for (auto* l : {fc1.get(), fc1_g.get(), fc1_x.get(), fc2.get()})
      if (l) l->reset_xavier(gen);
  }

 private:
  MLPActivation act_;
};

}  // namespace strata::nn
