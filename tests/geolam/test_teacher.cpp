// The synthetic teacher on hand-built scenes (exact geometry checked against
// independent ray casts and projections), its error model, clip sampling,
// and the teacher file format with every way a file can be wrong.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include "geolam/teacher/clips.hpp"
#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/world/human.hpp"
#include "geolam_test_helpers.hpp"

namespace {

using geolam::Body;
using geolam::BodyRole;
using geolam::Camera;
using geolam::Clip;
using geolam::SceneState;
using geolam::ShapeKind;
using geolam::TeacherConfig;
using geolam::TeacherOutputs;
using geolam::Vec3;

Body make_body(int id, BodyRole role, ShapeKind shape, const Vec3& size, const Vec3& at) {
  Body b;
  b.id = id;
  b.role = role;
  b.shape = shape;
  b.size = size;
  b.pose.t = at;
  return b;
}

// A 1.2 m table with a 10 cm box at its centre, seen from the front and above;
// the far part of the image looks past the table's edge (no hit).
SceneState table_scene() {
  SceneState s;
  s.bodies.push_back(make_body(0, BodyRole::Table, ShapeKind::Plane, {0.6, 0.6, 0}, {0, 0, 0}));
  s.bodies.push_back(make_body(1, BodyRole::Object, ShapeKind::Box, {0.05, 0.05, 0.05}, {0, 0, 0.05}));
  s.camera = Camera::look_at({0, -0.7, 0.45}, {0, 0, 0.05}, 60.0);
  return s;
}

TeacherConfig exact_config(int64_t grid = 16) {
  TeacherConfig c = TeacherConfig::exact();
  c.grid_h = c.grid_w = grid;
  return c;
}

TeacherOutputs run(const std::vector<SceneState>& states, const std::vector<Clip>& clips, const TeacherConfig& c,
                   uint64_t seed = 7) {
  return geolam::synthetic_teacher(states, clips, c, seed);
}

// Element accessors: points/normals [B,Q,2,3], uv [B,Q,2,2], visibility/confidence [B,Q,2].
Vec3 vec3(const strata::Tensor<float>& t, int64_t b, int64_t q, int64_t e) {
  return {t(b, q, e, 0), t(b, q, e, 1), t(b, q, e, 2)};
}

// The source point of query q, found independently of the teacher.
std::optional<geolam::Hit> source_hit(const SceneState& s, const TeacherOutputs& o, int64_t q) {
  return geolam::raycast(s, s.camera.pose.t, geolam::camera_ray(s.camera, o.query_uv(q, 0), o.query_uv(q, 1)));
}

TEST(SyntheticTeacher, StaticSceneEndpointsAgreeAndMatchTheRayCast) {
  SceneState s = table_scene();
  TeacherOutputs o = run({s, s}, {{0, 1, 0}}, exact_config());
  geolam::validate(o);
  int hits = 0, misses = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s, o, q);
    if (!h) {
      ++misses;
      continue;
    }
    ++hits;
    EXPECT_EQ(vec3(o.points, 0, q, 0), vec3(o.points, 0, q, 1));
    EXPECT_EQ(o.uv(0, q, 0, 0), o.uv(0, q, 1, 0));
    EXPECT_EQ(o.uv(0, q, 0, 1), o.uv(0, q, 1, 1));
    EXPECT_NEAR(o.uv(0, q, 0, 0), o.query_uv(q, 0), 1e-6);
    EXPECT_NEAR(o.uv(0, q, 0, 1), o.query_uv(q, 1), 1e-6);
    EXPECT_LT((vec3(o.points, 0, q, 0) - s.camera.pose.apply_inverse(h->point)).norm(), 1e-6);
    EXPECT_LT((vec3(o.normals, 0, q, 0) - s.camera.pose.rotate_inverse(h->normal)).norm(), 1e-6);
    EXPECT_EQ(o.visibility(0, q, 0), 1.0f);
    EXPECT_EQ(o.visibility(0, q, 1), 1.0f);
    EXPECT_EQ(o.confidence(0, q, 1), 1.0f);
  }
  EXPECT_GT(hits, 100);
  EXPECT_GT(misses, 5);
}

TEST(SyntheticTeacher, ObjectTranslationShowsUpOnlyOnTheObject) {
  SceneState s0 = table_scene(), s1 = s0;
  const Vec3 d(0.08, 0.05, 0.0);
  s1.bodies[1].pose.t += d;
  TeacherOutputs o = run({s0, s1}, {{0, 1, 0}}, exact_config());
  const Vec3 expect = s0.camera.pose.R.transpose() * d;
  int on_object = 0, on_table = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h) continue;
    Vec3 moved = vec3(o.points, 0, q, 1) - vec3(o.points, 0, q, 0);
    if (h->body == 1) {
      ++on_object;
      EXPECT_LT((moved - expect).norm(), 1e-5) << "query " << q;
      EXPECT_LT((vec3(o.normals, 0, q, 1) - vec3(o.normals, 0, q, 0)).norm(), 1e-6);  // a translation keeps normals
    } else {
      ++on_table;
      EXPECT_EQ(moved.norm(), 0.0) << "query " << q;
    }
  }
  EXPECT_GT(on_object, 3);
  EXPECT_GT(on_table, 100);
}

TEST(SyntheticTeacher, RotatedObjectCarriesItsPointsAndNormals) {
  SceneState s0 = table_scene(), s1 = s0;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.4, Vec3::UnitZ()).toRotationMatrix();
  s1.bodies[1].pose.R = R;
  TeacherOutputs o = run({s0, s1}, {{0, 1, 0}}, exact_config());
  const auto& cam = s0.camera.pose;
  const Vec3 c = s0.bodies[1].pose.t;
  int checked = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h || h->body != 1) continue;
    ++checked;
    EXPECT_LT((vec3(o.points, 0, q, 1) - cam.apply_inverse(R * (h->point - c) + c)).norm(), 1e-5);
    EXPECT_LT((vec3(o.normals, 0, q, 1) - cam.rotate_inverse(R * h->normal)).norm(), 1e-5);
  }
  EXPECT_GT(checked, 3);
}

TEST(SyntheticTeacher, CameraPanKeepsReferencePointsAndMovesImagePositions) {
  SceneState s0 = table_scene(), s1 = s0;
  s1.camera = Camera::look_at(s0.camera.pose.t, {0.12, 0, 0.05}, 60.0);  // same eye, turned right
  TeacherOutputs o = run({s0, s1}, {{0, 1, 0}}, exact_config());
  int checked = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h) continue;
    EXPECT_EQ(vec3(o.points, 0, q, 0), vec3(o.points, 0, q, 1));  // static scene, reference frame: unchanged
    double u = 0, v = 0;
    if (!geolam::project(s1.camera, h->point, &u, &v, nullptr)) continue;
    ++checked;
    EXPECT_NEAR(o.uv(0, q, 1, 0), std::clamp(u, -1.0, 2.0), 1e-5);
    EXPECT_NEAR(o.uv(0, q, 1, 1), std::clamp(v, -1.0, 2.0), 1e-5);
    EXPECT_LT(o.uv(0, q, 1, 0), o.uv(0, q, 0, 0) - 0.05);  // turning right moves the scene left in the image
    bool inside = u >= 0 && u <= 1 && v >= 0 && v <= 1;
    if (!inside) {
      EXPECT_EQ(o.visibility(0, q, 1), 0.0f) << "a point that left the image is not visible";
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(SyntheticTeacher, PointHiddenByAMovedBoxIsNotVisible) {
  SceneState s0 = table_scene();
  s0.bodies.push_back(make_body(2, BodyRole::Distractor, ShapeKind::Box, {0.06, 0.06, 0.06}, {3, 3, 0.06}));
  SceneState s1 = s0;
  const Vec3 eye = s0.camera.pose.t;
  s1.bodies[2].pose.t = eye + 0.5 * (s0.bodies[1].pose.t - eye);  // halfway between the camera and the object
  TeacherOutputs o = run({s0, s1}, {{0, 1, 0}}, exact_config());
  int hidden = 0, still_seen = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h) continue;
    EXPECT_EQ(o.visibility(0, q, 0), 1.0f);
    EXPECT_EQ(vec3(o.points, 0, q, 0), vec3(o.points, 0, q, 1));  // hidden, not moved
    if (h->body == 1) {
      ++hidden;
      EXPECT_EQ(o.visibility(0, q, 1), 0.0f) << "query " << q;
    } else if (o.visibility(0, q, 1) == 1.0f) {
      ++still_seen;
    }
  }
  EXPECT_GT(hidden, 3);
  EXPECT_GT(still_seen, 100);
}

TEST(SyntheticTeacher, BackFacingSideOfTheObjectIsNotVisible) {
  // A box seen from the front at t, from behind at t+k: its front face is hidden by the box itself.
  SceneState s0 = table_scene(), s1 = s0;
  s1.camera = Camera::look_at({0, 0.7, 0.45}, {0, 0, 0.05}, 60.0);
  TeacherOutputs o = run({s0, s1}, {{0, 1, 0}}, exact_config(32));
  int front = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h || h->body != 1 || h->normal.y() > -0.9) continue;  // the face towards camera t (normal -y)
    ++front;
    EXPECT_EQ(o.visibility(0, q, 1), 0.0f) << "query " << q;
  }
  EXPECT_GT(front, 8);
}

TEST(SyntheticTeacher, SkyQueryIsZerosWithVisibilityZero) {
  SceneState s = table_scene();
  TeacherConfig degraded;  // the default error model: misses must stay defined zeros
  degraded.grid_h = degraded.grid_w = 16;
  for (const TeacherConfig& c : {exact_config(), degraded}) {
    TeacherOutputs o = run({s, s}, {{0, 1, 0}}, c);
    int sky = 0;
    for (int64_t q = 0; q < o.queries(); ++q) {
      if (source_hit(s, o, q)) continue;
      ++sky;
      for (int64_t e = 0; e < 2; ++e) {
        EXPECT_EQ(vec3(o.points, 0, q, e), Vec3::Zero());
        EXPECT_EQ(vec3(o.normals, 0, q, e), Vec3::Zero());
        EXPECT_EQ(o.uv(0, q, e, 0), 0.0f);
        EXPECT_EQ(o.uv(0, q, e, 1), 0.0f);
        EXPECT_EQ(o.visibility(0, q, e), 0.0f);
        EXPECT_EQ(o.confidence(0, q, e), 0.0f);
      }
    }
    EXPECT_GT(sky, 5);
    geolam::validate(o);
  }
}

TEST(SyntheticTeacher, HumanClipTableStaysPutAndTheHandMovesRigidly) {
  // A generated clip (camera motion and all): table points are the same in the
  // reference frame at both endpoints; palm and forearm points follow the hand
  // pose of the clip's evaluation record, which the teacher never reads.
  geolam::HumanClipConfig cfg;
  cfg.frames = 24;
  const geolam::HumanClip clip = geolam::make_human_clip(cfg, 11);
  const auto& hp = clip.record.hand_position;
  const auto& hr = clip.record.hand_rotation;
  const std::size_t k = 10;
  std::size_t t = 0;
  for (std::size_t s = 0; s + k < hp.size(); ++s)
    if ((hp[s + k] - hp[s]).norm() > (hp[t + k] - hp[t]).norm()) t = s;
  ASSERT_GT((hp[t + k] - hp[t]).norm(), 0.02) << "the hand should move in this clip";
  TeacherOutputs o = run(clip.states, {{int64_t(t), int64_t(k), 0}}, exact_config(32));
  const SceneState& s0 = clip.states[t];
  const geolam::Pose& cam = s0.camera.pose;
  const geolam::Pose hand0{hr[t], hp[t]}, hand1{hr[t + k], hp[t + k]};
  int table = 0, hand = 0;
  for (int64_t q = 0; q < o.queries(); ++q) {
    auto h = source_hit(s0, o, q);
    if (!h) continue;
    const int part = h->body - clip.hand_first_body;
    if (s0.bodies[static_cast<std::size_t>(h->body)].role == BodyRole::Table) {
      ++table;
      EXPECT_EQ(vec3(o.points, 0, q, 0), vec3(o.points, 0, q, 1)) << "query " << q;
    } else if (part == 0 || part == 6) {  // palm, forearm: rigid with the hand frame
      ++hand;
      const Vec3 expect = hand1.apply(hand0.apply_inverse(h->point));
      EXPECT_LT((cam.apply(vec3(o.points, 0, q, 1)) - expect).norm(), 1e-4) << "query " << q;
    }
  }
  EXPECT_GT(table, 200);
  EXPECT_GT(hand, 5);
}

TEST(SyntheticTeacher, RejectsClipsOutsideTheEpisode) {
  SceneState s = table_scene();
  std::vector<SceneState> states{s, s, s};
  for (Clip c : {Clip{0, 3, 0}, Clip{-1, 1, 0}, Clip{0, 0, 0}, Clip{0, 1, -2}}) {
    try {
      run(states, {c}, exact_config());
      ADD_FAILURE() << "clip t=" << c.t << " k=" << c.k << " was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("does not fit an episode of 3 frames"), std::string::npos) << e.what();
    }
  }
}

// ------------------------------------------------------------------ error model

// Degraded minus exact for the same clips, so the statistics are about the error model alone.
struct Pair {
  TeacherOutputs exact, noisy;
};
Pair exact_and(const TeacherConfig& c, int clips) {
  SceneState s = table_scene();
  std::vector<SceneState> states(static_cast<std::size_t>(clips) + 1, s);
  std::vector<Clip> list;
  for (int i = 0; i < clips; ++i) list.push_back({i, 1, 0});
  TeacherConfig e = TeacherConfig::exact();
  e.grid_h = c.grid_h;
  e.grid_w = c.grid_w;
  return {run(states, list, e), run(states, list, c)};
}

TEST(TeacherErrorModel, PointNoiseGrowsWithDistance) {
  TeacherConfig c = exact_config(32);
  c.point_noise = 0.01;
  Pair p = exact_and(c, 1);
  // Split hits at the median distance; per axis errors, raw and divided by point_noise·rho.
  std::vector<double> rho;
  for (int64_t q = 0; q < p.exact.queries(); ++q)
    if (p.exact.visibility(0, q, 0) > 0) rho.push_back(vec3(p.exact.points, 0, q, 0).norm());
  std::vector<double> sorted = rho;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const double median = sorted[sorted.size() / 2];
  double raw[2] = {0, 0}, unit[2] = {0, 0}, dist[2] = {0, 0};
  int n[2] = {0, 0};
  for (int64_t q = 0; q < p.exact.queries(); ++q) {
    if (p.exact.visibility(0, q, 0) == 0) continue;
    for (int64_t e = 0; e < 2; ++e) {
      Vec3 x = vec3(p.exact.points, 0, q, e);
      Vec3 err = vec3(p.noisy.points, 0, q, e) - x;
      int g = x.norm() > median;
      raw[g] += err.squaredNorm();
      unit[g] += err.squaredNorm() / std::pow(0.01 * x.norm(), 2);
      dist[g] += x.norm();
      n[g] += 3;
    }
  }
  for (int g = 0; g < 2; ++g) {
    raw[g] = std::sqrt(raw[g] / n[g]);
    unit[g] = std::sqrt(unit[g] / n[g]);
    dist[g] /= n[g] / 3.0;
    EXPECT_NEAR(unit[g], 1.0, 0.06) << "group " << g;  // ~1500 samples per group: 2% standard error
  }
  EXPECT_GT(dist[1] / dist[0], 1.3);  // the scene really spans depths
  EXPECT_NEAR(raw[1] / raw[0], dist[1] / dist[0], 0.15 * dist[1] / dist[0]);
}

TEST(TeacherErrorModel, OutlierFractionIsNearItsSetting) {
  TeacherConfig c = exact_config(32);
  c.outlier_fraction = 0.1;
  Pair p = exact_and(c, 4);
  int64_t total = 0, outliers = 0;
  for (int64_t b = 0; b < 4; ++b)
    for (int64_t q = 0; q < p.exact.queries(); ++q) {
      if (p.exact.visibility(b, q, 0) == 0) continue;
      for (int64_t e = 0; e < 2; ++e) {
        ++total;
        Vec3 x = vec3(p.exact.points, b, q, e);
        double moved = (vec3(p.noisy.points, b, q, e) - x).norm();
        if (moved == 0) continue;
        ++outliers;
        EXPECT_GE(moved, 0.5 * c.outlier_scale * x.norm() * 0.999);
        EXPECT_LE(moved, c.outlier_scale * x.norm() * 1.001);
        EXPECT_EQ(p.noisy.confidence(b, q, e), 1.0f) << "a learned teacher does not know its outliers";
      }
    }
  const double f = double(outliers) / double(total), sd = std::sqrt(0.1 * 0.9 / double(total));
  EXPECT_NEAR(f, 0.1, 4 * sd) << outliers << " of " << total;
}

TEST(TeacherErrorModel, VisibilityFlipsOnlyAtTheTargetEndpoint) {
  TeacherConfig c = exact_config(32);
  c.visibility_flip = 0.2;
  Pair p = exact_and(c, 2);
  int64_t total = 0, flipped = 0;
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t q = 0; q < p.exact.queries(); ++q) {
      if (p.exact.visibility(b, q, 0) == 0) continue;
      EXPECT_EQ(p.noisy.visibility(b, q, 0), 1.0f);
      ++total;
      flipped += p.noisy.visibility(b, q, 1) != p.exact.visibility(b, q, 1);
    }
  EXPECT_NEAR(double(flipped) / double(total), 0.2, 4 * std::sqrt(0.2 * 0.8 / double(total)));
}

TEST(TeacherErrorModel, DepthEdgesOnAHandGrid) {
  // 4x4 depths: a near square (1 m) in the top-left 2x2, far (2 m) elsewhere, one miss at the bottom right.
  const float z[16] = {1, 1, 2, 2, 1, 1, 2, 2, 2, 2, 2, 2, 2, 2, 2, 0};
  auto edge = geolam::depth_edges(z, 4, 4, 1, 0.1);
  const uint8_t expect[16] = {0, 1, 1, 0, 1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 1, 0};
  for (int i = 0; i < 16; ++i) EXPECT_EQ(edge[static_cast<std::size_t>(i)], expect[i]) << "cell " << i;
  auto none = geolam::depth_edges(z, 4, 4, 0, 0.1);
  for (uint8_t v : none) EXPECT_EQ(v, 0);
}

TEST(TeacherErrorModel, ConfidenceFallsWithDistanceAndAtEdges) {
  TeacherConfig c = exact_config(32);
  c.confidence_decay = 0.2;
  c.edge_confidence = 0.3;
  Pair p = exact_and(c, 1);
  std::vector<float> depth(static_cast<std::size_t>(p.exact.queries()));
  for (int64_t q = 0; q < p.exact.queries(); ++q)
    depth[static_cast<std::size_t>(q)] = p.exact.visibility(0, q, 0) > 0 ? p.exact.points(0, q, 0, 2) : 0.0f;
  auto edge = geolam::depth_edges(depth.data(), 32, 32, c.edge_radius, c.edge_threshold);
  int edges = 0;
  for (int64_t q = 0; q < p.exact.queries(); ++q) {
    if (depth[static_cast<std::size_t>(q)] == 0) continue;
    edges += edge[static_cast<std::size_t>(q)];
    const bool at_edge = edge[static_cast<std::size_t>(q)] != 0;
    const double want = std::exp(-0.2 * vec3(p.exact.points, 0, q, 0).norm()) * (at_edge ? 0.3 : 1.0);
    EXPECT_NEAR(p.noisy.confidence(0, q, 0), want, 1e-6) << "query " << q;
  }
  EXPECT_GT(edges, 20);  // the box outline and the table's far edge
}

TEST(TeacherErrorModel, SameNumbersWhateverTheThreadsOrBatching) {
  SceneState s0 = table_scene(), s1 = s0;
  s1.bodies[1].pose.t += Vec3(0.05, 0, 0);
  std::vector<SceneState> states{s0, s1, s0, s1, s0, s1, s0};
  std::vector<Clip> clips{{0, 1, 3}, {1, 2, 3}, {2, 4, 3}, {0, 6, 3}, {3, 3, 3}};
  TeacherConfig c;
  c.grid_h = c.grid_w = 16;
  c.outlier_fraction = 0.05;
  const int before = strata::get_num_threads();
  strata::set_num_threads(1);
  TeacherOutputs one = run(states, clips, c);
  strata::set_num_threads(2);
  TeacherOutputs two = run(states, clips, c);
  strata::set_num_threads(before);
  std::vector<TeacherOutputs> parts{run(states, {clips[0], clips[1]}, c), run(states, {clips[2]}, c),
                                    run(states, {clips[3], clips[4]}, c)};
  TeacherOutputs batched = geolam::concat(parts);
  for (const TeacherOutputs* o : {&two, &batched}) {
    EXPECT_EQ(one.points.to_vector(), o->points.to_vector());
    EXPECT_EQ(one.normals.to_vector(), o->normals.to_vector());
    EXPECT_EQ(one.uv.to_vector(), o->uv.to_vector());
    EXPECT_EQ(one.visibility.to_vector(), o->visibility.to_vector());
    EXPECT_EQ(one.confidence.to_vector(), o->confidence.to_vector());
    EXPECT_EQ(one.t.to_vector(), o->t.to_vector());
    EXPECT_EQ(one.k.to_vector(), o->k.to_vector());
  }
  // And the seeds matter: another teacher seed or scene seed gives other noise.
  TeacherConfig c2 = c;
  c2.seed = 1;
  EXPECT_NE(one.points.to_vector(), run(states, clips, c2).points.to_vector());
  EXPECT_NE(one.points.to_vector(), run(states, clips, c, 8).points.to_vector());
}

TEST(TeacherConfigJson, RoundTripAndErrors) {
  TeacherConfig c;
  c.grid_h = 8;
  c.outlier_fraction = 0.25;
  c.seed = 12345678901234ull;
  nlohmann::json j = c;
  TeacherConfig back = j.get<TeacherConfig>();
  EXPECT_EQ(nlohmann::json(back), j);
  EXPECT_EQ(back.seed, c.seed);
  EXPECT_TRUE(TeacherConfig::exact().is_exact());
  EXPECT_FALSE(TeacherConfig{}.is_exact());
  EXPECT_EQ(nlohmann::json::parse(R"({"grid_w": 4})").get<TeacherConfig>().point_noise, TeacherConfig{}.point_noise);

  auto message = [](const char* text) {
    try {
      nlohmann::json::parse(text).get<TeacherConfig>();
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(message(R"({"point_nosie": 0.1})").find("unknown field 'point_nosie'"), std::string::npos);
  EXPECT_NE(message(R"({"outlier_fraction": 1.5})").find("outlier_fraction"), std::string::npos);
  EXPECT_NE(message(R"({"grid_h": "32"})").find("'grid_h' must be an integer"), std::string::npos);
  EXPECT_NE(message(R"({"seed": -1})").find("non-negative"), std::string::npos);
  EXPECT_NE(message(R"([1, 2])").find("expected a JSON object"), std::string::npos);
}

TEST(SampleClips, DistinctInRangeAndSeeded) {
  const std::vector<int64_t> strides{5, 10, 15, 20};
  auto a = geolam::sample_clips(40, strides, 12, 3, 2);
  ASSERT_EQ(a.size(), 12u);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_GE(a[i].t, 0);
    EXPECT_LT(a[i].t + a[i].k, 40);
    EXPECT_EQ(a[i].episode, 2);
    if (i > 0) {
      EXPECT_TRUE(a[i - 1].t < a[i].t || (a[i - 1].t == a[i].t && a[i - 1].k < a[i].k));
    }
  }
  auto b = geolam::sample_clips(40, strides, 12, 3, 2);
  auto c = geolam::sample_clips(40, strides, 12, 3, 5);
  bool same = true, differs = false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    same = same && a[i].t == b[i].t && a[i].k == b[i].k;
    differs = differs || a[i].t != c[i].t || a[i].k != c[i].k;
  }
  EXPECT_TRUE(same);
  EXPECT_TRUE(differs);
  EXPECT_EQ(geolam::sample_clips(12, strides, 100, 0, 0).size(), 7u + 2u);  // k=5: t<7, k=10: t<2
  EXPECT_TRUE(geolam::sample_clips(5, strides, 10, 0, 0).empty());
  EXPECT_THROW(geolam::sample_clips(40, std::vector<int64_t>{0}, 1, 0, 0), std::runtime_error);
}

// ------------------------------------------------------------------ teacher files

TeacherOutputs small_outputs() {
  SceneState s0 = table_scene(), s1 = s0;
  s1.bodies[1].pose.t += Vec3(0.0, 0.3, 0.0);
  TeacherConfig c;
  c.grid_h = 4;
  c.grid_w = 6;
  return run({s0, s1, s0}, {{0, 1, 4}, {0, 2, 4}}, c);
}

TEST(TeacherFile, RoundTripIsBitwise) {
  TeacherOutputs o = small_outputs();
  geolam::TeacherFileInfo info{"synthetic", "data/demo", R"({"seed":0})"};
  const std::string path = testing::TempDir() + "teacher_roundtrip.safetensors";
  geolam::save_teacher(path, o, info);
  geolam::TeacherFile f = geolam::load_teacher(path);
  EXPECT_EQ(f.info.teacher, "synthetic");
  EXPECT_EQ(f.info.source, "data/demo");
  EXPECT_EQ(f.info.config, R"({"seed":0})");
  EXPECT_EQ(f.outputs.grid_h, 4);
  EXPECT_EQ(f.outputs.grid_w, 6);
  auto same_bits = [](const auto& a, const auto& b) {
    return a.shape() == b.shape() &&
           std::memcmp(a.data(), b.data(), static_cast<std::size_t>(a.numel()) * sizeof(*a.data())) == 0;
  };
  EXPECT_TRUE(same_bits(o.query_uv, f.outputs.query_uv));
  EXPECT_TRUE(same_bits(o.points, f.outputs.points));
  EXPECT_TRUE(same_bits(o.normals, f.outputs.normals));
  EXPECT_TRUE(same_bits(o.uv, f.outputs.uv));
  EXPECT_TRUE(same_bits(o.visibility, f.outputs.visibility));
  EXPECT_TRUE(same_bits(o.confidence, f.outputs.confidence));
  EXPECT_TRUE(same_bits(o.t, f.outputs.t));
  EXPECT_TRUE(same_bits(o.k, f.outputs.k));
  EXPECT_TRUE(same_bits(o.episode, f.outputs.episode));
  // Saving what was loaded gives the same bytes.
  EXPECT_EQ(geolam::serialize_teacher(f.outputs, f.info), geolam::serialize_teacher(o, info));
  std::remove(path.c_str());
}

// 100 single-bit flips, half in the header and half in the data: each refused, naming the file.
TEST(TeacherFile, EveryBitFlipIsRefused) {
  const std::string path = testing::TempDir() + "teacher_flip.safetensors";
  geolam::save_teacher(path, small_outputs(), {"synthetic", "data/demo", "{}"});
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(path, 100, [](const std::string& p) { geolam::load_teacher(p); }),
            100);
}

TEST(TeacherFile, ConcatenatesClipsAndRejectsOtherGrids) {
  TeacherOutputs a = small_outputs();
  std::vector<TeacherOutputs> parts{a, a};
  TeacherOutputs ab = geolam::concat(parts);
  EXPECT_EQ(ab.clips(), 4);
  EXPECT_EQ(ab.points.select(0, 3).to_vector(), a.points.select(0, 1).to_vector());
  EXPECT_EQ(ab.k.to_vector(), (std::vector<int64_t>{1, 2, 1, 2}));
  TeacherOutputs other = a;
  other.grid_h = 6;
  other.grid_w = 4;
  std::vector<TeacherOutputs> mixed{a, other};
  try {
    geolam::concat(mixed);
    ADD_FAILURE() << "mixed grids accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("part 1 has a 6x4 grid"), std::string::npos) << e.what();
  }
  EXPECT_THROW(geolam::concat(std::span<const TeacherOutputs>{}), std::runtime_error);
}

// A teacher file written without the saver's checks, so that it can be wrong.
struct Corruption {
  const char* name;
  std::function<void(TeacherOutputs&, strata::io::Metadata&, std::vector<strata::io::TensorEntry>&)> apply;
  const char* message;  // a piece of the error message
};

std::string raw_file(const TeacherOutputs& o, const Corruption& c) {
  TeacherOutputs x = o;
  for (strata::Tensor<float>* t : {&x.points, &x.normals, &x.uv, &x.visibility, &x.confidence, &x.query_uv})
    *t = t->clone();
  x.k = x.k.clone();
  strata::io::Metadata meta{{"format", "geolam-teacher"}, {"version", "1"},      {"grid_h", std::to_string(o.grid_h)},
                            {"grid_w", std::to_string(o.grid_w)}, {"teacher", "d4rt"}, {"source", "x"}};
  std::vector<strata::io::TensorEntry> extra;
  c.apply(x, meta, extra);
  using strata::io::TensorEntry;
  std::vector<TensorEntry> entries;
  auto add = [&](const char* name, const auto& t) {
    for (const auto& e : extra)
      if (e.name == name) return;  // replaced
    if (t.defined()) entries.push_back(TensorEntry::from(name, t));
  };
  add("query_uv", x.query_uv);
  add("points", x.points);
  add("normals", x.normals);
  add("uv", x.uv);
  add("visibility", x.visibility);
  add("confidence", x.confidence);
  add("t", x.t);
  add("k", x.k);
  add("episode", x.episode);
  for (auto& e : extra) entries.push_back(e);
  return strata::io::serialize_safetensors(entries, meta);
}

TEST(TeacherFile, EveryValidationErrorSaysWhatIsWrong) {
  const TeacherOutputs o = small_outputs();
  using strata::io::Metadata;
  using strata::io::TensorEntry;
  using Entries = std::vector<TensorEntry>;
  auto set = [](strata::Tensor<float>& t, std::initializer_list<int64_t> idx, float v) { t.set(idx, v); };
  const std::vector<Corruption> table{
      {"valid", [](TeacherOutputs&, Metadata&, Entries&) {}, ""},
      {"missing tensor", [](TeacherOutputs& x, Metadata&, Entries&) { x.normals = {}; }, "has no tensor 'normals'"},
      {"wrong dtype",
       [](TeacherOutputs& x, Metadata&, Entries& e) {
         e.push_back(TensorEntry::from("points", x.points.to<double>()));
       },
       "tensor 'points' is F64, expected F32"},
      {"int as float",
       [](TeacherOutputs& x, Metadata&, Entries& e) { e.push_back(TensorEntry::from("k", x.k.to<float>())); },
       "tensor 'k' is F32, expected I64"},
      {"shape mismatch",
       [](TeacherOutputs& x, Metadata&, Entries&) { x.uv = x.uv.slice(0, 0, 1).contiguous(); },
       "tensor 'uv' has shape [1,24,2,2], expected [2,24,2,2]"},
      {"wrong last dim",
       [](TeacherOutputs& x, Metadata&, Entries&) { x.normals = x.normals.slice(3, 0, 2).contiguous(); },
       "tensor 'normals' has shape [2,24,2,2], expected [2,24,2,3]"},
      {"Q is not the grid", [](TeacherOutputs&, Metadata& m, Entries&) { m["grid_h"] = "5"; },
       "'query_uv' has 24 queries but the grid is 5x6 = 30"},
      {"NaN", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.points, {1, 3, 1, 2}, NAN); },
       "tensor 'points' has a NaN at [1,3,1,2]"},
      {"Inf", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.confidence, {0, 2, 0}, INFINITY); },
       "tensor 'confidence' has an Inf at [0,2,0]"},
      {"visibility > 1", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.visibility, {0, 1, 1}, 1.5f); },
       "tensor 'visibility' has 1.5 at [0,1,1], outside [0, 1]"},
      {"confidence < 0", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.confidence, {1, 0, 0}, -0.25f); },
       "tensor 'confidence' has -0.25 at [1,0,0], outside [0, 1]"},
      {"uv far outside", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.uv, {0, 5, 1, 0}, 40.0f); },
       "tensor 'uv' has 40 at [0,5,1,0], outside [-1, 2]"},
      {"query_uv outside", [&](TeacherOutputs& x, Metadata&, Entries&) { set(x.query_uv, {3, 1}, 1.5f); },
       "tensor 'query_uv' has 1.5 at [3,1]"},
      {"non-unit normal",
       [&](TeacherOutputs& x, Metadata&, Entries&) {
         for (int a = 0; a < 3; ++a) set(x.normals, {0, 7, 0, a}, 0.9f);
         set(x.visibility, {0, 7, 0}, 1.0f);
       },
       "visible normals must be unit vectors"},
      {"k = 0", [](TeacherOutputs& x, Metadata&, Entries&) { x.k.set({1}, 0); }, "clip 1 has stride k = 0"},
      {"negative t", [](TeacherOutputs& x, Metadata&, Entries&) { x.t = x.t.clone(); x.t.set({0}, -3); },
       "clip 0 has source frame t = -3"},
      {"wrong format", [](TeacherOutputs&, Metadata& m, Entries&) { m["format"] = "geolam-dataset"; },
       "format is 'geolam-dataset', expected 'geolam-teacher'"},
      {"no format", [](TeacherOutputs&, Metadata& m, Entries&) { m.erase("format"); }, "metadata has no 'format'"},
      {"future version", [](TeacherOutputs&, Metadata& m, Entries&) { m["version"] = "2"; },
       "version '2' is not supported"},
      {"no grid_w", [](TeacherOutputs&, Metadata& m, Entries&) { m.erase("grid_w"); }, "metadata has no 'grid_w'"},
      {"bad grid_h", [](TeacherOutputs&, Metadata& m, Entries&) { m["grid_h"] = "4x"; },
       "metadata 'grid_h' is '4x', not a positive integer"},
      {"no teacher", [](TeacherOutputs&, Metadata& m, Entries&) { m.erase("teacher"); }, "metadata has no 'teacher'"},
  };
  for (const Corruption& c : table) {
    std::string bytes = raw_file(o, c);
    if (std::string(c.name) == "valid") {
      EXPECT_NO_THROW(geolam::parse_teacher(bytes, "valid.safetensors"));
      continue;
    }
    try {
      geolam::parse_teacher(bytes, "bad.safetensors");
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const std::runtime_error& e) {
      std::string m = e.what();
      EXPECT_NE(m.find(c.message), std::string::npos) << c.name << ": " << m;
      EXPECT_NE(m.find("load_teacher: 'bad.safetensors'"), std::string::npos) << c.name << ": " << m;
    }
  }
  // The container itself broken: truncated, and not a safetensors file at all.
  const std::string good = geolam::serialize_teacher(o, {"synthetic", "", ""});
  for (auto [bytes, message] : {std::pair<std::string, const char*>{good.substr(0, good.size() - 10), "truncated"},
                                {good.substr(0, 4), "shorter than the 8-byte header"},
                                {std::string("hello world, not a file"), "header length"}}) {
    try {
      geolam::parse_teacher(bytes, "cut.safetensors");
      ADD_FAILURE() << "accepted a broken container";
    } catch (const std::runtime_error& e) {
      std::string m = e.what();
      EXPECT_NE(m.find("load_teacher"), std::string::npos) << m;
      EXPECT_NE(m.find("cut.safetensors"), std::string::npos) << m;
      EXPECT_NE(m.find(message), std::string::npos) << m;
    }
  }
  EXPECT_THROW(geolam::load_teacher(testing::TempDir() + "no_such_teacher.safetensors"), std::runtime_error);
}

TEST(TeacherFile, ValidateInMemory) {
  TeacherOutputs o = small_outputs();
  EXPECT_NO_THROW(geolam::validate(o));
  TeacherOutputs missing = o;
  missing.confidence = {};
  try {
    geolam::validate(missing);
    ADD_FAILURE() << "missing tensor accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "teacher outputs: tensor 'confidence' is missing");
  }
  // The saver refuses what the loader would refuse.
  TeacherOutputs bad = o;
  bad.visibility = o.visibility.clone();
  bad.visibility.set({0, 0, 0}, 2.0f);
  EXPECT_THROW(geolam::serialize_teacher(bad, {}), std::runtime_error);
  // A non-contiguous view validates like its copy.
  TeacherOutputs view = o;
  view.points = o.points.permute({1, 0, 2, 3}).contiguous().permute({1, 0, 2, 3});
  EXPECT_FALSE(view.points.is_contiguous());
  EXPECT_NO_THROW(geolam::validate(view));
}

}  // namespace
