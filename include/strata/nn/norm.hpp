#pragma once
/// @file
/// Normalization layers over the trailing `dim` features: LayerNorm (with or
/// without its affine weight/bias, PyTorch's elementwise_affine) and RMSNorm.
/// Parameter names follow PyTorch: "weight", "bias".
#include "../ops/norm.hpp"
#include "module.hpp"

namespace strata::nn {

template <class T = float>
class LayerNorm : public Module<T> {
 public:
  Tensor<T> weight, bias;  // undefined without affine

  explicit LayerNorm(int64_t dim, double eps = 1e-5, bool affine = true, bool with_bias = true)
      : dim_(dim), eps_(eps) {
    check<ValueError>(dim > 0, "LayerNorm: dim must be positive, got ", dim);
    if (affine) {
      weight = this->register_parameter("weight", ones<T>({dim}));
      if (with_bias) bias = this->register_parameter("bias", zeros<T>({dim}));
    }
  }
  /// x: [..., dim] -> [..., dim]
  Tensor<T> forward(const Tensor<T>& x) const { return layer_norm(x, Shape{dim_}, weight, bias, eps_); }
  Tensor<T> operator()(const Tensor<T>& x) const { return forward(x); }
  int64_t dim() const { return dim_; }
  double eps() const { return eps_; }

 private:
  int64_t dim_;
  double eps_;
};

template <class T = float>
class RMSNorm : public Module<T> {
 public:
  Tensor<T> weight;  // undefined without affine

  explicit RMSNorm(int64_t dim, double eps = 1e-6, bool affine = true) : dim_(dim), eps_(eps) {
    check<ValueError>(dim > 0, "RMSNorm: dim must be positive, got ", dim);
    if (affine) weight = this->register_parameter("weight", ones<T>({dim}));
  }
  /// x: [..., dim] -> [..., dim]
  Tensor<T> forward(const Tensor<T>& x) const { return rms_norm(x, Shape{dim_}, weight, eps_); }
  Tensor<T> operator()(const Tensor<T>& x) const { return forward(x); }
  int64_t dim() const { return dim_; }
  double eps() const { return eps_; }

 private:
  int64_t dim_;
  double eps_;
};

enum class NormKind { layer_norm, rms_norm };

/// A LayerNorm or an RMSNorm chosen at run time (transformer configs,
/// QK-norm), with the same parameter names as the layer it stands for.
template <class T = float>
class Norm : public Module<T> {
 public:
  Tensor<T> weight, bias;

  Norm(NormKind kind, int64_t dim, double eps, bool affine = true) : kind_(kind), dim_(dim), eps_(eps) {
    check<ValueError>(dim > 0, "Norm: dim must be positive, got ", dim);
    if (affine) {
      weight = this->register_parameter("weight", ones<T>({dim}));
      if (kind == NormKind::layer_norm) bias = this->register_parameter("bias", zeros<T>({dim}));
    }
  }
  /// x: [..., dim] -> [..., dim]
  Tensor<T> forward(const Tensor<T>& x) const {
    return kind_ == NormKind::rms_norm ? rms_norm(x, Shape{dim_}, weight, eps_)
                                       : layer_norm(x, Shape{dim_}, weight, bias, eps_);
  }
  Tensor<T> operator()(const Tensor<T>& x) const { return forward(x); }
  NormKind kind() const { return kind_; }

 private:
  NormKind kind_;
  int64_t dim_;
  double eps_;
};

}  // namespace strata::nn
