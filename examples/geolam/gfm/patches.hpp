#pragma once
// Images <-> non-overlapping P×P patch tokens, as a ViT cuts them: token
// r·(W/P) + c is the patch at patch-row r, patch-column c (row-major, the
// order of nn::sincos_2d), and its features run channel-major, then pixel
// row, then pixel column — the layout of a Conv2d(C, D, P, stride P) weight
// [D, C, P, P] flattened, so patch embedding is a Linear with that weight.
// Both are reshapes and a permute, so they are differentiable for free.
#include <strata/strata.hpp>
#include <string>

namespace geolam {

// img: [B, C, H, W] (H, W multiples of p) -> [B, (H/p)·(W/p), C·p·p]
template <class T>
strata::Tensor<T> patchify(const strata::Tensor<T>& img, int64_t p) {
  if (img.ndim() != 4 || p <= 0 || img.size(2) % p != 0 || img.size(3) % p != 0)
    throw std::invalid_argument("patchify: expected an image batch [B, C, H, W] with H and W multiples of " +
                                std::to_string(p) + ", got " + img.shape().str());
  const int64_t b = img.size(0), c = img.size(1), gh = img.size(2) / p, gw = img.size(3) / p;
  return img.reshape({b, c, gh, p, gw, p}).permute({0, 2, 4, 1, 3, 5}).reshape({b, gh * gw, c * p * p});
}

// tokens: [B, gh·gw, C·p·p] -> [B, C, gh·p, gw·p] (the inverse of patchify)
template <class T>
strata::Tensor<T> unpatchify(const strata::Tensor<T>& tokens, int64_t channels, int64_t gh, int64_t gw, int64_t p) {
  if (tokens.ndim() != 3 || tokens.size(1) != gh * gw || tokens.size(2) != channels * p * p)
    throw std::invalid_argument("unpatchify: expected tokens [B, " + std::to_string(gh * gw) + ", " +
                                std::to_string(channels * p * p) + "], got " + tokens.shape().str());
  const int64_t b = tokens.size(0);
  return tokens.reshape({b, gh, gw, channels, p, p}).permute({0, 3, 1, 4, 2, 5}).reshape({b, channels, gh * p, gw * p});
}

}  // namespace geolam
