// The geometry-motion tokenizer pinned by meaning: teacher outputs built
// analytically (a pinhole camera at the origin looking down +z and 3D points
// we place and move ourselves), then what the tokens must say — a static
// scene is exactly zero, a camera pan leaves no residual motion, one moving
// object shows its displacement (after the documented normalization) in its
// own region only, unreliable queries change nothing, query order does not
// matter, empty regions are zero and invalid. Plus the token file and its
// rejections, and one end-to-end run on a rendered scene with the exact
// synthetic teacher.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <numeric>
#include <string>
#include <vector>

#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/tokenizer/token_file.hpp"
#include "geolam/tokenizer/tokenizer.hpp"
#include "geolam_test_helpers.hpp"

using geolam::GeometryTokens;
using geolam::TeacherOutputs;
using geolam::TokenizerConfig;
using geolam::Vec3;

namespace {

using geolam::test::bitwise_equal;
using geolam::test::error_of;

constexpr double kF = 0.9;  // focal length / image size of the analytic camera

// What one query says at the two endpoints.
struct Truth {
  Vec3 p0, p1;                 // reference (t) camera frame
  Vec3 n0{0, 0, -1}, n1{0, 0, -1};
  float vis0 = 1, vis1 = 1, conf0 = 1, conf1 = 1;
};

// The analytic camera: at t it is the reference frame; at t+k it is at
// `eye` (in the reference frame) rotated by `rot` (camera t+k -> camera t).
struct Camera1 {
  Vec3 eye = Vec3::Zero();
  geolam::Mat3 rot = geolam::Mat3::Identity();
};

void project(const Vec3& p, float* uv) {
  uv[0] = static_cast<float>(0.5 + kF * p.x() / p.z());
  uv[1] = static_cast<float>(0.5 + kF * p.y() / p.z());
}

// The point at depth z on the ray through (u, v) of the reference camera.
Vec3 on_ray(double u, double v, double z) { return {(u - 0.5) / kF * z, (v - 0.5) / kF * z, z}; }

// One clip on a gh x gw grid: truth(q, u, v) says what query q sees.
TeacherOutputs make_clip(int64_t gh, int64_t gw, const std::function<Truth(int64_t, double, double)>& truth,
                         const Camera1& cam = {}) {
  const int64_t Q = gh * gw;
  TeacherOutputs o;
  o.grid_h = gh;
  o.grid_w = gw;
  o.query_uv = geolam::query_grid(gh, gw);
  o.points = strata::zeros<float>({1, Q, 2, 3});
  o.normals = strata::zeros<float>({1, Q, 2, 3});
  o.uv = strata::zeros<float>({1, Q, 2, 2});
  o.visibility = strata::zeros<float>({1, Q, 2});
  o.confidence = strata::zeros<float>({1, Q, 2});
  o.t = strata::tensor<int64_t>({3}, {1});
  o.k = strata::tensor<int64_t>({5}, {1});
  o.episode = strata::tensor<int64_t>({7}, {1});
  for (int64_t q = 0; q < Q; ++q) {
    const double u = o.query_uv(q, 0), v = o.query_uv(q, 1);
    Truth tr = truth(q, u, v);
    float* P = o.points.data() + 6 * q;
    float* N = o.normals.data() + 6 * q;
    for (int a = 0; a < 3; ++a) {
      P[a] = static_cast<float>(tr.p0[a]);
      P[3 + a] = static_cast<float>(tr.p1[a]);
      N[a] = static_cast<float>(tr.n0[a]);
      N[3 + a] = static_cast<float>(tr.n1[a]);
    }
    project(tr.p0, o.uv.data() + 4 * q);
    project(cam.rot.transpose() * (tr.p1 - cam.eye), o.uv.data() + 4 * q + 2);
    o.visibility.data()[2 * q] = tr.vis0;
    o.visibility.data()[2 * q + 1] = tr.vis1;
    o.confidence.data()[2 * q] = tr.conf0;
    o.confidence.data()[2 * q + 1] = tr.conf1;
  }
  return o;
}

// A static fronto-parallel wall at depth 1.
Truth wall(int64_t, double u, double v) {
  Vec3 p = on_ray(u, v, 1.0);
  return {p, p};
}

// The 4x4 region (row, col) holding query (u, v).
int64_t region_of(double u, double v) {
  return static_cast<int64_t>(std::floor(v * 4)) * 4 + static_cast<int64_t>(std::floor(u * 4));
}

// A box face at depth 0.8 filling region 6 (row 1, col 2) exactly, moved by d; the wall elsewhere.
constexpr int64_t kObjectRegion = 6;
const Vec3 kMove(0.03, -0.02, 0.01);
Truth object_scene(int64_t q, double u, double v) {
  if (region_of(u, v) != kObjectRegion) return wall(q, u, v);
  Vec3 p = on_ray(u, v, 0.8);
  return {p, p + kMove};
}

float token(const GeometryTokens& m, int64_t b, int64_t r, int64_t c) { return m.tokens(b, r, c); }

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

}  // namespace

TEST(Tokenizer, StaticSceneGivesExactlyZeroTokens) {
  // Static wall; also with the camera moved sideways and rotated (the scene is still static).
  Camera1 moved;
  moved.eye = Vec3(0.05, 0.02, -0.03);
  moved.rot = Eigen::AngleAxisd(0.03, Vec3::UnitY()).toRotationMatrix();
  for (const Camera1& cam : {Camera1{}, moved}) {
    GeometryTokens m = geolam::tokenize(make_clip(32, 32, wall, cam), TokenizerConfig{});
    ASSERT_EQ(m.tokens.shape(), strata::Shape({1, 16, 7}));
    for (int64_t r = 0; r < 16; ++r) {
      EXPECT_EQ(m.valid(0, r), 1) << "a seen static region is valid";
      // δ3d is exactly zero whatever the camera does: points are in the reference camera frame.
      for (int64_t c = 0; c < 3; ++c) EXPECT_EQ(token(m, 0, r, c), 0.0f) << r << " " << c;
      EXPECT_EQ(token(m, 0, r, 5), 0.0f);  // normals unchanged
    }
    if (cam.eye.isZero()) {
      for (int64_t r = 0; r < 16; ++r)
        for (int64_t c = 0; c < 7; ++c) EXPECT_EQ(token(m, 0, r, c), 0.0f) << r << " " << c;
      EXPECT_EQ(m.median_motion(0, 0), 0.0f);
    }
    EXPECT_FLOAT_EQ(m.scale(0), 1.0f);
    EXPECT_FLOAT_EQ(m.mean_reliability(0), 1.0f);
    EXPECT_DOUBLE_EQ(m.valid_fraction(), 1.0);
  }
}

TEST(Tokenizer, PureCameraPanLeavesNoResidualMotion) {
  // Sliding the camera parallel to a fronto-parallel wall shifts every point by the same
  // -f·Δx/z in the image: the median takes all of it.
  Camera1 pan;
  pan.eye = Vec3(0.04, -0.01, 0.0);
  GeometryTokens m = geolam::tokenize(make_clip(32, 32, wall, pan), TokenizerConfig{});
  EXPECT_NEAR(m.median_motion(0, 0), -kF * 0.04, 1e-6);
  EXPECT_NEAR(m.median_motion(0, 1), kF * 0.01, 1e-6);
  for (int64_t r = 0; r < 16; ++r)
    for (int64_t c = 0; c < 7; ++c) EXPECT_NEAR(token(m, 0, r, c), 0.0f, 1e-5) << r << " " << c;
  // Unsubtracted, the pan would read tanh(0.036 / 0.1) = 0.35 in δ2d_u.

  // A rotating pan (2 degrees about the vertical axis) is not a uniform shift: perspective leaves
  // a residual that grows toward the edges, still small next to the pan itself.
  Camera1 turn;
  turn.rot = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Vec3::UnitY()).toRotationMatrix();
  GeometryTokens t = geolam::tokenize(make_clip(32, 32, wall, turn), TokenizerConfig{});
  const double shift = std::abs(t.median_motion(0, 0));
  EXPECT_GE(shift, kF * std::tan(2.0 * M_PI / 180.0));  // the centre's shift; more toward the edges
  EXPECT_LT(shift, kF * std::tan(2.0 * M_PI / 180.0) + 5e-3);
  const double unsubtracted = std::tanh(shift / TokenizerConfig{}.beta);  // 0.27
  for (int64_t r = 0; r < 16; ++r) {
    // At most a quarter of the pan at the borders, a tenth in the middle.
    const bool middle = r == 5 || r == 6 || r == 9 || r == 10;
    EXPECT_LT(std::abs(token(t, 0, r, 3)), (middle ? 0.1 : 0.25) * unsubtracted) << r;
    EXPECT_LT(std::abs(token(t, 0, r, 4)), (middle ? 0.1 : 0.25) * unsubtracted) << r;
    for (int64_t c = 0; c < 3; ++c) EXPECT_EQ(token(t, 0, r, c), 0.0f);
  }
}

TEST(Tokenizer, OneMovingObjectShowsItsDisplacementInItsRegionOnly) {
  TokenizerConfig cfg;
  GeometryTokens m = geolam::tokenize(make_clip(32, 32, object_scene), cfg);
  // Scene scale: median depth of the 1024 reliable points (960 on the wall at 1, 64 at 0.8) = 1.
  ASSERT_FLOAT_EQ(m.scale(0), 1.0f);
  EXPECT_EQ(m.median_motion(0, 0), 0.0f);
  for (int64_t r = 0; r < 16; ++r) {
    EXPECT_EQ(m.valid(0, r), 1);
    if (r == kObjectRegion) continue;
    for (int64_t c = 0; c < 7; ++c) EXPECT_EQ(token(m, 0, r, c), 0.0f) << "region " << r << " channel " << c;
  }
  // Every query of the region moves by kMove: δ3d = tanh(d / (alpha · scale)) exactly.
  for (int c = 0; c < 3; ++c)
    EXPECT_NEAR(token(m, 0, kObjectRegion, c), std::tanh(kMove[c] / (cfg.alpha * 1.0)), 2e-7) << c;
  // Moving right and up in the image (+x, -y in the camera), a pure translation (normals unchanged).
  EXPECT_GT(token(m, 0, kObjectRegion, 3), 0.1f);
  EXPECT_LT(token(m, 0, kObjectRegion, 4), -0.1f);
  EXPECT_EQ(token(m, 0, kObjectRegion, 5), 0.0f);
  const double mag = std::hypot(token(m, 0, kObjectRegion, 3), token(m, 0, kObjectRegion, 4));
  EXPECT_GT(token(m, 0, kObjectRegion, 6), 0.9 * mag);  // δm = tanh(|r|/β) ≥ each |tanh(r_c/β)|
}

TEST(Tokenizer, HandComputedPooling) {
  // Four queries in one region; every number of the documented formulas written out.
  TokenizerConfig cfg;
  cfg.regions_h = cfg.regions_w = 1;
  cfg.alpha = 1.0;
  cfg.beta = 0.1;
  cfg.gamma = 0.1;
  cfg.epsilon = 0.5;
  const double du[4] = {0.1, 0.0, 0.0, 0.3};  // image displacement in u; v does not move
  const double depth[4] = {1, 2, 3, 6};
  const float vis0[4] = {1, 0.5f, 1, 0.9f}, conf0[4] = {1, 1, 1, 0.9f}, conf1[4] = {1, 0.8f, 1, 1};
  auto truth = [&](int64_t q, double u, double v) {
    Truth t;
    t.p0 = on_ray(u, v, depth[q]);
    t.p1 = t.p0;
    if (q == 3) t.p1.x() += 0.25;
    if (q == 0) t.n1 = Vec3(1, 0, 0);  // turned by 90 degrees: δn = 1/2
    t.vis0 = vis0[q];
    t.conf0 = conf0[q];
    t.conf1 = conf1[q];
    return t;
  };
  TeacherOutputs o = make_clip(2, 2, truth);
  // Set the image motion directly (the teacher's uv need not be a projection of its points).
  for (int64_t q = 0; q < 4; ++q) {
    float* uv = o.uv.data() + 4 * q;
    uv[2] = static_cast<float>(uv[0] + du[q]);
    uv[3] = uv[1];
  }
  GeometryTokens m = geolam::tokenize(o, cfg);

  double got_du[4], w[4], sum_a = 0, sum[7] = {};
  for (int q = 0; q < 4; ++q) {
    const float* uv = o.uv.data() + 4 * q;
    got_du[q] = double(uv[2]) - double(uv[0]);
    w[q] = double(vis0[q]) * conf0[q] * 1.0 * conf1[q];
  }
  const double median_u = 0.5 * (got_du[1] + got_du[0]);  // sorted: 0, 0, 0.1, 0.3 -> (0 + 0.1) / 2
  const double scale = 2.5;                                 // median of depths 1, 2, 3, 6 (the mean is 3)
  EXPECT_NEAR(m.median_motion(0, 0), median_u, 1e-7);
  EXPECT_FLOAT_EQ(m.scale(0), 2.5f);
  for (int q = 0; q < 4; ++q) {
    const double r = got_du[q] - median_u;
    const double a = w[q] * (0.5 + 0.5 * (1 - std::exp(-std::abs(r) / 0.1)));
    const double phi[7] = {q == 3 ? std::tanh(0.25 / scale) : 0.0, 0, 0, std::tanh(r / 0.1), 0, q == 0 ? 0.5 : 0.0,
                           std::tanh(std::abs(r) / 0.1)};
    sum_a += a;
    for (int c = 0; c < 7; ++c) sum[c] += a * phi[c];
  }
  EXPECT_NEAR(m.mean_reliability(0), (w[0] + w[1] + w[2] + w[3]) / 4, 1e-7);
  for (int c = 0; c < 7; ++c) EXPECT_NEAR(token(m, 0, 0, c), sum[c] / sum_a, 1e-6) << c;
  EXPECT_NE(token(m, 0, 0, 0), 0.0f);
}

TEST(Tokenizer, UnreliableQueriesChangeNothing) {
  // 60 % of the queries are invisible at t+k or unconfident: if they counted, their huge
  // shared image shift would become the median and every residual would change.
  TeacherOutputs a = make_clip(32, 32, object_scene);
  std::vector<int64_t> unreliable;
  for (int64_t q = 0; q < 1024; ++q)
    if (q % 5 < 3) unreliable.push_back(q);
  for (int64_t q : unreliable) {
    if (q % 2) a.visibility.data()[2 * q + 1] = 0.0f;  // hidden at t+k
    else a.confidence.data()[2 * q] = 0.0f;            // seen, but the teacher has no idea
  }
  TeacherOutputs b = a;
  for (auto* t : {&b.points, &b.normals, &b.uv, &b.visibility, &b.confidence}) *t = t->clone();
  for (int64_t q : unreliable) {
    float* P = b.points.data() + 6 * q;
    float* U = b.uv.data() + 4 * q;
    float* N = b.normals.data() + 6 * q;
    for (int c = 0; c < 6; ++c) P[c] = static_cast<float>(0.3 * c - 5.0 + 0.01 * static_cast<double>(q));
    U[0] = 0.1f;
    U[1] = 0.9f;
    U[2] = 1.7f;
    U[3] = -0.8f;
    N[0] = 0.0f, N[1] = 1.0f, N[2] = 0.0f;  // still unit where visible
    N[3] = 0.6f, N[4] = 0.0f, N[5] = 0.8f;
    if (q % 2) {
      b.confidence.data()[2 * q] = 0.3f;
      b.confidence.data()[2 * q + 1] = 0.7f;
    } else {
      b.visibility.data()[2 * q] = 0.6f;
      b.confidence.data()[2 * q + 1] = 0.2f;
    }
  }
  GeometryTokens ta = geolam::tokenize(a, TokenizerConfig{}), tb = geolam::tokenize(b, TokenizerConfig{});
  EXPECT_TRUE(bitwise_equal(ta.tokens, tb.tokens));
  EXPECT_EQ(ta.valid.to_vector(), tb.valid.to_vector());
  EXPECT_TRUE(bitwise_equal(ta.scale, tb.scale));
  EXPECT_TRUE(bitwise_equal(ta.median_motion, tb.median_motion));
  // And the moving object is still seen through its reliable queries.
  EXPECT_NEAR(token(ta, 0, kObjectRegion, 0), std::tanh(kMove.x() / 0.1), 2e-7);
}

TEST(Tokenizer, QueryOrderDoesNotMatter) {
  // A scene with texture in the numbers: the object, per-query confidence and a few hidden points.
  auto truth = [](int64_t q, double u, double v) {
    Truth t = object_scene(q, u, v);
    t.conf0 = static_cast<float>(0.5 + 0.5 * std::sin(0.37 * static_cast<double>(q)) * std::sin(0.37 * static_cast<double>(q)));
    if (q % 11 == 0) t.vis1 = 0;
    t.p1 += Vec3(0.001 * std::cos(double(q)), 0, 0);
    return t;
  };
  TeacherOutputs a = make_clip(32, 32, truth);
  const int64_t Q = 1024;
  std::vector<int64_t> perm(Q);
  std::iota(perm.begin(), perm.end(), 0);
  std::reverse(perm.begin(), perm.end());
  for (int64_t i = 0; i < Q; i += 3) std::swap(perm[static_cast<std::size_t>(i)], perm[static_cast<std::size_t>((i * 7) % Q)]);
  // Row i of the permuted outputs is query perm[i] of the original, query_uv included.
  auto permute = [&](const strata::Tensor<float>& x) {
    strata::Tensor<float> y = x.clone();
    const int64_t per = x.numel() / Q;  // [Q, 2] or [1, Q, ...]: Q blocks of `per` values
    for (int64_t i = 0; i < Q; ++i)
      std::memcpy(y.data() + i * per, x.data() + perm[static_cast<std::size_t>(i)] * per, sizeof(float) * per);
    return y;
  };
  TeacherOutputs b = a;
  b.query_uv = permute(a.query_uv);
  b.points = permute(a.points);
  b.normals = permute(a.normals);
  b.uv = permute(a.uv);
  b.visibility = permute(a.visibility);
  b.confidence = permute(a.confidence);
  GeometryTokens ta = geolam::tokenize(a, TokenizerConfig{}), tb = geolam::tokenize(b, TokenizerConfig{});
  EXPECT_EQ(ta.valid.to_vector(), tb.valid.to_vector());
  auto x = ta.tokens.to_vector(), y = tb.tokens.to_vector();
  for (std::size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(x[i], y[i], 1e-6) << i;  // only the summation order differs
  EXPECT_TRUE(bitwise_equal(ta.scale, tb.scale));
  EXPECT_TRUE(bitwise_equal(ta.median_motion, tb.median_motion));
  EXPECT_GT(std::abs(token(ta, 0, kObjectRegion, 0)), 0.1f);
}

TEST(Tokenizer, RegionWithoutReliableQueriesIsZeroAndInvalid) {
  auto truth = [](int64_t q, double u, double v) {
    Truth t = object_scene(q, u, v);
    if (region_of(u, v) == 9) t.vis0 = 0;  // hidden: region 9 has no reliable query
    if (region_of(u, v) == kObjectRegion) t.conf1 = 0;
    return t;
  };
  GeometryTokens m = geolam::tokenize(make_clip(32, 32, truth), TokenizerConfig{});
  for (int64_t r = 0; r < 16; ++r) {
    EXPECT_EQ(m.valid(0, r), (r == 9 || r == kObjectRegion) ? 0 : 1) << r;
    for (int64_t c = 0; c < 7; ++c) EXPECT_EQ(token(m, 0, r, c), 0.0f);
  }
  EXPECT_NEAR(m.valid_fraction(), 14.0 / 16.0, 1e-12);
  EXPECT_NEAR(m.mean_reliability(0), 14.0 / 16.0, 1e-6);

  // With epsilon = 0 (the paper's formula without a floor) a static region has no weight either.
  TokenizerConfig pure;
  pure.epsilon = 0;
  GeometryTokens p = geolam::tokenize(make_clip(32, 32, object_scene), pure);
  for (int64_t r = 0; r < 16; ++r) EXPECT_EQ(p.valid(0, r), r == kObjectRegion ? 1 : 0) << r;
  EXPECT_NEAR(token(p, 0, kObjectRegion, 0), std::tanh(kMove.x() / 0.1), 2e-7);

  // A clip where nothing is reliable: all invalid, scale at its floor, no NaN anywhere.
  GeometryTokens none = geolam::tokenize(make_clip(8, 8, [](int64_t q, double u, double v) {
                                           Truth t = wall(q, u, v);
                                           t.vis1 = 0;
                                           return t;
                                         }),
                                         TokenizerConfig{});
  EXPECT_EQ(none.valid_fraction(), 0.0);
  EXPECT_FLOAT_EQ(none.scale(0), 1e-3f);
  for (float v : none.tokens.to_vector()) EXPECT_EQ(v, 0.0f);
}

TEST(Tokenizer, BatchesAndThreadsGiveTheSameTokens) {
  std::vector<TeacherOutputs> clips{make_clip(32, 32, object_scene), make_clip(32, 32, wall)};
  Camera1 pan;
  pan.eye = Vec3(0.02, 0, 0);
  clips.push_back(make_clip(32, 32, object_scene, pan));
  TeacherOutputs batch = geolam::concat(clips);
  int old = strata::get_num_threads();
  strata::set_num_threads(1);
  GeometryTokens one = geolam::tokenize(batch, TokenizerConfig{});
  strata::set_num_threads(2);
  GeometryTokens two = geolam::tokenize(batch, TokenizerConfig{});
  strata::set_num_threads(old);
  EXPECT_TRUE(bitwise_equal(one.tokens, two.tokens));
  for (int64_t b = 0; b < 3; ++b) {
    GeometryTokens single = geolam::tokenize(clips[static_cast<std::size_t>(b)], TokenizerConfig{});
    EXPECT_TRUE(bitwise_equal(single.tokens, one.tokens.narrow(0, b, 1).contiguous())) << b;
  }
  // The pan moves the whole image, not the object relative to it: the object's token is unchanged.
  for (int64_t c = 0; c < 3; ++c) EXPECT_EQ(token(one, 2, kObjectRegion, c), token(one, 0, kObjectRegion, c));
  EXPECT_NEAR(token(one, 2, kObjectRegion, 3), token(one, 0, kObjectRegion, 3), 0.05);
  EXPECT_EQ(one.t.to_vector(), (std::vector<int64_t>{3, 3, 3}));
}

TEST(Tokenizer, RejectsBadTeacherOutputsAndConfigs) {
  TeacherOutputs o = make_clip(8, 8, wall);
  auto with = [&](auto change) {
    TeacherOutputs c = o;
    for (auto* t : {&c.points, &c.normals, &c.uv, &c.visibility, &c.confidence}) *t = t->clone();
    change(c);
    return error_of([&] { geolam::tokenize(c, TokenizerConfig{}); });
  };
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.points.data()[17] = NAN; }), "NaN")) << with([](TeacherOutputs& c) { c.points.data()[17] = NAN; });
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.uv.data()[3] = INFINITY; }), "Inf"));
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.visibility = strata::zeros<float>({1, 63, 2}); }), "visibility"));
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.points = strata::zeros<float>({2, 64, 2, 3}); }), "points"));
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.grid_w = 4; }), "grid"));
  EXPECT_TRUE(contains(with([](TeacherOutputs& c) { c.confidence.data()[0] = 1.5f; }), "confidence"));

  TokenizerConfig fine;
  fine.regions_h = 16;
  EXPECT_TRUE(contains(error_of([&] { geolam::tokenize(o, fine); }), "finer than the 8x8 query grid"));
  TokenizerConfig bad;
  bad.beta = 0;
  EXPECT_TRUE(contains(error_of([&] { geolam::tokenize(o, bad); }), "beta"));
  bad = {};
  bad.epsilon = 1.0;
  EXPECT_TRUE(contains(error_of([&] { geolam::tokenize(o, bad); }), "epsilon"));

  // Config JSON: round trip, partial edits, unknown keys and bad values.
  TokenizerConfig cfg;
  cfg.regions_h = 2;
  cfg.regions_w = 3;
  cfg.reliability = geolam::ReliabilityRule::min;
  cfg.gamma = 0.02;
  TokenizerConfig back = nlohmann::json(cfg).get<TokenizerConfig>();
  EXPECT_EQ(nlohmann::json(back), nlohmann::json(cfg));
  EXPECT_EQ(nlohmann::json::parse(R"({"alpha": 0.5})").get<TokenizerConfig>().alpha, 0.5);
  auto parse = [](const char* s) { return error_of([&] { nlohmann::json::parse(s).get<TokenizerConfig>(); }); };
  EXPECT_TRUE(contains(parse(R"({"alpah": 0.5})"), "unknown key 'alpah'"));
  EXPECT_TRUE(contains(parse(R"({"regions": [4]})"), "regions"));
  EXPECT_TRUE(contains(parse(R"({"reliability": "mean"})"), "reliability"));
  EXPECT_TRUE(contains(parse(R"({"gamma": "small"})"), "gamma"));
  EXPECT_TRUE(contains(parse(R"({"min_scale": -1})"), "min_scale"));
}

TEST(RegionPooling, AssignsQueriesByPositionAndIsCached) {
  // A 5x7 grid into 2x3 regions (neither divides): cell (r, c) goes to the region holding its
  // centre, (⌊(2r+1)·2/10⌋, ⌊(2c+1)·3/14⌋).
  strata::Tensor<float> uv = geolam::query_grid(5, 7);
  geolam::RegionPooling p(uv, 2, 3);
  EXPECT_EQ(p.regions(), 6);
  EXPECT_EQ(p.queries(), 35);
  EXPECT_EQ(p.matrix().nnz(), 35);
  int64_t total = 0;
  for (int64_t r = 0; r < 5; ++r)
    for (int64_t c = 0; c < 7; ++c) EXPECT_EQ(p.region_of(r * 7 + c), ((2 * r + 1) * 2 / 10) * 3 + ((2 * c + 1) * 3 / 14)) << r << " " << c;
  for (int64_t j = 0; j < 6; ++j) total += p.queries_in(j);
  EXPECT_EQ(total, 35);
  // The region sums are S·x.
  strata::Generator g(1);
  auto x = strata::randn<double>({2, 35, 3}, g);
  auto s = p.sum(x);
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t c = 0; c < 3; ++c) {
      double want[6] = {};
      for (int64_t q = 0; q < 35; ++q) want[p.region_of(q)] += x(b, q, c);
      for (int64_t j = 0; j < 6; ++j) EXPECT_NEAR(s(b, j, c), want[j], 1e-12);
    }
  // Built once per (query_uv, regions).
  auto a = geolam::region_pooling(uv, 2, 3), b = geolam::region_pooling(uv.clone(), 2, 3);
  EXPECT_EQ(a.get(), b.get());
  EXPECT_NE(a.get(), geolam::region_pooling(uv, 3, 2).get());
  strata::Tensor<float> off = uv.clone();
  off.data()[4] = 1.5f;
  EXPECT_TRUE(contains(error_of([&] { geolam::RegionPooling(off, 2, 2); }), "outside the image"));
}

TEST(Tokenizer, MinReliabilityRule) {
  auto truth = [](int64_t q, double u, double v) {
    Truth t = wall(q, u, v);
    t.vis0 = 0.5f;
    t.conf1 = 0.8f;
    return t;
  };
  TokenizerConfig cfg;
  cfg.reliability = geolam::ReliabilityRule::min;
  EXPECT_NEAR(geolam::tokenize(make_clip(4, 4, truth), cfg).mean_reliability(0), 0.5, 1e-7);
  EXPECT_NEAR(geolam::tokenize(make_clip(4, 4, truth), TokenizerConfig{}).mean_reliability(0), 0.4, 1e-7);
}

// 100 single-bit flips, half in the header and half in the data: each refused, naming the file.
TEST(TokenFile, EveryBitFlipIsRefused) {
  const std::string path = testing::TempDir() + "tokens_flip.safetensors";
  const TeacherOutputs batch = geolam::concat(std::vector<TeacherOutputs>{make_clip(32, 32, object_scene)});
  const GeometryTokens m = geolam::tokenize(batch, TokenizerConfig{});
  geolam::save_tokens(path, m, "teacher_00000.safetensors");
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(path, 100, [](const std::string& p) { geolam::load_tokens(p); }),
            100);
}

TEST(TokenFile, RoundTripAndRejections) {
  TeacherOutputs batch = geolam::concat(std::vector<TeacherOutputs>{make_clip(32, 32, object_scene), make_clip(32, 32, wall)});
  GeometryTokens m = geolam::tokenize(batch, TokenizerConfig{});
  std::string bytes = geolam::serialize_tokens(m, "teacher_00001.safetensors");
  geolam::TokenFile f = geolam::parse_tokens(bytes);
  EXPECT_EQ(f.source, "teacher_00001.safetensors");
  EXPECT_TRUE(bitwise_equal(f.tokens.tokens, m.tokens));
  EXPECT_EQ(f.tokens.valid.to_vector(), m.valid.to_vector());
  EXPECT_EQ(f.tokens.episode.to_vector(), m.episode.to_vector());
  EXPECT_TRUE(bitwise_equal(f.tokens.scale, m.scale));
  EXPECT_EQ(f.tokens.grid_h, 32);
  EXPECT_EQ(nlohmann::json(f.tokens.config), nlohmann::json(m.config));

  // Tampered contents: each is rejected with a sentence that says what is wrong.
  auto resave = [&](auto change) {
    GeometryTokens c = m;
    c.tokens = m.tokens.clone();
    c.valid = m.valid.clone();
    change(c);
    // Write without the save-side check, as a foreign writer would.
    std::vector<strata::io::TensorEntry> e;
    for (const auto& [name, t] : {std::pair<const char*, strata::Tensor<float>>{"tokens", c.tokens},
                                  {"mean_reliability", c.mean_reliability},
                                  {"scale", c.scale},
                                  {"median_motion", c.median_motion}})
      e.push_back(strata::io::TensorEntry::from(name, t));
    e.push_back(strata::io::TensorEntry::from("valid", c.valid));
    for (const auto& [name, t] :
         {std::pair<const char*, strata::Tensor<int64_t>>{"t", c.t}, {"k", c.k}, {"episode", c.episode}})
      e.push_back(strata::io::TensorEntry::from(name, t));
    auto f2 = strata::io::SafetensorsFile::from_bytes(bytes);
    return error_of([&] { geolam::parse_tokens(strata::io::serialize_safetensors(e, f2.metadata()), "bad"); });
  };
  EXPECT_EQ(resave([](GeometryTokens&) {}), "");
  EXPECT_TRUE(contains(resave([](GeometryTokens& c) { c.tokens.data()[5] = NAN; }), "NaN"));
  EXPECT_TRUE(contains(resave([](GeometryTokens& c) { c.tokens.data()[0] = 1.5f; }), "outside [-1, 1]"));
  EXPECT_TRUE(contains(resave([](GeometryTokens& c) { c.valid.data()[3] = 2; }), "expected 0 or 1"));
  EXPECT_TRUE(contains(resave([](GeometryTokens& c) {
                         c.valid.data()[kObjectRegion] = 0;
                       }),
                       "invalid"));
  EXPECT_TRUE(contains(resave([](GeometryTokens& c) { c.tokens = strata::zeros<float>({2, 15, 7}); }), "tokens"));

  auto meta_edit = [&](const std::string& key, const std::string& value) {
    auto f2 = strata::io::SafetensorsFile::from_bytes(bytes);
    auto md = f2.metadata();
    md[key] = value;
    return error_of([&] { geolam::parse_tokens(strata::io::serialize_safetensors(f2.entries(), md)); });
  };
  EXPECT_TRUE(contains(meta_edit("format", "geolam-teacher"), "format"));
  EXPECT_TRUE(contains(meta_edit("version", "2"), "version"));
  EXPECT_TRUE(contains(meta_edit("regions", "4x5"), "regions"));
  EXPECT_TRUE(contains(meta_edit("regions", "4by4"), "ROWSxCOLS"));
  EXPECT_TRUE(contains(meta_edit("config", "{not json"), "config"));
  EXPECT_TRUE(contains(meta_edit("config", R"({"regions": [2, 2]})"), "regions"));

  // Broken containers.
  EXPECT_TRUE(contains(error_of([&] { geolam::parse_tokens(bytes.substr(0, bytes.size() - 9)); }), "load_tokens"));
  EXPECT_TRUE(contains(error_of([&] { geolam::parse_tokens("garbage"); }), "load_tokens"));
  EXPECT_TRUE(contains(error_of([&] { geolam::load_tokens("/nonexistent/tokens.safetensors"); }), "load_tokens"));
  // A teacher file is not a token file.
  std::string teacher = geolam::serialize_teacher(batch, {});
  EXPECT_TRUE(contains(error_of([&] { geolam::parse_tokens(teacher); }), "format"));
}

// ---------------------------------------------------------------- end to end

namespace {

geolam::SceneState tabletop() {
  geolam::SceneState s;
  geolam::Body table;
  table.id = 0;
  table.role = geolam::BodyRole::Table;
  table.shape = geolam::ShapeKind::Plane;
  table.size = Vec3(3, 3, 0);
  geolam::Body box;
  box.id = 1;
  box.role = geolam::BodyRole::Object;
  box.shape = geolam::ShapeKind::Box;
  box.size = Vec3(0.06, 0.06, 0.06);
  box.pose.t = Vec3(0, 0, 0.06);
  s.bodies = {table, box};
  s.camera = geolam::Camera::look_at(Vec3(0, -0.6, 0.7), Vec3(0, 0, 0), 60.0);
  return s;
}

}  // namespace

TEST(TokenizerEndToEnd, RenderedSceneWithExactTeacher) {
  geolam::SceneState s0 = tabletop(), s1 = s0;
  const Vec3 move(0.05, 0, 0);  // world +x = camera +x for this camera
  s1.bodies[1].pose.t += move;
  std::vector<geolam::SceneState> still{s0, s0}, moving{s0, s1};
  geolam::TeacherConfig exact = geolam::TeacherConfig::exact();
  std::vector<geolam::Clip> clip{{0, 1, 0}};
  TokenizerConfig cfg;

  GeometryTokens z = geolam::tokenize(geolam::synthetic_teacher(still, clip, exact, 1), cfg);
  for (float v : z.tokens.to_vector()) EXPECT_EQ(v, 0.0f);
  EXPECT_GT(z.valid_fraction(), 0.9);

  TeacherOutputs teacher = geolam::synthetic_teacher(moving, clip, exact, 1);
  GeometryTokens m = geolam::tokenize(teacher, cfg);
  // Which regions see the box at t.
  std::vector<bool> box_region(16, false);
  for (int64_t q = 0; q < teacher.queries(); ++q) {
    auto hit = geolam::raycast(s0, s0.camera.pose.t, geolam::camera_ray(s0.camera, teacher.query_uv(q, 0),
                                                                        teacher.query_uv(q, 1)));
    if (hit && hit->body == 1) box_region[static_cast<std::size_t>(region_of(teacher.query_uv(q, 0), teacher.query_uv(q, 1)))] = true;
  }
  const auto seen = std::count(box_region.begin(), box_region.end(), true);
  EXPECT_GE(seen, 1);
  EXPECT_LE(seen, 6) << "most regions never see the box";
  const double top = std::tanh(move.x() / (cfg.alpha * m.scale(0)));
  int64_t best = -1;
  for (int64_t r = 0; r < 16; ++r) {
    if (!box_region[static_cast<std::size_t>(r)]) {
      for (int64_t c = 0; c < 7; ++c) EXPECT_EQ(token(m, 0, r, c), 0.0f) << "region " << r << " never sees the box";
      continue;
    }
    EXPECT_LE(token(m, 0, r, 0), top + 1e-6);
    EXPECT_GE(token(m, 0, r, 0), 0.0f);
    EXPECT_NEAR(token(m, 0, r, 1), 0.0f, 1e-5);  // a pure x translation
    EXPECT_NEAR(token(m, 0, r, 2), 0.0f, 1e-5);
    EXPECT_NEAR(token(m, 0, r, 5), 0.0f, 1e-6);
    if (best < 0 || token(m, 0, r, 0) > token(m, 0, best, 0)) best = r;
  }
  ASSERT_GE(best, 0);
  EXPECT_GT(token(m, 0, best, 0), 0.5 * top) << "the box's region carries most of its displacement";
  EXPECT_GT(token(m, 0, best, 3), 0.1f) << "and moves right in the image";
}
