// The ray caster and renderer against analytic geometry: depths, normals,
// ids, occlusion and projection follow from the shapes' equations, so each
// check has an exact expected value.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <strata/core/parallel.hpp>

#include "geolam/world/human.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/tabletop.hpp"
#include "geolam/world/texture.hpp"

using namespace geolam;

namespace {

Body make_body(int id, ShapeKind shape, const Vec3& size, const Vec3& position, const Mat3& R = Mat3::Identity()) {
  Body b;
  b.id = id;
  b.shape = shape;
  b.size = size;
  b.pose.t = position;
  b.pose.R = R;
  return b;
}

// A scene without a table, camera at `eye` looking at `target`.
SceneState empty_scene(const Vec3& eye, const Vec3& target, double fov = 40.0) {
  SceneState s;
  s.camera = Camera::look_at(eye, target, fov);
  return s;
}

int pixel_index(const Frame& f, int row, int col) { return row * f.width + col; }

template <class T>
bool same_bytes(const strata::Tensor<T>& a, const strata::Tensor<T>& b) {
  return a.numel() == b.numel() && std::memcmp(a.data(), b.data(), static_cast<size_t>(a.numel()) * sizeof(T)) == 0;
}

bool same_frame(const Frame& a, const Frame& b) {
  return same_bytes(a.rgb, b.rgb) && same_bytes(a.depth, b.depth) && same_bytes(a.normal, b.normal) &&
         same_bytes(a.point, b.point) && same_bytes(a.id, b.id);
}

}  // namespace

TEST(Render, SphereCentreDepthIsDistanceMinusRadius) {
  const double r = 0.07, dist = 0.9;
  SceneState s = empty_scene(Vec3(dist, 0.1, 0.2), Vec3(0, 0.1, 0.2));
  s.bodies.push_back(make_body(3, ShapeKind::Sphere, Vec3(r, r, r), Vec3(0, 0.1, 0.2)));
  Frame f = render(s, 33, 33);  // odd size: the centre pixel's ray is the optical axis
  const int c = pixel_index(f, 16, 16);
  EXPECT_NEAR(f.depth.data()[c], dist - r, 1e-6);
  EXPECT_EQ(f.id.data()[c], 3);
  // Facing the camera: the camera-frame normal is -z.
  EXPECT_NEAR(f.normal.data()[3 * c + 2], -1.0, 1e-6);
  EXPECT_NEAR(f.point.data()[3 * c + 0], r, 1e-6);
  // The corners see nothing.
  EXPECT_EQ(f.id.data()[0], -1);
  EXPECT_EQ(f.depth.data()[0], 0.f);
}

TEST(Render, BoxFaceNormalAndSlabDistance) {
  // Box yawed by 30 degrees: a ray along its local -x axis hits the +x face.
  const Mat3 R = rot_z(30.0 * 3.14159265358979323846 / 180.0);
  SceneState s;
  s.bodies.push_back(make_body(0, ShapeKind::Box, Vec3(0.05, 0.03, 0.02), Vec3(0.2, -0.1, 0.02), R));
  const Vec3 face = R.col(0);
  const Vec3 origin = Vec3(0.2, -0.1, 0.02) + 0.5 * face;
  auto hit = raycast(s, origin, -face);
  ASSERT_TRUE(hit.has_value());
  EXPECT_NEAR(hit->t, 0.5 - 0.05, 1e-12);
  EXPECT_NEAR((hit->normal - face).norm(), 0.0, 1e-12);
  EXPECT_NEAR((hit->local_normal - Vec3::UnitX()).norm(), 0.0, 1e-12);
  EXPECT_NEAR(hit->local.x(), 0.05, 1e-12);
  // From inside, the ray hits the exit face and the normal still faces the origin.
  auto inside = raycast(s, Vec3(0.2, -0.1, 0.02), Vec3(0, 0, 1));
  ASSERT_TRUE(inside.has_value());
  EXPECT_NEAR(inside->t, 0.02, 1e-12);
  EXPECT_NEAR(inside->normal.z(), -1.0, 1e-12);
  // A ray passing beside the box misses.
  EXPECT_FALSE(raycast(s, origin + Vec3(0, 0, 0.05), -face).has_value());
}

TEST(Render, CylinderSideCapAndPlaneFromBelow) {
  SceneState s;
  s.bodies.push_back(make_body(0, ShapeKind::Cylinder, Vec3(0.03, 0.03, 0.05), Vec3(0, 0, 0.05)));
  auto side = raycast(s, Vec3(1.0, 0.01, 0.06), Vec3(-1, 0, 0));
  ASSERT_TRUE(side.has_value());
  EXPECT_NEAR(side->t, 1.0 - std::sqrt(0.03 * 0.03 - 0.01 * 0.01), 1e-12);
  EXPECT_NEAR(side->normal.z(), 0.0, 1e-12);
  auto cap = raycast(s, Vec3(0.01, 0.0, 1.0), Vec3(0, 0, -1));
  ASSERT_TRUE(cap.has_value());
  EXPECT_NEAR(cap->point.z(), 0.10, 1e-12);
  EXPECT_NEAR(cap->normal.z(), 1.0, 1e-12);

  // The table is seen from above only.
  SceneState t;
  t.bodies.push_back(make_body(0, ShapeKind::Plane, Vec3(0.5, 0.5, 0), Vec3::Zero()));
  EXPECT_TRUE(raycast(t, Vec3(0.1, 0.1, 1.0), Vec3(0, 0, -1)).has_value());
  EXPECT_FALSE(raycast(t, Vec3(0.1, 0.1, -1.0), Vec3(0, 0, 1)).has_value());
  EXPECT_FALSE(raycast(t, Vec3(0.6, 0.1, 1.0), Vec3(0, 0, -1)).has_value());  // beyond its edge
}

TEST(Render, BowlInsideIsVisibleFromAbove) {
  const double R = 0.06, w = 0.006, H = 0.05;
  SceneState s = empty_scene(Vec3(0, 0, 1.0), Vec3(0, 0, 0), 30.0);
  s.bodies.push_back(make_body(5, ShapeKind::Bowl, Vec3(R, w, H), Vec3::Zero()));
  Frame f = render(s, 31, 31);
  const int c = pixel_index(f, 15, 15);
  // Straight down the axis, the first surface is the inner bottom at z = w.
  EXPECT_EQ(f.id.data()[c], 5);
  EXPECT_NEAR(f.depth.data()[c], 1.0 - w, 1e-6);
  EXPECT_NEAR(f.point.data()[3 * c + 2], w, 1e-6);
  // Analytically: a vertical ray at radius ρ inside the opening meets the inner sphere.
  const double rho = 0.03, Ri = R - w;
  auto in = raycast(s, Vec3(rho, 0, 1.0), Vec3(0, 0, -1));
  ASSERT_TRUE(in.has_value());
  EXPECT_NEAR(in->point.z(), R - std::sqrt(Ri * Ri - rho * rho), 1e-12);
  EXPECT_GT(in->normal.z(), 0.0);  // faces up, toward the ray origin
  // The rim annulus at z = H.
  const double rim = 0.5 * (std::sqrt(Ri * Ri - (H - R) * (H - R)) + std::sqrt(R * R - (H - R) * (H - R)));
  auto top = raycast(s, Vec3(rim, 0, 1.0), Vec3(0, 0, -1));
  ASSERT_TRUE(top.has_value());
  EXPECT_NEAR(top->point.z(), H, 1e-12);
  EXPECT_NEAR(top->normal.z(), 1.0, 1e-12);
  // From the side below the rim, the outer wall.
  const double z0 = 0.03;
  auto out = raycast(s, Vec3(1.0, 0, z0), Vec3(-1, 0, 0));
  ASSERT_TRUE(out.has_value());
  EXPECT_NEAR(out->point.x(), std::sqrt(R * R - (R - z0) * (R - z0)), 1e-12);
  EXPECT_GT(out->normal.x(), 0.0);
  // Above the rim the side ray passes over the wall and enters the bowl's opening, hitting nothing solid.
  EXPECT_FALSE(raycast(s, Vec3(1.0, 0, H + 0.001), Vec3(-1, 0, 0)).has_value());
}

TEST(Render, BoxOccludesTheSphereBehindIt) {
  SceneState s = empty_scene(Vec3(1.0, 0, 0.1), Vec3(0, 0, 0.1));
  s.bodies.push_back(make_body(1, ShapeKind::Sphere, Vec3(0.05, 0.05, 0.05), Vec3(0, 0, 0.1)));
  s.bodies.push_back(make_body(2, ShapeKind::Box, Vec3(0.02, 0.02, 0.02), Vec3(0.4, 0, 0.1)));
  Frame f = render(s, 33, 33);
  const int c = pixel_index(f, 16, 16);
  EXPECT_EQ(f.id.data()[c], 2);
  EXPECT_NEAR(f.depth.data()[c], 1.0 - 0.42, 1e-6);
  // The sphere still shows around the box, where nothing is in front of it.
  bool sphere_seen = false;
  for (int i = 0; i < 33 * 33; ++i) sphere_seen |= f.id.data()[i] == 1;
  EXPECT_TRUE(sphere_seen);
  // raycast agrees, and stops before tmax.
  auto hit = raycast(s, Vec3(1.0, 0, 0.1), Vec3(-1, 0, 0));
  ASSERT_TRUE(hit.has_value());
  EXPECT_EQ(hit->body, 1);  // index of the box
  EXPECT_FALSE(raycast(s, Vec3(1.0, 0, 0.1), Vec3(-1, 0, 0), 0.5).has_value());
}

TEST(Render, ProjectInvertsTheRayOfEveryPixel) {
  SceneState s = make_tabletop(TabletopConfig{}, uint64_t{7});
  Frame f = render(s, 40, 30);
  int checked = 0;
  for (int i = 0; i < f.height; ++i)
    for (int j = 0; j < f.width; ++j) {
      const int p = pixel_index(f, i, j);
      if (f.id.data()[p] < 0) continue;
      Vec3 w(f.point.data()[3 * p], f.point.data()[3 * p + 1], f.point.data()[3 * p + 2]);
      double u, v, d;
      ASSERT_TRUE(project(s.camera, w, &u, &v, &d));
      EXPECT_NEAR(u, (j + 0.5) / f.width, 2e-5);
      EXPECT_NEAR(v, (i + 0.5) / f.height, 2e-5);
      EXPECT_NEAR(d, f.depth.data()[p], 1e-5);
      ++checked;
    }
  EXPECT_GT(checked, 600);  // most of the frame is table
  // camera_ray and project are inverse: a point along the ray projects back.
  Vec3 dir = camera_ray(s.camera, 0.3, 0.7);
  double u, v;
  ASSERT_TRUE(project(s.camera, s.camera.pose.t + 0.8 * dir, &u, &v, nullptr));
  EXPECT_NEAR(u, 0.3, 1e-12);
  EXPECT_NEAR(v, 0.7, 1e-12);
  EXPECT_FALSE(project(s.camera, s.camera.pose.t - 0.8 * dir, &u, &v, nullptr));  // behind the camera
}

// render() culls bodies by their projected bounds; raycast() tests every
// body. Both must see the same surface at every pixel, including bodies near
// the image border and the hand's forearm reaching toward the camera.
TEST(Render, AgreesWithRaycastAtEveryPixel) {
  HumanClipConfig cfg;
  cfg.frames = 8;
  for (uint64_t seed = 0; seed < 3; ++seed) {
    const SceneState s = make_human_clip(cfg, seed).states[5];
    const Frame f = render(s, 37, 29);
    for (int i = 0; i < f.height; ++i)
      for (int j = 0; j < f.width; ++j) {
        const int p = pixel_index(f, i, j);
        auto hit = raycast(s, s.camera.pose.t, camera_ray(s.camera, (j + 0.5) / f.width, (i + 0.5) / f.height));
        ASSERT_EQ(f.id.data()[p], hit ? s.bodies[hit->body].id : -1) << "pixel " << i << "," << j;
        if (hit) {
          EXPECT_NEAR(f.point.data()[3 * p + 2], hit->point.z(), 1e-6);
        }
      }
  }
}

TEST(Render, IdMapShowsEachObjectAtItsProjection) {
  SceneState s = empty_scene(Vec3(0.8, 0, 0.6), Vec3(0, 0, 0));
  s.bodies.push_back(make_body(0, ShapeKind::Plane, Vec3(0.5, 0.5, 0), Vec3::Zero()));
  s.bodies.push_back(make_body(11, ShapeKind::Sphere, Vec3(0.04, 0.04, 0.04), Vec3(0, 0.12, 0.04)));
  s.bodies.push_back(make_body(12, ShapeKind::Cylinder, Vec3(0.03, 0.03, 0.05), Vec3(0, -0.12, 0.05)));
  s.bodies.push_back(make_body(13, ShapeKind::Plate, Vec3(0.06, 0.06, 0.005), Vec3(-0.15, 0, 0.005)));
  Frame f = render(s, 64, 64);
  for (int k = 1; k < 4; ++k) {
    double u, v;
    ASSERT_TRUE(project(s.camera, s.bodies[k].pose.t + Vec3(0, 0, s.bodies[k].size.z() * 0.9), &u, &v, nullptr));
    const int col = static_cast<int>(u * 64), row = static_cast<int>(v * 64);
    EXPECT_EQ(f.id.data()[pixel_index(f, row, col)], s.bodies[k].id) << "body " << k;
  }
  // Looking along -x, the camera's right is world +y: the cylinder (-y) is left of the sphere (+y).
  double us, uc;
  project(s.camera, s.bodies[1].pose.t, &us, nullptr, nullptr);
  project(s.camera, s.bodies[2].pose.t, &uc, nullptr, nullptr);
  EXPECT_LT(uc, us);
}

TEST(Render, ShadowDarkensTheTableUnderAFloatingSphere) {
  SceneState s = empty_scene(Vec3(0.6, 0, 0.6), Vec3(0, 0, 0), 50.0);
  s.bodies.push_back(make_body(0, ShapeKind::Plane, Vec3(0.5, 0.5, 0), Vec3::Zero()));
  s.bodies.push_back(make_body(1, ShapeKind::Sphere, Vec3(0.05, 0.05, 0.05), Vec3(0, 0, 0.2)));
  s.light.direction = Vec3(0, 0, -1);
  RenderOptions lit;
  lit.shadows = false;
  Frame with = render(s, 48, 48), without = render(s, 48, 48, lit);
  int under = 0;
  for (int p = 0; p < 48 * 48; ++p) {
    if (with.id.data()[p] != 0) continue;
    const double x = with.point.data()[3 * p], y = with.point.data()[3 * p + 1];
    const double r = std::hypot(x, y);
    if (r < 0.03) {  // inside the shadow disc
      ++under;
      EXPECT_LT(with.rgb.data()[3 * p], without.rgb.data()[3 * p]);
    } else if (r > 0.07) {  // outside: shadows change nothing
      EXPECT_EQ(with.rgb.data()[3 * p], without.rgb.data()[3 * p]);
    }
  }
  EXPECT_GT(under, 0);
}

TEST(Render, BackgroundColourIsGammaEncoded) {
  SceneState s = empty_scene(Vec3(1, 0, 0), Vec3(0, 0, 0));
  s.background = Vec3(0.25, 0.0, 1.0);
  Frame f = render(s, 4, 3);
  EXPECT_EQ(f.rgb.data()[0], 128);  // sqrt(0.25) · 255 rounded
  EXPECT_EQ(f.rgb.data()[1], 0);
  EXPECT_EQ(f.rgb.data()[2], 255);
  RenderOptions linear;
  linear.gamma = false;
  EXPECT_EQ(render(s, 4, 3, linear).rgb.data()[0], 64);
}

TEST(Render, DeterministicAcrossThreadsAndSeeds) {
  SceneState a = make_tabletop(TabletopConfig{}, uint64_t{11});
  const int old = strata::get_num_threads();
  strata::set_num_threads(1);
  Frame one = render(a, 48, 64);  // 64 rows: several chunks, so two threads split the work
  strata::set_num_threads(2);
  Frame two = render(a, 48, 64);
  strata::set_num_threads(old);
  EXPECT_TRUE(same_frame(one, two));
  EXPECT_TRUE(same_frame(one, render(make_tabletop(TabletopConfig{}, uint64_t{11}), 48, 64)));
  EXPECT_FALSE(same_bytes(one.rgb, render(make_tabletop(TabletopConfig{}, uint64_t{12}), 48, 64).rgb));
}

// A thin box seen from straight above whose +x edge falls at `edge_px`
// (pixel units along the image's x) of a 32×32 frame; thin, so that its
// side face adds under a hundredth of a pixel to the edge.
SceneState box_with_edge_at(double edge_px) {
  SceneState s = empty_scene(Vec3(0, 0, 1), Vec3(0, 0, 0));  // camera x is world x here
  const double top = 0.001, depth = 1.0 - top;
  const double x_edge = (edge_px / 32.0 - 0.5) / s.camera.fx * depth;
  Body b = make_body(0, ShapeKind::Box, Vec3(0.5, 0.5, top), Vec3(x_edge - 0.5, 0, 0));
  b.material.color = Vec3(1, 1, 1);
  s.bodies.push_back(b);
  s.background = Vec3(0, 0, 0);
  return s;
}

TEST(Render, SupersamplingMovesTheImageWithASubPixelShift) {
  // 10.1 -> 10.4 px crosses no pixel centre (10.5), so one sample per pixel
  // cannot see the move; it crosses the sub-sample at 10.25 of a 2×2 grid.
  RenderOptions one, four;
  one.supersample = 1;
  four.supersample = 2;
  const SceneState a = box_with_edge_at(10.1), b = box_with_edge_at(10.4);
  EXPECT_TRUE(same_bytes(render(a, 32, 32, one).rgb, render(b, 32, 32, one).rgb));
  const Frame fa = render(a, 32, 32, four), fb = render(b, 32, 32, four);
  EXPECT_FALSE(same_bytes(fa.rgb, fb.rgb));
  // The edge pixel (column 10) is partly covered: a value strictly between the box's and the background's.
  const int px = pixel_index(fb, 16, 10);
  const uint8_t box = fb.rgb.data()[3 * pixel_index(fb, 16, 5)], edge = fb.rgb.data()[3 * px];
  EXPECT_GT(edge, 0);
  EXPECT_LT(edge, box);
  // The exact maps stay those of the pixel centre, whatever the sampling.
  EXPECT_TRUE(same_bytes(fa.id, render(a, 32, 32, one).id));
  EXPECT_TRUE(same_bytes(fa.depth, render(a, 32, 32, one).depth));
  RenderOptions bad;
  bad.supersample = 0;
  EXPECT_THROW(render(a, 8, 8, bad), std::runtime_error);
}

TEST(Render, RejectsBadSizesAndIds) {
  SceneState s = empty_scene(Vec3(1, 0, 0), Vec3(0, 0, 0));
  EXPECT_THROW(render(s, 0, 10), std::runtime_error);
  EXPECT_THROW(render(s, 10, -1), std::runtime_error);
  s.bodies.push_back(make_body(-1, ShapeKind::Sphere, Vec3(0.1, 0.1, 0.1), Vec3::Zero()));
  EXPECT_THROW(render(s, 8, 8), std::runtime_error);
  EXPECT_THROW(raycast(s, Vec3(1, 0, 0), Vec3::Zero()), std::runtime_error);
}

TEST(Texture, PatternsAreFunctionsOfBodyCoordinatesAndSeed) {
  Material m;
  m.color = Vec3(1, 0, 0);
  m.color2 = Vec3(0, 0, 1);
  m.scale = 0.1;
  m.pattern = Pattern::Checker;
  EXPECT_EQ(albedo(m, Vec3(0.05, 0.05, 0.05)), m.color);
  EXPECT_EQ(albedo(m, Vec3(0.15, 0.05, 0.05)), m.color2);
  EXPECT_EQ(albedo(m, Vec3(-0.05, 0.05, 0.05)), m.color2);
  m.pattern = Pattern::Noise;
  m.seed = 1;
  const Vec3 p(0.123, 0.456, 0.789);
  const Vec3 a = albedo(m, p);
  EXPECT_EQ(a, albedo(m, p));
  // Between the two colours, and different for another seed.
  EXPECT_GE(a.x(), 0.0);
  EXPECT_LE(a.x(), 1.0);
  EXPECT_NEAR(a.x() + a.z(), 1.0, 1e-12);
  m.seed = 2;
  EXPECT_NE(albedo(m, p), a);
  m.pattern = Pattern::Solid;
  EXPECT_EQ(albedo(m, p), m.color);
}
