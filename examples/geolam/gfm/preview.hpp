#pragma once
// A picture of what the GFM has learned, for people: for n frames, rows of
// input | reconstruction | depth target | depth prediction | normal target |
// normal prediction. Depth is drawn as brightness 1 - z / 2 m (near is
// bright, no surface is black); normals as (n + 1) / 2 in RGB.
#include <algorithm>
#include <strata/strata.hpp>

#include "geometric_model.hpp"
#include "pretrain.hpp"

namespace geolam {

namespace gfm_detail {
// [n, S, S] depth -> [n, S, S, 3] in [0, 1]
inline strata::Tensor<float> depth_picture(const strata::Tensor<float>& d) {
  strata::Tensor<float> c = d.contiguous(), out({d.size(0), d.size(1), d.size(2), 3});
  for (int64_t i = 0; i < c.numel(); ++i) {
    const float z = c.data()[i];
    const float v = z > 0 ? std::clamp(1.0f - z / 2.0f, 0.05f, 1.0f) : 0.0f;
    for (int k = 0; k < 3; ++k) out.data()[i * 3 + k] = v;
  }
  return out;
}
// [n, 3, S, S] -> [n, S, S, 3], mapped by f
inline strata::Tensor<float> channels_last(const strata::Tensor<float>& x, float scale, float shift) {
  return strata::add(strata::mul(x.permute({0, 2, 3, 1}).contiguous(), strata::scalar(scale)), strata::scalar(shift));
}
}  // namespace gfm_detail

// The first n frames of `batch` -> [6·n, S, S, 3] in [0, 1], for train::save_image_grid with nrow = n.
inline strata::Tensor<float> gfm_preview(const GeometricModel<float>& model, const GfmBatch& batch, int64_t n) {
  strata::NoGradGuard ng;
  n = std::min(n, batch.size());
  strata::Tensor<float> img = batch.images.slice(0, 0, n).contiguous();
  ShallowFeatures<float> f = model.shallow(img);
  strata::Tensor<float> fd = model.deep(f.f1);
  std::vector<strata::Tensor<float>> rows = {
      gfm_detail::channels_last(img, 1.0f, 0.0f),
      gfm_detail::channels_last(model.decode_rgb(f.f0, f.f1, fd), 1.0f, 0.0f),
      gfm_detail::depth_picture(batch.depth.slice(0, 0, n)),
      gfm_detail::depth_picture(model.depth(fd)),
      gfm_detail::channels_last(batch.normals.slice(0, 0, n), 0.5f, 0.5f),
      gfm_detail::channels_last(model.normals(fd), 0.5f, 0.5f)};
  return strata::cat(rows, 0);
}

}  // namespace geolam
