#pragma once
// Frames as the GFM reads them: u8 [.., H, W, 3] (the renderer's and the
// episode files' layout) -> float [B, 3, H, W] in [0, 1] (PyTorch's layout,
// which patchify and the model expect).
#include <stdexcept>
#include <strata/strata.hpp>

namespace geolam {

// frames: [B, H, W, 3] or [H, W, 3] u8 -> [B, 3, H, W] float in [0, 1] (B = 1 for one frame)
inline strata::Tensor<float> to_images(const strata::Tensor<uint8_t>& frames) {
  if (!frames.defined() || (frames.ndim() != 3 && frames.ndim() != 4) || frames.size(-1) != 3)
    throw std::invalid_argument("to_images: expected u8 frames [B, H, W, 3] or [H, W, 3], got " +
                                (frames.defined() ? frames.shape().str() : std::string("an undefined tensor")));
  strata::Tensor<uint8_t> f = frames.ndim() == 3 ? frames.unsqueeze(0) : frames;
  f = f.contiguous();
  const int64_t b = f.size(0), h = f.size(1), w = f.size(2), plane = h * w;
  strata::Tensor<float> out({b, 3, h, w});
  const uint8_t* src = f.data();
  float* dst = out.data();
  strata::parallel_for(b * plane, 4096, [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) {
      const int64_t n = i / plane, px = i % plane;
      for (int64_t c = 0; c < 3; ++c) dst[(n * 3 + c) * plane + px] = static_cast<float>(src[i * 3 + c]) / 255.0f;
    }
  });
  return out;
}

}  // namespace geolam
