#pragma once
/// @file
/// nn::Linear: y = x·Wᵀ + b, W [out, in], initialized as PyTorch does.
#include "../ops/linalg.hpp"
#include "init.hpp"
#include "module.hpp"

namespace strata::nn {

template <class T = float>
class Linear : public Module<T> {
 public:
  Tensor<T> weight, bias;

  Linear(int64_t in, int64_t out, Generator& gen, bool with_bias = true) : in_(in), out_(out) {
    check<ValueError>(in > 0 && out > 0, "Linear: sizes must be positive, got in=", in, ", out=", out);
    weight = this->register_parameter("weight", init::lecun_uniform<T>({out, in}, static_cast<double>(in), gen));
    if (with_bias) bias = this->register_parameter("bias", init::lecun_uniform<T>({out}, static_cast<double>(in), gen));
  }
  /// x: [..., in] -> [..., out]
  Tensor<T> forward(const Tensor<T>& x) const { return linear(x, weight, bias); }
  Tensor<T> operator()(const Tensor<T>& x) const { return forward(x); }
  int64_t in_features() const { return in_; }
  /// Re-initializes in place: xavier-uniform weight, zero bias (as DiT and
  /// PyTorch's MultiheadAttention projections start).
  void reset_xavier(Generator& gen, double gain = 1.0) {
    init::xavier_uniform_(weight, gen, gain);
    if (bias.defined()) init::zeros_(bias);
  }
  /// Both to zero (adaLN-Zero's modulation, zero-initialized output heads).
  void reset_zeros() {
    init::zeros_(weight);
    if (bias.defined()) init::zeros_(bias);
  }
  int64_t out_features() const { return out_; }

 private:
  int64_t in_, out_;
};

}  // namespace strata::nn
