#pragma once
// A hand-like manipulator of primitives: a palm box, four finger cylinders,
// a thumb and a forearm (sleeve), posed rigidly from one hand pose plus a
// finger curl. It stands in for a human hand in action-free clips: what
// matters is that it occludes, casts shadows, varies in appearance and moves
// objects, not anatomy.
//
// Hand frame: origin at the palm centre, x across the palm, y along the
// fingers, z out of the back of the hand (palm down when z is world up).
// The hand pose recorded in a clip's evaluation record is this frame.
#include <algorithm>
#include <array>
#include <cmath>
#include <Eigen/Geometry>

#include "sampler.hpp"
#include "scene.hpp"

namespace geolam {

struct HandAppearance {
  Material skin;     // palm, fingers and thumb (skin or a glove)
  Material sleeve;   // forearm
  double scale = 1.0;  // overall size (adult hands vary by about ±15%)
  bool left = false;   // left hands have the thumb on +x
};

struct HandPose {
  Vec3 position = Vec3::Zero();  // palm centre, world
  Mat3 rotation = Mat3::Identity();  // hand frame -> world
  double curl = 0.0;  // finger bend, radians (0 = straight, ~1 = grasping)

  Pose pose() const { return {rotation, position}; }
};

// Dimensions at scale 1, metres.
struct HandGeometry {
  static constexpr double palm_half_width = 0.04, palm_half_length = 0.045, palm_half_thickness = 0.012;
  static constexpr double finger_radius = 0.0085;
  static constexpr std::array<double, 4> finger_half_length{0.030, 0.036, 0.034, 0.027};  // index .. little
  static constexpr double thumb_radius = 0.0095, thumb_half_length = 0.024;
  static constexpr double forearm_radius = 0.027, forearm_half_length = 0.14;
  static constexpr double forearm_rise = 0.44;  // radians the forearm rises behind the wrist
};

// Parts in order: palm, index, middle, ring, little, thumb, forearm.
inline constexpr int kHandParts = 7;

// The hand's bodies at `pose`, ids first_id .. first_id + 6, role Hand.
std::array<Body, kHandParts> hand_bodies(const HandAppearance& look, const HandPose& pose, int first_id);
// Farthest horizontal extent of palm, fingers and thumb (not the forearm)
// from the palm centre along unit horizontal world direction dir.
double hand_support(const HandAppearance& look, const HandPose& pose, const Vec3& dir);
// Key points (hand frame) with radii that outline palm, fingers and thumb; for contact tests.
struct HandOutline {
  std::array<Vec3, 16> points;
  std::array<double, 16> radius;
  int count = 0;
};
HandOutline hand_outline(const HandAppearance& look, double curl);

HandAppearance random_hand_appearance(Sampler& rng);

// ---------------------------------------------------------------- inline definitions

namespace hand_detail {

// The rotation about z × a that takes z to unit a (a half turn about x if a = -z).
// Closed form: Eigen's FromTwoVectors would pull in an SVD for the antiparallel case.
inline Mat3 rotation_from_z(const Vec3& a) {
  const Vec3 axis = Vec3::UnitZ().cross(a);
  const double s = axis.norm(), c = a.z();
  if (s < 1e-12) return c > 0 ? Mat3::Identity() : Mat3(Eigen::AngleAxisd(3.14159265358979323846, Vec3::UnitX()));
  return Eigen::AngleAxisd(std::atan2(s, c), axis / s).toRotationMatrix();
}

// A cylinder of half length h from `base` along unit `axis` (hand frame).
inline Pose segment_pose(const Vec3& base, const Vec3& axis, double h) {
  Pose p;
  p.R = rotation_from_z(axis);
  p.t = base + h * axis;
  return p;
}

inline double finger_x(int i) { return HandGeometry::palm_half_width * (-0.75 + 0.5 * i); }

inline Vec3 finger_axis(double curl) { return Vec3(0.0, std::cos(curl), -std::sin(curl)); }

inline double thumb_side(const HandAppearance& look) { return look.left ? 1.0 : -1.0; }

inline Vec3 thumb_base(const HandAppearance& look, double s) {
  return s * Vec3(thumb_side(look) * HandGeometry::palm_half_width * 0.9, -0.2 * HandGeometry::palm_half_length,
                  -0.3 * HandGeometry::palm_half_thickness);
}
inline Vec3 thumb_axis(const HandAppearance& look, double curl) {
  return Vec3(thumb_side(look) * 0.75, 0.62, -0.2 - 0.35 * curl).normalized();
}

}  // namespace hand_detail

inline std::array<Body, kHandParts> hand_bodies(const HandAppearance& look, const HandPose& pose, int first_id) {
  using G = HandGeometry;
  const double s = look.scale;
  std::array<Pose, kHandParts> local;
  std::array<Vec3, kHandParts> size;
  local[0] = Pose{};
  size[0] = s * Vec3(G::palm_half_width, G::palm_half_length, G::palm_half_thickness);
  const Vec3 fa = hand_detail::finger_axis(pose.curl);
  for (int i = 0; i < 4; ++i) {
    const double h = s * G::finger_half_length[static_cast<size_t>(i)], r = s * G::finger_radius;
    // Overlap the palm a little so no gap opens at the knuckles.
    Vec3 base(s * hand_detail::finger_x(i), s * G::palm_half_length - 0.5 * r, -0.2 * s * G::palm_half_thickness);
    local[static_cast<size_t>(1 + i)] = hand_detail::segment_pose(base, fa, h);
    size[static_cast<size_t>(1 + i)] = Vec3(r, r, h);
  }
  local[5] = hand_detail::segment_pose(hand_detail::thumb_base(look, s), hand_detail::thumb_axis(look, pose.curl),
                                       s * G::thumb_half_length);
  size[5] = s * Vec3(G::thumb_radius, G::thumb_radius, G::thumb_half_length);
  const Vec3 arm_axis(0.0, -std::cos(G::forearm_rise), std::sin(G::forearm_rise));
  local[6] = hand_detail::segment_pose(Vec3(0.0, -s * G::palm_half_length * 0.8, 0.0), arm_axis,
                                       s * G::forearm_half_length);
  size[6] = s * Vec3(G::forearm_radius, G::forearm_radius, G::forearm_half_length);

  const Pose hp = pose.pose();
  std::array<Body, kHandParts> out;
  for (int i = 0; i < kHandParts; ++i) {
    Body& b = out[static_cast<size_t>(i)];
    b.id = first_id + i;
    b.role = BodyRole::Hand;
    b.shape = i == 0 ? ShapeKind::Box : ShapeKind::Cylinder;
    b.size = size[static_cast<size_t>(i)];
    b.material = i == 6 ? look.sleeve : look.skin;
    b.pose = hp * local[static_cast<size_t>(i)];
  }
  return out;
}

inline HandOutline hand_outline(const HandAppearance& look, double curl) {
  using G = HandGeometry;
  const double s = look.scale;
  HandOutline o;
  auto add = [&](const Vec3& p, double r) {
    o.points[static_cast<size_t>(o.count)] = p;
    o.radius[static_cast<size_t>(o.count)] = r;
    ++o.count;
  };
  for (double x : {-1.0, 1.0})
    for (double y : {-1.0, 1.0}) add(s * Vec3(x * G::palm_half_width, y * G::palm_half_length, 0.0), 0.0);
  const Vec3 fa = hand_detail::finger_axis(curl);
  for (int i = 0; i < 4; ++i) {
    Vec3 base(s * hand_detail::finger_x(i), s * G::palm_half_length, 0.0);
    add(base + 2.0 * s * G::finger_half_length[static_cast<size_t>(i)] * fa, s * G::finger_radius);
  }
  add(hand_detail::thumb_base(look, s) + 2.0 * s * G::thumb_half_length * hand_detail::thumb_axis(look, curl),
      s * G::thumb_radius);
  return o;
}

inline double hand_support(const HandAppearance& look, const HandPose& pose, const Vec3& dir) {
  const HandOutline o = hand_outline(look, pose.curl);
  const Vec3 d = pose.rotation.transpose() * dir;
  const Vec3 dh(d.x(), d.y(), 0.0);
  double best = 0.0;
  for (int i = 0; i < o.count; ++i)
    best = std::max(best, o.points[static_cast<size_t>(i)].dot(dh) + o.radius[static_cast<size_t>(i)]);
  return best;
}

inline HandAppearance random_hand_appearance(Sampler& rng) {
  HandAppearance h;
  h.scale = rng.uniform(0.85, 1.15);
  h.left = rng.bernoulli(0.3);
  if (rng.bernoulli(0.2)) {  // a glove: blue or purple nitrile, white cotton, black
    const double p = rng.uniform();
    h.skin.color = p < 0.5 ? hsv_color(rng.uniform(0.55, 0.75), rng.uniform(0.4, 0.8), rng.uniform(0.5, 0.9))
                   : p < 0.8 ? hsv_color(0.0, 0.0, rng.uniform(0.8, 0.95))
                             : hsv_color(0.0, 0.0, rng.uniform(0.1, 0.25));
    h.skin.specular = rng.uniform(0.2, 0.5);
    h.skin.pattern = Pattern::Solid;
  } else {  // skin tones from light to dark (hue of red-orange, varied value)
    h.skin.color = hsv_color(rng.uniform(0.03, 0.09), rng.uniform(0.3, 0.6), rng.uniform(0.35, 0.95));
    h.skin.color2 = h.skin.color * rng.uniform(0.8, 0.92);
    h.skin.pattern = Pattern::Noise;
    h.skin.scale = rng.uniform(0.008, 0.015);
    h.skin.specular = rng.uniform(0.05, 0.15);
  }
  h.skin.seed = rng.bits();
  h.sleeve.color = hsv_color(rng.uniform(), rng.uniform(0.0, 0.8), rng.uniform(0.2, 0.9));
  h.sleeve.color2 = h.sleeve.color * rng.uniform(0.5, 0.8);
  h.sleeve.pattern = rng.bernoulli(0.3) ? Pattern::Stripes : Pattern::Solid;
  h.sleeve.scale = rng.uniform(0.01, 0.03);
  h.sleeve.seed = rng.bits();
  h.sleeve.specular = 0.05;
  return h;
}

}  // namespace geolam
