#pragma once
// The synthetic stand-in for D4RT: the same outputs (teacher_outputs.hpp),
// computed from the exact geometry of the synthetic world, then degraded the
// way a learned teacher errs (degrade.hpp, teacher_config.hpp).
//
// For a clip (t, t+k) and a query (u, v) at frame t: the ray through the
// camera at t finds the source point on body b at body-frame point p with
// body-frame normal n. At endpoint e (frame t or t+k) the point is
// pose_b(e)·p with normal R_b(e)·n, so points on the hand, the gripper and
// moved objects move with their body while static scene points stay put in
// world coordinates (only the camera moves). Both are reported in the
// reference camera (t) frame; uv is the projection into endpoint e's own
// camera. Visible at t by construction; visible at t+k when the point is in
// front of camera t+k, inside the image, and the ray from camera t+k toward
// it reaches it on body b (nothing nearer in between).
// A query that hits nothing is all zeros with visibility and confidence 0.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/factories.hpp>
#include <strata/core/parallel.hpp>
#include <strata/ops/tensor_ops.hpp>

#include "geolam/teacher/clips.hpp"
#include "geolam/teacher/degrade.hpp"
#include "geolam/teacher/teacher_config.hpp"
#include "geolam/teacher/teacher_outputs.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/scene.hpp"

namespace geolam {

// Query positions: the centres of a grid_h x grid_w grid, row-major. -> [Q, 2] (u, v)
inline strata::Tensor<float> query_grid(int64_t grid_h, int64_t grid_w) {
  strata::Tensor<float> g{strata::Shape{grid_h * grid_w, 2}};
  float* d = g.data();
  for (int64_t r = 0; r < grid_h; ++r)
    for (int64_t c = 0; c < grid_w; ++c) {
      d[2 * (r * grid_w + c)] = static_cast<float>((static_cast<double>(c) + 0.5) / static_cast<double>(grid_w));
      d[2 * (r * grid_w + c) + 1] = static_cast<float>((static_cast<double>(r) + 0.5) / static_cast<double>(grid_h));
    }
  return g;
}

namespace teacher_detail {

// Image position of a world point in `cam`, kept inside the validator's box.
// Behind the near plane a projection means nothing; the point is then put on
// the box border in the direction it lies in (it is invisible there anyway).
inline void image_position(const Camera& cam, const Vec3& world, float* uv) {
  double u = 0, v = 0;
  if (!project(cam, world, &u, &v, nullptr)) {
    Vec3 p = cam.pose.apply_inverse(world);
    double x = cam.fx * p.x(), y = cam.fy * p.y();
    double m = std::max({std::abs(x), std::abs(y), 1e-12});
    u = 0.5 + (0.5 + kUvMargin) * x / m;
    v = 0.5 + (0.5 + kUvMargin) * y / m;
  }
  uv[0] = static_cast<float>(std::clamp(u, -kUvMargin, 1.0 + kUvMargin));
  uv[1] = static_cast<float>(std::clamp(v, -kUvMargin, 1.0 + kUvMargin));
}

// Whether camera `scene.camera` sees `world`, a point on body `body`.
inline bool sees(const SceneState& scene, const Vec3& world, int body, double tolerance) {
  double u = 0, v = 0;
  if (!project(scene.camera, world, &u, &v, nullptr)) return false;
  if (u < 0 || u > 1 || v < 0 || v > 1) return false;
  const Vec3& eye = scene.camera.pose.t;
  const Vec3 d = world - eye;
  const double dist = d.norm();
  if (!(dist > tolerance)) return false;
  auto hit = raycast(scene, eye, d / dist, dist + tolerance);
  return hit && hit->body == body && std::abs(hit->t - dist) <= tolerance;
}

inline void store3(float* dst, const Vec3& x) {
  for (int a = 0; a < 3; ++a) dst[a] = static_cast<float>(x[a]);
}

// Exact outputs of one clip into the rows at `out` (zero-filled on entry); depth: [Q].
inline void exact_clip(const SceneState& s0, const SceneState& s1, const float* query_uv, int64_t Q,
                       double tolerance, const ClipTracks& out, float* depth) {
  const Camera& ref = s0.camera;
  const SceneState* ends[2] = {&s0, &s1};
  for (int64_t q = 0; q < Q; ++q) {
    const Vec3 dir = camera_ray(ref, query_uv[2 * q], query_uv[2 * q + 1]);
    auto hit = raycast(s0, ref.pose.t, dir);
    if (!hit) continue;
    depth[q] = static_cast<float>(ref.pose.apply_inverse(hit->point).z());
    for (int e = 0; e < 2; ++e) {
      const SceneState& s = *ends[e];
      const Pose& pose = s.bodies[static_cast<std::size_t>(hit->body)].pose;
      const Vec3 world = pose.apply(hit->local);
      const int64_t i = 2 * q + e;
      store3(out.points + 3 * i, ref.pose.apply_inverse(world));
      store3(out.normals + 3 * i, ref.pose.rotate_inverse(pose.rotate(hit->local_normal)));
      image_position(s.camera, world, out.uv + 2 * i);
      out.visibility[i] = e == 0 || sees(s, world, hit->body, tolerance) ? 1.0f : 0.0f;
      out.confidence[i] = 1.0f;
    }
  }
}

}  // namespace teacher_detail

// states: one episode's SceneStates (frame i = states[i]); clips index into it.
// `seed` names the scene (e.g. the episode's generator seed) so that two
// episodes never share noise; cfg.seed picks the teacher's noise realisation.
// -> TeacherOutputs with B = clips.size(), Q = cfg.grid_h·cfg.grid_w.
inline TeacherOutputs synthetic_teacher(const std::vector<SceneState>& states, std::span<const Clip> clips,
                                        const TeacherConfig& cfg, uint64_t seed) {
  validate(cfg);
  const auto T = static_cast<int64_t>(states.size());
  for (std::size_t b = 0; b < clips.size(); ++b) {
    const Clip& c = clips[b];
    if (c.k <= 0 || c.t < 0 || c.t + c.k >= T || c.episode < 0)
      throw std::runtime_error(teacher_detail::cat("synthetic_teacher: clip ", b, " (t = ", c.t, ", k = ", c.k,
                                                   ", episode ", c.episode, ") does not fit an episode of ", T,
                                                   " frames (need 0 <= t, 0 < k, t + k < frames)"));
    for (int64_t f : {c.t, c.t + c.k}) {
      const Camera& cam = states[static_cast<std::size_t>(f)].camera;
      if (!cam.pose.R.allFinite() || !cam.pose.t.allFinite() || !std::isfinite(cam.fx) || !std::isfinite(cam.fy) ||
          cam.fx <= 0 || cam.fy <= 0)
        throw std::runtime_error(teacher_detail::cat("synthetic_teacher: the camera of frame ", f,
                                                     " has a non-finite pose or a non-positive focal length"));
    }
    const auto n0 = states[static_cast<std::size_t>(c.t)].bodies.size();
    const auto n1 = states[static_cast<std::size_t>(c.t + c.k)].bodies.size();
    if (n0 != n1)
      throw std::runtime_error(teacher_detail::cat("synthetic_teacher: frame ", c.t, " has ", n0, " bodies but frame ",
                                                   c.t + c.k, " has ", n1, "; a clip's bodies must keep their index"));
  }
  const int64_t B = static_cast<int64_t>(clips.size()), Q = cfg.grid_h * cfg.grid_w;
  TeacherOutputs o;
  o.grid_h = cfg.grid_h;
  o.grid_w = cfg.grid_w;
  o.query_uv = query_grid(cfg.grid_h, cfg.grid_w);
  o.points = strata::zeros<float>({B, Q, 2, 3});
  o.normals = strata::zeros<float>({B, Q, 2, 3});
  o.uv = strata::zeros<float>({B, Q, 2, 2});
  o.visibility = strata::zeros<float>({B, Q, 2});
  o.confidence = strata::zeros<float>({B, Q, 2});
  o.t = strata::Tensor<int64_t>(strata::Shape{B});
  o.k = strata::Tensor<int64_t>(strata::Shape{B});
  o.episode = strata::Tensor<int64_t>(strata::Shape{B});
  for (int64_t b = 0; b < B; ++b) {
    o.t.data()[b] = clips[static_cast<std::size_t>(b)].t;
    o.k.data()[b] = clips[static_cast<std::size_t>(b)].k;
    o.episode.data()[b] = clips[static_cast<std::size_t>(b)].episode;
  }

  // One clip per chunk: a clip is ~2Q ray casts, plenty of work per task.
  strata::parallel_for(B, 1, [&](int64_t lo, int64_t hi) {
    std::vector<float> depth(static_cast<std::size_t>(Q));
    for (int64_t b = lo; b < hi; ++b) {
      const Clip& c = clips[static_cast<std::size_t>(b)];
      ClipTracks tracks{cfg.grid_h,
                        cfg.grid_w,
                        o.points.data() + b * Q * 6,
                        o.normals.data() + b * Q * 6,
                        o.uv.data() + b * Q * 4,
                        o.visibility.data() + b * Q * 2,
                        o.confidence.data() + b * Q * 2,
                        depth.data()};
      std::fill(depth.begin(), depth.end(), 0.0f);
      teacher_detail::exact_clip(states[static_cast<std::size_t>(c.t)], states[static_cast<std::size_t>(c.t + c.k)],
                                 o.query_uv.data(), Q, cfg.visibility_tolerance, tracks, depth.data());
      degrade(tracks, cfg, clip_noise_key(cfg.seed, seed, c.episode, c.t, c.k));
    }
  });
  return o;
}

}  // namespace geolam
