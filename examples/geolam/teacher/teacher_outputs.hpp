#pragma once
// What a 4D geometric teacher (D4RT, or the synthetic stand-in) says about a
// batch of clips. D4RT's query is (u, v, t_src, t_tgt, t_cam); GeoLAM pairs
// queries that share the source point (u, v) at t_src = t and the reference
// camera t_cam = t, and target the two endpoints t_tgt ∈ {t, t+k}.
//
// Shapes (B clips, Q = grid_h·grid_w queries, endpoint e = 0 for t, 1 for t+k):
//   query_uv    f32 [Q, 2]        (u, v) of each query in frame t, normalized [0,1],
//                                 row-major over the grid (query q = row·grid_w + col)
//   points      f32 [B, Q, 2, 3]  3D position at each endpoint, reference camera (t) frame, metres
//   normals     f32 [B, Q, 2, 3]  unit surface normal at each endpoint, reference camera frame
//   uv          f32 [B, Q, 2, 2]  2D position in that endpoint's own image, normalized [0,1]
//   visibility  f32 [B, Q, 2]     in [0,1]
//   confidence  f32 [B, Q, 2]     in [0,1]
//   t, k        i64 [B]           source frame and stride of each clip
//   episode     i64 [B]           index of the clip's episode in its dataset
// The file format (safetensors with these names) and its checks are in teacher_file.hpp.
#include <cstdint>
#include <strata/strata.hpp>

namespace geolam {

struct TeacherOutputs {
  int64_t grid_h = 0, grid_w = 0;
  strata::Tensor<float> query_uv;
  strata::Tensor<float> points, normals, uv;
  strata::Tensor<float> visibility, confidence;
  strata::Tensor<int64_t> t, k, episode;

  int64_t clips() const { return points.defined() ? points.shape()[0] : 0; }
  int64_t queries() const { return grid_h * grid_w; }
};

}  // namespace geolam
