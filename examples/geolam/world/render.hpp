#pragma once
// Ray casting of the analytic primitives of scene.hpp, and a CPU renderer that
// gives, per pixel, colour together with exact depth, normal, world point and
// body id. Those exact maps are the synthetic world's reason to exist: they
// are the ground truth a real geometry model or 4D teacher only estimates.
//
// Rays are intersected in each body's frame (a rotation keeps distances, so
// the ray parameter is the same in both frames). A bounding sphere per body
// rejects rays cheaply, including bodies that start beyond the nearest hit so
// far; render() also projects each bound to the pixel rectangle it can cover,
// so a primary ray only visits the bodies whose rectangle holds its pixel.
// The exact maps (depth, normal, point, id) come from the ray through each
// pixel's centre; where a silhouette crosses the pixel the colour is the
// mean, in linear light, of a regular s×s grid of samples over it
// (RenderOptions::supersample), so an object edge that moves by a fraction
// of a pixel changes the frame by a fraction of a step instead of all or
// nothing (a policy can then see an offset smaller than a pixel). A frame is a function of the scene alone, bitwise
// the same for any thread count.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/parallel.hpp>
#include <strata/core/tensor.hpp>

#include "scene.hpp"
#include "texture.hpp"

namespace geolam {

struct Hit {
  double t = 0.0;  // distance along the (normalized) ray, metres
  int body = -1;   // index into SceneState::bodies
  Vec3 point, normal;              // world; normal is unit and faces the ray origin
  Vec3 local, local_normal;        // the same in the body frame
};

// Nearest surface along the ray origin + t·dir, 0 < t < tmax (dir need not be
// unit; t is a distance). nullopt if the ray hits nothing.
std::optional<Hit> raycast(const SceneState& scene, const Vec3& origin, const Vec3& dir,
                           double tmax = std::numeric_limits<double>::infinity());

// Unit world direction of the ray through normalized image point (u, v).
Vec3 camera_ray(const Camera& camera, double u, double v);

// World point -> normalized image point and camera depth. False if the point
// is not in front of the near plane; u, v may lie outside [0,1] (off-screen).
// Any of u, v, depth may be null.
bool project(const Camera& camera, const Vec3& world, double* u, double* v, double* depth);

struct RenderOptions {
  bool shadows = true;      // one hard-shadow ray per lit pixel
  double shininess = 40.0;  // Blinn-Phong exponent (weight is Material::specular)
  bool gamma = true;        // encode as sqrt (gamma 2, close to sRGB); false writes linear
  // Colour samples per pixel along each axis (s×s in all, shaded only in
  // pixels a silhouette crosses); 1 = the centre only. Cost: calibration.md.
  int supersample = 2;
};

// Everything a frame says about each pixel (row i, column j, centre ((j+0.5)/W, (i+0.5)/H)).
struct Frame {
  int width = 0, height = 0;
  strata::Tensor<uint8_t> rgb;     // [H, W, 3]
  strata::Tensor<float> depth;     // [H, W] camera z in metres, 0 = no hit
  strata::Tensor<float> normal;    // [H, W, 3] unit, camera frame, facing the camera; 0 = no hit
  strata::Tensor<float> point;     // [H, W, 3] world; 0 = no hit
  strata::Tensor<int32_t> id;      // [H, W] Body::id, -1 = no hit
};

// Renders at any resolution (the camera is resolution-independent). Rows run
// in parallel (strata::parallel_for); no heap allocation per pixel.
Frame render(const SceneState& scene, int width, int height, const RenderOptions& options = {});

// ---------------------------------------------------------------- inline definitions

namespace render_detail {

// Nearest hit so far in the body frame: distance and outward normal.
struct LocalHit {
  double t;
  Vec3 n;
};

inline void keep_nearest(LocalHit& best, double tmin, double t, const Vec3& n) {
  if (t > tmin && t < best.t) best = {t, n};
}

// Axis-aligned box with half extents s (slab test). A ray starting inside
// hits the exit face.
inline void hit_box(const Vec3& o, const Vec3& d, const Vec3& s, double tmin, LocalHit& best) {
  double tnear = -std::numeric_limits<double>::infinity(), tfar = std::numeric_limits<double>::infinity();
  int anear = -1, afar = -1;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-300) {
      if (std::abs(o[a]) > s[a]) return;
      continue;
    }
    double inv = 1.0 / d[a];
    double t1 = (-s[a] - o[a]) * inv, t2 = (s[a] - o[a]) * inv;
    if (t1 > t2) std::swap(t1, t2);
    if (t1 > tnear) { tnear = t1; anear = a; }
    if (t2 < tfar) { tfar = t2; afar = a; }
    if (tnear > tfar) return;
  }
  if (anear >= 0 && tnear > tmin) {
    Vec3 n = Vec3::Zero();
    n[anear] = d[anear] > 0 ? -1.0 : 1.0;
    keep_nearest(best, tmin, tnear, n);
  } else if (afar >= 0) {
    Vec3 n = Vec3::Zero();
    n[afar] = d[afar] > 0 ? 1.0 : -1.0;
    keep_nearest(best, tmin, tfar, n);
  }
}

// Roots of |o + t·d - c|² = r² for unit d, ascending; false if none.
inline bool sphere_roots(const Vec3& o, const Vec3& d, const Vec3& c, double r, double* t0, double* t1) {
  Vec3 oc = o - c;
  double b = oc.dot(d), q = oc.squaredNorm() - r * r;
  double disc = b * b - q;
  if (disc < 0) return false;
  double sq = std::sqrt(disc);
  *t0 = -b - sq;
  *t1 = -b + sq;
  return true;
}

inline void hit_sphere(const Vec3& o, const Vec3& d, double r, double tmin, LocalHit& best) {
  double t0, t1;
  if (!sphere_roots(o, d, Vec3::Zero(), r, &t0, &t1)) return;
  double t = t0 > tmin ? t0 : t1;
  if (t > tmin && t < best.t) best = {t, (o + t * d) / r};
}

// Capped cylinder along z: side x²+y² = r² for |z| <= h, caps z = ±h.
inline void hit_cylinder(const Vec3& o, const Vec3& d, double r, double h, double tmin, LocalHit& best) {
  double a = d.x() * d.x() + d.y() * d.y();
  if (a > 1e-300) {
    double b = o.x() * d.x() + o.y() * d.y(), c = o.x() * o.x() + o.y() * o.y() - r * r;
    double disc = b * b - a * c;
    if (disc >= 0) {
      double sq = std::sqrt(disc);
      for (double t : {(-b - sq) / a, (-b + sq) / a}) {
        double z = o.z() + t * d.z();
        if (std::abs(z) <= h && t > tmin) {
          Vec3 p = o + t * d;
          keep_nearest(best, tmin, t, Vec3(p.x() / r, p.y() / r, 0.0));
          break;
        }
      }
    }
  }
  if (std::abs(d.z()) > 1e-300) {
    for (double zc : {-h, h}) {
      double t = (zc - o.z()) / d.z();
      double x = o.x() + t * d.x(), y = o.y() + t * d.y();
      if (x * x + y * y <= r * r) keep_nearest(best, tmin, t, Vec3(0, 0, zc > 0 ? 1.0 : -1.0));
    }
  }
}

// Bowl: the shell between spheres of radii R and R - w centred at (0,0,R),
// below the rim plane z = H; surfaces are the outer sphere, the inner sphere
// (outward normal of the solid points to the centre) and the rim annulus.
inline void hit_bowl(const Vec3& o, const Vec3& d, double R, double w, double H, double tmin, LocalHit& best) {
  const Vec3 c(0, 0, R);
  const double Ri = std::max(R - w, 0.0);
  double t0, t1;
  if (sphere_roots(o, d, c, R, &t0, &t1)) {
    for (double t : {t0, t1}) {
      Vec3 p = o + t * d;
      if (p.z() <= H) keep_nearest(best, tmin, t, (p - c) / R);
    }
  }
  if (Ri > 0 && sphere_roots(o, d, c, Ri, &t0, &t1)) {
    for (double t : {t0, t1}) {
      Vec3 p = o + t * d;
      if (p.z() <= H) keep_nearest(best, tmin, t, (c - p) / Ri);
    }
  }
  if (std::abs(d.z()) > 1e-300) {
    double t = (H - o.z()) / d.z();
    Vec3 p = o + t * d;
    double rr = (p - c).squaredNorm();
    if (rr >= Ri * Ri && rr <= R * R) keep_nearest(best, tmin, t, Vec3(0, 0, 1));
  }
}

// Table: the z = 0 plane of the body, |x| <= sx, |y| <= sy, seen from above only.
inline void hit_plane(const Vec3& o, const Vec3& d, double sx, double sy, double tmin, LocalHit& best) {
  if (!(d.z() < 0.0) || !(o.z() > 0.0)) return;
  double t = -o.z() / d.z();
  double x = o.x() + t * d.x(), y = o.y() + t * d.y();
  if (std::abs(x) <= sx && std::abs(y) <= sy) keep_nearest(best, tmin, t, Vec3(0, 0, 1));
}

inline void hit_local(const Body& b, const Vec3& o, const Vec3& d, double tmin, LocalHit& best) {
  switch (b.shape) {
    case ShapeKind::Box: hit_box(o, d, b.size, tmin, best); break;
    case ShapeKind::Sphere: hit_sphere(o, d, b.size.x(), tmin, best); break;
    case ShapeKind::Cylinder:
    case ShapeKind::Plate: hit_cylinder(o, d, b.size.x(), b.size.z(), tmin, best); break;
    case ShapeKind::Bowl: hit_bowl(o, d, b.size.x(), b.size.y(), b.size.z(), tmin, best); break;
    case ShapeKind::Plane: hit_plane(o, d, b.size.x(), b.size.y(), tmin, best); break;
  }
}

// Bounding sphere of a body in its own frame (centre, radius).
struct Bound {
  Vec3 centre;  // world
  double radius;
};

inline Bound body_bound(const Body& b) {
  const Vec3& s = b.size;
  switch (b.shape) {
    case ShapeKind::Box: return {b.pose.t, s.norm()};
    case ShapeKind::Sphere: return {b.pose.t, s.x()};
    case ShapeKind::Cylinder:
    case ShapeKind::Plate: return {b.pose.t, std::hypot(s.x(), s.z())};
    case ShapeKind::Bowl: return {b.pose.apply(Vec3(0, 0, s.x())), s.x()};
    case ShapeKind::Plane: return {b.pose.t, std::hypot(s.x(), s.y())};
  }
  return {b.pose.t, 0.0};
}

// Distance at which a unit ray enters the bound; +inf if it misses. A ray
// starting inside gets 0.
inline double bound_entry(const Bound& bd, const Vec3& o, const Vec3& d) {
  Vec3 oc = bd.centre - o;
  double b = oc.dot(d), q = oc.squaredNorm() - bd.radius * bd.radius;
  if (q <= 0) return 0.0;
  if (b <= 0) return std::numeric_limits<double>::infinity();
  double disc = b * b - q;
  if (disc < 0) return std::numeric_limits<double>::infinity();
  return b - std::sqrt(disc);
}

constexpr double kRayMin = 1e-9;

// Nearest hit among bodies [0, n) of a unit ray (the generic path of raycast()).
inline int cast(const Body* bodies, int n, const Vec3& o, const Vec3& d, double tmax, LocalHit* out) {
  LocalHit best{tmax, Vec3::Zero()};
  int which = -1;
  for (int i = 0; i < n; ++i) {
    const Body& b = bodies[i];
    if (bound_entry(body_bound(b), o, d) >= best.t) continue;
    double before = best.t;
    hit_local(b, b.pose.apply_inverse(o), b.pose.rotate_inverse(d), kRayMin, best);
    if (best.t < before) which = i;
  }
  *out = best;
  return which;
}

// What render() knows about a body for one frame: the rays of a frame share
// one origin (the eye) and the shadow rays one direction (to the light), so
// the parts of the intersection that depend only on those are done once.
struct PreparedBody {
  Mat3 Rt;             // world -> body rotation
  Vec3 t;              // body origin, world
  Bound bound;
  double radius2;      // bound radius squared
  Vec3 eye_local;      // the eye in the body frame
  Vec3 eye_to_centre;  // bound centre - eye
  double eye_q;        // |eye_to_centre|² - radius²
  Vec3 light_local;    // direction to the light in the body frame
  int row0, row1, col0, col1;  // pixels whose rays can meet the bound (inclusive; empty if row0 > row1)
};

// Pixel range [lo, hi] (inclusive) whose centres lie within the angular
// interval that a circle of radius r at (c, z) in a 2-D slice of camera space
// subtends from the eye: the exact extent of a sphere's perspective image
// along one image axis, widened by one pixel for rounding.
inline void pixel_extent(double c, double z, double r, double focal, int pixels, int* lo, int* hi) {
  *lo = 0;
  *hi = pixels - 1;
  if (z <= -r) {  // wholly behind the eye: no pixel's ray reaches it
    *lo = 1;
    *hi = 0;
    return;
  }
  const double rho = std::hypot(c, z);
  if (z < r || rho <= r) return;  // straddles the eye plane: keep every pixel
  const double centre = std::atan2(c, z), half = std::asin(r / rho);
  constexpr double kQuarter = 1.5707963267948966;
  if (centre - half > -kQuarter) *lo = std::max(*lo, static_cast<int>(std::floor((0.5 + focal * std::tan(centre - half)) * pixels - 0.5)) - 1);
  if (centre + half < kQuarter) *hi = std::min(*hi, static_cast<int>(std::ceil((0.5 + focal * std::tan(centre + half)) * pixels - 0.5)) + 1);
}

inline PreparedBody prepare(const Body& b, const Camera& cam, const Vec3& to_light, int width, int height) {
  PreparedBody p;
  p.Rt = b.pose.R.transpose();
  p.t = b.pose.t;
  p.bound = body_bound(b);
  p.radius2 = p.bound.radius * p.bound.radius;
  const Vec3& eye = cam.pose.t;
  p.eye_local = p.Rt * (eye - p.t);
  p.eye_to_centre = p.bound.centre - eye;
  p.eye_q = p.eye_to_centre.squaredNorm() - p.radius2;
  p.light_local = p.Rt * to_light;
  const Vec3 c = cam.pose.rotate_inverse(p.eye_to_centre);  // bound centre, camera frame
  pixel_extent(c.x(), c.z(), p.bound.radius, cam.fx, width, &p.col0, &p.col1);
  pixel_extent(c.y(), c.z(), p.bound.radius, cam.fy, height, &p.row0, &p.row1);
  return p;
}

// Nearest hit of the primary ray of pixel (row, col) with unit direction d.
inline int cast_primary(const Body* bodies, const PreparedBody* prep, int n, int row, int col, const Vec3& d,
                        LocalHit* out) {
  LocalHit best{std::numeric_limits<double>::infinity(), Vec3::Zero()};
  int which = -1;
  for (int i = 0; i < n; ++i) {
    const PreparedBody& p = prep[i];
    if (row < p.row0 || row > p.row1 || col < p.col0 || col > p.col1) continue;
    if (p.eye_q > 0) {  // eye outside the bound: skip it if the ray misses or it starts beyond the nearest hit
      const double b = p.eye_to_centre.dot(d);
      const double disc = b * b - p.eye_q;
      if (b <= 0 || disc < 0 || b - std::sqrt(disc) >= best.t) continue;
    }
    const double before = best.t;
    hit_local(bodies[i], p.eye_local, p.Rt * d, kRayMin, best);
    if (best.t < before) which = i;
  }
  *out = best;
  return which;
}

// Whether anything lies between point o and the light (direction to_light).
inline bool cast_shadow(const Body* bodies, const PreparedBody* prep, int n, const Vec3& o, const Vec3& to_light) {
  for (int i = 0; i < n; ++i) {
    const PreparedBody& p = prep[i];
    const Vec3 oc = p.bound.centre - o;
    const double b = oc.dot(to_light), q = oc.squaredNorm() - p.radius2;
    if (q > 0 && (b <= 0 || b * b < q)) continue;
    LocalHit best{std::numeric_limits<double>::infinity(), Vec3::Zero()};
    hit_local(bodies[i], p.Rt * (o - p.t), p.light_local, kRayMin, best);
    if (best.t < std::numeric_limits<double>::infinity()) return true;
  }
  return false;
}

inline Hit make_hit(const Body& b, int index, const Vec3& o, const Vec3& d, const LocalHit& lh) {
  Hit h;
  h.t = lh.t;
  h.body = index;
  h.point = o + lh.t * d;
  Vec3 n = b.pose.rotate(lh.n);  // unit: lh.n is, and R is a rotation
  if (n.dot(d) > 0) n = -n;
  h.normal = n;
  h.local = b.pose.apply_inverse(h.point);
  h.local_normal = b.pose.rotate_inverse(n);
  return h;
}

// x^e for x in [0, 1]: binary powering when e is a small whole number (the
// usual case; several times cheaper than std::pow), std::pow otherwise.
inline double power(double x, double e) {
  if (e >= 0 && e <= 1024 && e == std::floor(e)) {
    double r = 1.0, b = x;
    for (auto k = static_cast<unsigned>(e); k > 0; k >>= 1, b *= b)
      if (k & 1u) r *= b;
    return r;
  }
  return std::pow(x, e);
}

inline uint8_t to_u8(double linear, bool gamma) {
  double c = std::clamp(linear, 0.0, 1.0);
  if (gamma) c = std::sqrt(c);
  return static_cast<uint8_t>(c * 255.0 + 0.5);
}

}  // namespace render_detail

inline std::optional<Hit> raycast(const SceneState& scene, const Vec3& origin, const Vec3& dir, double tmax) {
  double len = dir.norm();
  if (!(len > 0) || !std::isfinite(len)) throw std::runtime_error("raycast: expected a finite non-zero direction");
  Vec3 d = dir / len;
  render_detail::LocalHit lh;
  int i = render_detail::cast(scene.bodies.data(), static_cast<int>(scene.bodies.size()), origin, d, tmax, &lh);
  if (i < 0) return std::nullopt;
  return render_detail::make_hit(scene.bodies[static_cast<size_t>(i)], i, origin, d, lh);
}

inline Vec3 camera_ray(const Camera& camera, double u, double v) {
  Vec3 dc((u - 0.5) / camera.fx, (v - 0.5) / camera.fy, 1.0);
  return camera.pose.rotate(dc).normalized();
}

inline bool project(const Camera& camera, const Vec3& world, double* u, double* v, double* depth) {
  Vec3 p = camera.pose.apply_inverse(world);
  if (!(p.z() > camera.znear)) return false;
  if (u) *u = 0.5 + camera.fx * p.x() / p.z();
  if (v) *v = 0.5 + camera.fy * p.y() / p.z();
  if (depth) *depth = p.z();
  return true;
}

inline Frame render(const SceneState& scene, int width, int height, const RenderOptions& options) {
  if (width < 1 || height < 1 || width > 8192 || height > 8192)
    throw std::runtime_error("render: expected a size between 1x1 and 8192x8192, got " + std::to_string(width) +
                             "x" + std::to_string(height));
  if (options.supersample < 1 || options.supersample > 8)  // at most 64 samples a pixel
    throw std::runtime_error("render: supersample must be between 1 and 8, got " + std::to_string(options.supersample));
  const int n = static_cast<int>(scene.bodies.size());
  for (const Body& b : scene.bodies)
    if (b.id < 0) throw std::runtime_error("render: body ids must be >= 0 (-1 marks empty pixels), got " + std::to_string(b.id));

  Frame f;
  f.width = width;
  f.height = height;
  f.rgb = strata::Tensor<uint8_t>(strata::Shape{height, width, 3});
  f.depth = strata::Tensor<float>(strata::Shape{height, width});
  f.normal = strata::Tensor<float>(strata::Shape{height, width, 3});
  f.point = strata::Tensor<float>(strata::Shape{height, width, 3});
  f.id = strata::Tensor<int32_t>(strata::Shape{height, width});
  uint8_t* rgb = f.rgb.data();
  float* depth = f.depth.data();
  float* normal = f.normal.data();
  float* point = f.point.data();
  int32_t* ids = f.id.data();

  const Camera& cam = scene.camera;
  const Light& light = scene.light;
  const Vec3 to_light = -light.direction.normalized();
  const Body* bodies = scene.bodies.data();
  std::vector<render_detail::PreparedBody> prepared(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i)
    prepared[static_cast<size_t>(i)] = render_detail::prepare(bodies[i], cam, to_light, width, height);
  const render_detail::PreparedBody* prep = prepared.data();
  const Vec3 eye = cam.pose.t;
  // Highlights weaker than 1e-5 are skipped (and their pow with them).
  const double spec_cut = std::pow(1e-5, 1.0 / std::max(options.shininess, 1e-3));
  const int64_t grain = std::max<int64_t>(1, 1024 / width);  // ~1k pixels per chunk
  uint8_t background[3];
  for (int c = 0; c < 3; ++c) background[c] = render_detail::to_u8(scene.background[c], options.gamma);

  // Linear colour of the hit (k, lh) of the primary ray d.
  auto shade = [&](int k, const render_detail::LocalHit& lh, const Vec3& d) -> Vec3 {
    const Body& b = bodies[k];
    const Hit h = render_detail::make_hit(b, k, eye, d, lh);
    const Vec3 a = albedo(b.material, h.local);
    const double ndl = h.normal.dot(to_light);
    double lit = 0.0, spec = 0.0;
    if (ndl > 0) {
      bool shadowed = false;
      if (options.shadows) shadowed = render_detail::cast_shadow(bodies, prep, n, h.point + 1e-5 * h.normal, to_light);
      if (!shadowed) {
        lit = light.diffuse * ndl;
        const Vec3 half = (to_light - d).normalized();
        const double ndh = h.normal.dot(half);
        if (ndh > spec_cut && b.material.specular > 0)
          spec = b.material.specular * light.diffuse * render_detail::power(ndh, options.shininess);
      }
    }
    return light.color.cwiseProduct(a * (light.ambient + lit) + Vec3::Constant(spec));
  };
  const int ss = options.supersample;

  strata::parallel_for(height, grain, [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) {
      const double v = (static_cast<double>(i) + 0.5) / height;
      for (int64_t j = 0; j < width; ++j) {
        const int64_t px = i * width + j;
        const double u = (static_cast<double>(j) + 0.5) / width;
        const Vec3 d = camera_ray(cam, u, v);
        render_detail::LocalHit lh;
        const int row = static_cast<int>(i), col = static_cast<int>(j);
        const int k = render_detail::cast_primary(bodies, prep, n, row, col, d, &lh);
        if (k < 0) {
          for (int c = 0; c < 3; ++c) {
            normal[3 * px + c] = 0.f;
            point[3 * px + c] = 0.f;
          }
          depth[px] = 0.f;
          ids[px] = -1;
        } else {
          const Hit h = render_detail::make_hit(bodies[k], k, eye, d, lh);
          const Vec3 nc = cam.pose.rotate_inverse(h.normal);
          for (int c = 0; c < 3; ++c) {
            normal[3 * px + c] = static_cast<float>(nc[c]);
            point[3 * px + c] = static_cast<float>(h.point[c]);
          }
          depth[px] = static_cast<float>((h.point - eye).dot(cam.pose.R.col(2)));
          ids[px] = bodies[k].id;
        }
        if (ss == 1) {
          if (k < 0) {
            for (int c = 0; c < 3; ++c) rgb[3 * px + c] = background[c];
          } else {
            const Vec3 lin = shade(k, lh, d);
            for (int c = 0; c < 3; ++c) rgb[3 * px + c] = render_detail::to_u8(lin[c], options.gamma);
          }
          continue;
        }
        // The sub-samples' rays stay inside the pixel, so the pixel's bound
        // rectangles (prepare) still hold every body they can meet. Where every
        // sub-sample meets the centre's body the pixel holds no silhouette, and
        // the centre's shading stands for all of them: the edges that move with
        // the gripper and the bowl are what must move smoothly, and shading each
        // sub-sample would cost a shadow ray and a texture lookup apiece.
        Vec3 sum = Vec3::Zero();
        constexpr int kMaxSamples = 64;
        int sub_body[kMaxSamples];
        render_detail::LocalHit sub_hit[kMaxSamples];
        Vec3 sub_dir[kMaxSamples];
        bool edge = false;
        for (int a = 0; a < ss; ++a)
          for (int c = 0; c < ss; ++c) {
            const int s = a * ss + c;
            const double su = (static_cast<double>(j) + (c + 0.5) / ss) / width;
            const double sv = (static_cast<double>(i) + (a + 0.5) / ss) / height;
            sub_dir[s] = camera_ray(cam, su, sv);
            sub_body[s] = render_detail::cast_primary(bodies, prep, n, row, col, sub_dir[s], &sub_hit[s]);
            edge = edge || sub_body[s] != k;
          }
        if (!edge) {
          sum = k < 0 ? scene.background : shade(k, lh, d);
        } else {
          for (int s = 0; s < ss * ss; ++s)
            sum += sub_body[s] < 0 ? scene.background : shade(sub_body[s], sub_hit[s], sub_dir[s]);
          sum /= static_cast<double>(ss * ss);
        }
        for (int c = 0; c < 3; ++c) rgb[3 * px + c] = render_detail::to_u8(sum[c], options.gamma);
      }
    }
  });
  return f;
}

}  // namespace geolam
