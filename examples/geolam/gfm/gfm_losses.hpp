#pragma once
// The GFM's pretraining losses. Depth and normals are supervised only where
// the renderer hit a surface (depth > 0): background pixels have neither.
#include <algorithm>
#include <stdexcept>
#include <strata/strata.hpp>

namespace geolam {

// Where a depth map has a target: 1 where depth > 0, else 0 (no gradient).
// depth: [B, H, W] -> [B, H, W]
template <class T>
strata::Tensor<T> depth_mask(const strata::Tensor<T>& depth) {
  return strata::gt(depth.detach(), T(0)).template to<T>();
}

// mean |pred - target| over the pixels where mask = 1 (0 when there are none).
// pred, target, mask: [B, H, W] -> []
template <class T>
strata::Tensor<T> masked_l1(const strata::Tensor<T>& pred, const strata::Tensor<T>& target,
                            const strata::Tensor<T>& mask) {
  if (pred.shape() != target.shape() || pred.shape() != mask.shape())
    throw std::invalid_argument("masked_l1: pred " + pred.shape().str() + ", target " + target.shape().str() +
                                " and mask " + mask.shape().str() + " must have the same shape");
  const double count = static_cast<double>(strata::sum(mask.detach()).item());
  strata::Tensor<T> err = strata::mul(strata::abs(strata::sub(pred, target)), mask);
  return strata::div(strata::sum(err), strata::scalar<T>(static_cast<T>(std::max(count, 1.0))));
}

// mean (1 - <pred, target>) over the pixels where mask = 1; pred and target
// are unit vectors along dim 1. pred, target: [B, 3, H, W], mask: [B, H, W] -> []
template <class T>
strata::Tensor<T> masked_cosine_loss(const strata::Tensor<T>& pred, const strata::Tensor<T>& target,
                                     const strata::Tensor<T>& mask) {
  if (pred.shape() != target.shape() || pred.ndim() != 4 || pred.size(1) != 3 ||
      mask.shape() != strata::Shape{pred.size(0), pred.size(2), pred.size(3)})
    throw std::invalid_argument("masked_cosine_loss: expected pred and target [B, 3, H, W] and mask [B, H, W], got " +
                                pred.shape().str() + ", " + target.shape().str() + " and " + mask.shape().str());
  const double count = static_cast<double>(strata::sum(mask.detach()).item());
  strata::Tensor<T> cos = strata::sum(strata::mul(pred, target), 1);  // [B, H, W]
  strata::Tensor<T> err = strata::mul(strata::sub(strata::scalar<T>(T(1)), cos), mask);
  return strata::div(strata::sum(err), strata::scalar<T>(static_cast<T>(std::max(count, 1.0))));
}

}  // namespace geolam
