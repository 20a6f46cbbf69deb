#pragma once
// Rendered frames -> a pretraining batch (images with their exact depth and
// normals, in the model's layout).
#include <stdexcept>
#include <string>
#include <vector>

#include "../world/render.hpp"
#include "images.hpp"
#include "pretrain.hpp"

namespace geolam {

// frames: B renders of one size S×S -> images [B,3,S,S], depth [B,S,S], normals [B,3,S,S]
inline GfmBatch batch_from_frames(const std::vector<Frame>& frames) {
  if (frames.empty()) throw std::invalid_argument("batch_from_frames: no frames");
  const int64_t s = frames[0].width, b = static_cast<int64_t>(frames.size()), plane = s * s;
  GfmBatch out;
  strata::Tensor<uint8_t> rgb({b, s, s, 3});
  out.depth = strata::Tensor<float>({b, s, s});
  out.normals = strata::Tensor<float>({b, 3, s, s});
  for (int64_t n = 0; n < b; ++n) {
    const Frame& f = frames[static_cast<std::size_t>(n)];
    if (f.width != s || f.height != s)
      throw std::invalid_argument("batch_from_frames: frame " + std::to_string(n) + " is " + std::to_string(f.width) +
                                  "x" + std::to_string(f.height) + ", expected " + std::to_string(s) + "x" +
                                  std::to_string(s));
    std::copy(f.rgb.data(), f.rgb.data() + plane * 3, rgb.data() + n * plane * 3);
    std::copy(f.depth.data(), f.depth.data() + plane, out.depth.data() + n * plane);
    const float* nm = f.normal.data();
    float* dst = out.normals.data() + n * 3 * plane;
    for (int64_t px = 0; px < plane; ++px)
      for (int64_t c = 0; c < 3; ++c) dst[c * plane + px] = nm[px * 3 + c];
  }
  out.images = to_images(rgb);
  return out;
}

}  // namespace geolam
