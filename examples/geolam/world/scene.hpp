#pragma once
// The synthetic 4D world's vocabulary: primitives, materials, rigid poses, a
// pinhole camera and a light, frozen at one instant (SceneState). A clip is a
// sequence of SceneStates whose bodies keep their index and id, so a surface
// point can be followed through time (the synthetic teacher does exactly
// that). Rendering and ray casting live in render.hpp.
//
// Conventions (used by every geolam header and documented in the README):
// - World frame: metres, z up, the table top is the plane z = 0.
// - Camera frame: OpenCV's, x right, y down, z forward (depth = z).
// - Image coordinates are normalized to [0,1]: u = 0.5 + fx·x/z, v = 0.5 + fy·y/z,
//   where fx, fy are the focal lengths divided by the image width/height; the
//   centre of pixel (row i, column j) of a W×H image is ((j+0.5)/W, (i+0.5)/H).
//   A camera is therefore the same at every resolution.
// - A Pose maps body (or camera) coordinates to world coordinates: x_w = R·x_b + t.
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace geolam {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

struct Pose {
  Mat3 R = Mat3::Identity();
  Vec3 t = Vec3::Zero();

  Vec3 apply(const Vec3& x) const { return R * x + t; }          // body -> world
  Vec3 apply_inverse(const Vec3& x) const { return R.transpose() * (x - t); }  // world -> body
  Vec3 rotate(const Vec3& d) const { return R * d; }
  Vec3 rotate_inverse(const Vec3& d) const { return R.transpose() * d; }
  Pose inverse() const { return {R.transpose(), -(R.transpose() * t)}; }
  Pose operator*(const Pose& o) const { return {R * o.R, R * o.t + t}; }
};

// Shapes are defined in their body frame:
//   Box       centred at the origin, half extents `size`.
//   Sphere    centred at the origin, radius size.x().
//   Cylinder  axis z, centred at the origin, radius size.x(), half height size.z().
//   Bowl      open spherical shell resting on its base: the part below z = size.z()
//             (rim height) of a sphere of radius size.x() centred at (0,0,size.x()),
//             wall thickness size.y(); inside and outside are both surfaces.
//   Plate     flat cylinder: radius size.x(), half height size.z() (thin).
//   Plane     the table: the z = 0 plane of its body frame, limited to
//             |x| <= size.x(), |y| <= size.y(); seen from above only.
enum class ShapeKind : int { Box, Sphere, Cylinder, Bowl, Plate, Plane };

// Procedural texture evaluated in body coordinates, so it moves with the body.
enum class Pattern : int { Solid, Checker, Stripes, Noise, Wood };
struct Material {
  Vec3 color{0.7, 0.7, 0.7};   // linear RGB in [0,1]
  Vec3 color2{0.3, 0.3, 0.3};  // second colour of the pattern
  Pattern pattern = Pattern::Solid;
  double scale = 0.05;         // pattern period, metres
  uint32_t seed = 0;           // for Noise/Wood
  double specular = 0.1;       // Blinn-Phong weight
};

// What a body is, for the evaluation records and the teacher (not for rendering).
enum class BodyRole : int { Table, Object, Hand, Gripper, Bowl, Plate, Distractor };

struct Body {
  int id = 0;  // stable within a clip; written to the per-pixel object-id map
  BodyRole role = BodyRole::Object;
  ShapeKind shape = ShapeKind::Box;
  Vec3 size{0.05, 0.05, 0.05};
  Material material;
  Pose pose;  // body -> world at this instant
};

struct Camera {
  Pose pose;        // camera -> world (camera frame: x right, y down, z forward)
  double fx = 1.0;  // focal length / image width
  double fy = 1.0;  // focal length / image height
  double znear = 0.01;

  // Camera placed at `eye`, looking at `target`, with world z up.
  static Camera look_at(const Vec3& eye, const Vec3& target, double fov_x_deg = 60.0, double aspect = 1.0);
};

struct Light {
  Vec3 direction{-0.3, -0.4, -1.0};  // direction the light travels (world), need not be unit
  Vec3 color{1.0, 1.0, 1.0};
  double ambient = 0.35;
  double diffuse = 0.75;
};

// One instant of a scene. bodies[i] keeps index i and id for a whole clip.
struct SceneState {
  std::vector<Body> bodies;
  Camera camera;
  Light light;
  Vec3 background{0.55, 0.62, 0.70};  // colour of rays that hit nothing
  double time = 0.0;                   // seconds
};

// Named so that clips can say what a body is.
const char* to_string(ShapeKind k);
const char* to_string(BodyRole r);

// ---------------------------------------------------------------- inline definitions

inline Camera Camera::look_at(const Vec3& eye, const Vec3& target, double fov_x_deg, double aspect) {
  Vec3 z = (target - eye).normalized();
  Vec3 up(0, 0, 1);
  if (std::abs(z.dot(up)) > 0.999) up = Vec3(0, 1, 0);
  Vec3 x = z.cross(up).normalized();  // right
  Vec3 y = z.cross(x);                // down
  Camera c;
  c.pose.R.col(0) = x;
  c.pose.R.col(1) = y;
  c.pose.R.col(2) = z;
  c.pose.t = eye;
  double half = fov_x_deg * 3.14159265358979323846 / 360.0;
  c.fx = 0.5 / std::tan(half);
  c.fy = c.fx * aspect;  // aspect = width / height
  return c;
}

inline const char* to_string(ShapeKind k) {
  switch (k) {
    case ShapeKind::Box: return "box";
    case ShapeKind::Sphere: return "sphere";
    case ShapeKind::Cylinder: return "cylinder";
    case ShapeKind::Bowl: return "bowl";
    case ShapeKind::Plate: return "plate";
    case ShapeKind::Plane: return "plane";
  }
  return "?";
}

inline const char* to_string(BodyRole r) {
  switch (r) {
    case BodyRole::Table: return "table";
    case BodyRole::Object: return "object";
    case BodyRole::Hand: return "hand";
    case BodyRole::Gripper: return "gripper";
    case BodyRole::Bowl: return "bowl";
    case BodyRole::Plate: return "plate";
    case BodyRole::Distractor: return "distractor";
  }
  return "?";
}

}  // namespace geolam
