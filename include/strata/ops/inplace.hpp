#pragma once
/// @file
/// In-place ops for optimizers and buffers. They are not recorded by autograd:
/// with grad mode on they refuse a tensor that requires grad, and every write
/// bumps the storage version so a saved tensor changed behind autograd's back
/// is caught at backward.
#include "../autograd/grad_mode.hpp"
#include "../core/kernels.hpp"
#include "../core/tensor.hpp"

namespace strata {

template <class T>
void Tensor<T>::check_inplace(const char* op) const {
  if constexpr (is_differentiable_v<T>)
    check(!(is_grad_enabled() && requires_grad()), op,
          ": in-place modification of a tensor that requires grad is not recorded by autograd; "
          "do it under strata::NoGradGuard (as optimizers do) or use the out-of-place op");
  for (int i = 0; i < ndim(); ++i)
    check<ValueError>(strides()[i] != 0 || shape()[i] <= 1, op,
                      ": cannot write in place into an expanded (broadcast) tensor of shape ", shape());
}

#define STRATA_INPLACE_BINARY(name, expr)                                                  \
  template <class T>                                                                       \
  Tensor<T>& Tensor<T>::name(const Tensor<T>& o) {                                         \
    check_inplace(#name);                                                                  \
    detail::update(*this, o, [](T a, T b) { return static_cast<T>(expr); }, #name);        \
    bump_version();                                                                        \
    return *this;                                                                          \
  }
STRATA_INPLACE_BINARY(add_, a + b)
STRATA_INPLACE_BINARY(sub_, a - b)
STRATA_INPLACE_BINARY(mul_, a * b)
STRATA_INPLACE_BINARY(div_, a / b)
STRATA_INPLACE_BINARY(copy_, (static_cast<void>(a), b))
#undef STRATA_INPLACE_BINARY

namespace detail {
template <class T>
Tensor<T> scalar_tensor(T v) {
  Tensor<T> t(Shape{});
  t.data()[0] = v;
  return t;
}
}  // namespace detail

template <class T>
Tensor<T>& Tensor<T>::add_(T s) {
  return add_(detail::scalar_tensor(s));
}
template <class T>
Tensor<T>& Tensor<T>::mul_(T s) {
  return mul_(detail::scalar_tensor(s));
}
template <class T>
Tensor<T>& Tensor<T>::fill_(T v) {
  return copy_(detail::scalar_tensor(v));
}
template <class T>
Tensor<T>& Tensor<T>::zero_() {
  return fill_(T(0));
}

}  // namespace strata
