// Tabletop scenes and human clips: layouts are physical (on the table, apart),
// clips are pure functions of (config, seed), and the evaluation record's
// interval labels equal the scripted motion.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <set>

#include "geolam/world/human.hpp"
#include "geolam/world/render.hpp"
#include "geolam/world/tabletop.hpp"

using namespace geolam;

namespace {

bool is_object(const Body& b) {
  return b.role == BodyRole::Object || b.role == BodyRole::Bowl || b.role == BodyRole::Plate;
}

bool same_pose(const Pose& a, const Pose& b) { return a.R == b.R && a.t == b.t; }
bool same_material(const Material& a, const Material& b) {
  return a.color == b.color && a.color2 == b.color2 && a.pattern == b.pattern && a.scale == b.scale && a.seed == b.seed;
}

// Yaw (about world z) of a rotation that turns only about z.
double yaw(const Mat3& R) { return std::atan2(R(1, 0), R(0, 0)); }

constexpr double kPi = 3.14159265358979323846;

// Clips over many seeds without confounders, made once for the tests below.
const std::vector<HumanClip>& calm_clips() {
  static const std::vector<HumanClip> clips = [] {
    std::vector<HumanClip> v;
    const HumanClipConfig cfg = HumanClipConfig{}.without_confounders();
    for (uint64_t seed = 0; seed < 60; ++seed) v.push_back(make_human_clip(cfg, seed));
    return v;
  }();
  return clips;
}

}  // namespace

// ---------------------------------------------------------------- tabletop

TEST(Tabletop, ObjectsRestOnTheTableApartAndInView) {
  TabletopConfig cfg;
  for (uint64_t seed = 0; seed < 30; ++seed) {
    SceneState s = make_tabletop(cfg, seed);
    ASSERT_EQ(s.bodies[0].role, BodyRole::Table);
    std::vector<const Body*> objects;
    std::set<int> ids;
    for (const Body& b : s.bodies) {
      EXPECT_TRUE(ids.insert(b.id).second) << "duplicate id " << b.id;
      if (is_object(b)) objects.push_back(&b);
    }
    ASSERT_GE(static_cast<int>(objects.size()), cfg.min_objects);
    ASSERT_LE(static_cast<int>(objects.size()), cfg.max_objects);
    for (size_t i = 0; i < objects.size(); ++i) {
      const Body& a = *objects[i];
      // Resting: a ray straight down just beside the lowest point finds the table under it,
      // and a ray down through the centre hits the object first.
      EXPECT_NEAR(a.pose.t.z(), rest_height(a.shape, a.size), 1e-12);
      auto hit = raycast(s, a.pose.t + Vec3(0, 0, 1.0), Vec3(0, 0, -1));
      ASSERT_TRUE(hit.has_value());
      EXPECT_EQ(s.bodies[hit->body].id, a.id);
      EXPECT_LE(Vec3(a.pose.t.x(), a.pose.t.y(), 0).norm(), cfg.placement_radius + 1e-12);
      double u, v;
      ASSERT_TRUE(project(s.camera, a.pose.t, &u, &v, nullptr));
      EXPECT_GT(u, 0.0);
      EXPECT_LT(u, 1.0);
      EXPECT_GT(v, 0.0);
      EXPECT_LT(v, 1.0);
      for (size_t j = i + 1; j < objects.size(); ++j) {
        const Body& b = *objects[j];
        const double gap = Vec3(a.pose.t.x() - b.pose.t.x(), a.pose.t.y() - b.pose.t.y(), 0).norm();
        EXPECT_GT(gap, footprint_radius(a.shape, a.size) + footprint_radius(b.shape, b.size));
      }
    }
  }
}

TEST(Tabletop, DeterministicFromTheSeed) {
  SceneState a = make_tabletop(TabletopConfig{}, uint64_t{5}), b = make_tabletop(TabletopConfig{}, uint64_t{5});
  SceneState c = make_tabletop(TabletopConfig{}, uint64_t{6});
  ASSERT_EQ(a.bodies.size(), b.bodies.size());
  for (size_t i = 0; i < a.bodies.size(); ++i) {
    EXPECT_TRUE(same_pose(a.bodies[i].pose, b.bodies[i].pose));
    EXPECT_EQ(a.bodies[i].material.color, b.bodies[i].material.color);
  }
  EXPECT_TRUE(same_pose(a.camera.pose, b.camera.pose));
  EXPECT_FALSE(same_pose(a.camera.pose, c.camera.pose));
}

TEST(Tabletop, AddBodyTakesTheNextIdAndFindFreeSpotAvoidsObjects) {
  SceneState s = make_tabletop(TabletopConfig{}, uint64_t{3});
  int max_id = 0;
  for (const Body& b : s.bodies) max_id = std::max(max_id, b.id);
  Body extra;
  const int index = add_body(s, extra);
  EXPECT_EQ(index, static_cast<int>(s.bodies.size()) - 1);
  EXPECT_EQ(s.bodies.back().id, max_id + 1);
  strata::Generator gen(1);
  Sampler rng(gen);
  for (int k = 0; k < 20; ++k) {
    auto spot = find_free_spot(s, 0.03, 0.25, 0.01, rng);
    if (!spot) continue;
    EXPECT_LE(spot->norm(), 0.25);
    for (const Body& b : s.bodies) {
      if (!is_object(b)) continue;
      EXPECT_GE(Vec3(b.pose.t.x() - spot->x(), b.pose.t.y() - spot->y(), 0).norm(),
                0.03 + footprint_radius(b.shape, b.size) + 0.01 - 1e-12);
    }
  }
}

TEST(Tabletop, CameraMotionAndLightDriftAreFunctionsOfTime) {
  SceneState s = make_tabletop(TabletopConfig{}, uint64_t{2});
  CameraMotion m;
  m.pan_rate = 0.1;
  Camera c = camera_at(s.camera, m, 2.0);
  EXPECT_EQ(c.pose.t, s.camera.pose.t);  // a pan keeps the eye
  EXPECT_NEAR(yaw(c.pose.R * s.camera.pose.R.transpose()), 0.2, 1e-12);
  m = CameraMotion{};
  m.dolly_rate = 0.05;
  c = camera_at(s.camera, m, 2.0);
  EXPECT_NEAR((c.pose.t - s.camera.pose.t - 0.1 * s.camera.pose.R.col(2)).norm(), 0.0, 1e-12);
  m = CameraMotion{};
  m.shake_angle = 0.01;
  m.shake_offset = 0.003;
  strata::Generator gen(4);
  Sampler rng(gen);
  sample_shake(m, rng);
  c = camera_at(s.camera, m, 0.7);
  const double moved = (c.pose.t - s.camera.pose.t).norm();
  EXPECT_GT(moved, 0.0);
  EXPECT_LE(moved, std::sqrt(3.0) * 0.003 + 1e-12);
  EXPECT_EQ(camera_at(s.camera, m, 0.7).pose.R, c.pose.R);
  Light l = light_at(s.light, LightDrift{0.5, 0.1}, 2.0);
  EXPECT_NEAR(l.diffuse, s.light.diffuse * 1.2, 1e-12);
  EXPECT_NEAR(l.direction.z(), s.light.direction.z(), 1e-12);
}

TEST(Tabletop, ConfigJsonRoundTripsAndRejectsBadInput) {
  TabletopConfig c;
  c.max_objects = 3;
  c.camera_azimuth_deg = 90.0;
  nlohmann::json j = c;
  EXPECT_EQ(j.get<TabletopConfig>(), c);
  EXPECT_THROW(nlohmann::json({{"max_objcts", 3}}).get<TabletopConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"max_objects", "3"}}).get<TabletopConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"max_objects", 3.5}}).get<TabletopConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"min_objects", 4}, {"max_objects", 2}}).get<TabletopConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"max_objects", 1ll << 40}}).get<TabletopConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json::array().get<TabletopConfig>(), std::invalid_argument);
}

// ---------------------------------------------------------------- human clips

TEST(HumanClip, DeterministicFromConfigAndSeed) {
  HumanClipConfig cfg;
  cfg.p_camera_shake = cfg.p_object_slide = 1.0;
  HumanClip a = make_human_clip(cfg, 42), b = make_human_clip(cfg, 42), c = make_human_clip(cfg, 43);
  ASSERT_EQ(a.frames(), b.frames());
  for (int f = 0; f < a.frames(); ++f) {
    ASSERT_EQ(a.states[f].bodies.size(), b.states[f].bodies.size());
    for (size_t i = 0; i < a.states[f].bodies.size(); ++i)
      EXPECT_TRUE(same_pose(a.states[f].bodies[i].pose, b.states[f].bodies[i].pose));
    EXPECT_TRUE(same_pose(a.states[f].camera.pose, b.states[f].camera.pose));
    EXPECT_EQ(a.record.hand_position[f], b.record.hand_position[f]);
    EXPECT_EQ(a.record.motion_class[f], b.record.motion_class[f]);
  }
  EXPECT_NE(a.record.hand_position[a.frames() - 1], c.record.hand_position[c.frames() - 1]);
}

TEST(HumanClip, EveryFrameHasARecordAndBodiesKeepTheirIds) {
  HumanClipConfig cfg;
  cfg.frames = 20;
  HumanClip clip = make_human_clip(cfg, 9);
  ASSERT_EQ(clip.frames(), 20);
  const HumanRecord& r = clip.record;
  EXPECT_EQ(r.frames(), 20);
  EXPECT_EQ(r.hand_rotation.size(), 20u);
  EXPECT_EQ(r.camera_position.size(), 20u);
  EXPECT_EQ(r.camera_rotation.size(), 20u);
  EXPECT_EQ(r.motion_class.size(), 20u);
  const size_t n = clip.states[0].bodies.size();
  int hand_parts = 0;
  for (const Body& b : clip.states[0].bodies) hand_parts += b.role == BodyRole::Hand;
  EXPECT_EQ(hand_parts, kHandParts);
  for (int f = 0; f < clip.frames(); ++f) {
    const SceneState& s = clip.states[f];
    ASSERT_EQ(s.bodies.size(), n);
    for (size_t i = 0; i < n; ++i) EXPECT_EQ(s.bodies[i].id, clip.states[0].bodies[i].id);
    EXPECT_DOUBLE_EQ(s.time, f / cfg.fps);
    // The record is the state: the palm body sits at the recorded hand pose,
    // and the recorded camera is the state's camera.
    const Body& palm = s.bodies[static_cast<size_t>(clip.hand_first_body)];
    EXPECT_EQ(palm.pose.t, r.hand_position[f]);
    EXPECT_EQ(palm.pose.R, r.hand_rotation[f]);
    EXPECT_EQ(s.camera.pose.t, r.camera_position[f]);
    EXPECT_EQ(s.camera.pose.R, r.camera_rotation[f]);
    EXPECT_GE(static_cast<int>(r.motion_class[f]), 0);
    EXPECT_LT(static_cast<int>(r.motion_class[f]), kNumHumanMotions);
  }
  // Segments tile the clip.
  ASSERT_FALSE(clip.segments.empty());
  EXPECT_EQ(clip.segments.front().first, 0);
  EXPECT_EQ(clip.segments.back().last, clip.frames() - 1);
  for (size_t i = 1; i < clip.segments.size(); ++i) EXPECT_EQ(clip.segments[i].first, clip.segments[i - 1].last);
}

TEST(HumanClip, SegmentLabelsEqualTheScriptedMotion) {
  const HumanClipConfig cfg;
  int checked[kNumHumanMotions] = {};
  for (const HumanClip& clip : calm_clips()) {
    for (const HumanSegment& s : clip.segments) {
      const int k = s.last - s.first;
      HumanIntervalLabel L = interval_label(clip, s.first, k);
      const Mat3& Rc = clip.record.camera_rotation[s.first];
      const Vec3 right = Rc.col(0), forward = Vec3(Rc(0, 2), Rc(1, 2), 0).normalized();
      const double d = s.displacement.norm();
      EXPECT_NEAR((L.displacement_world - s.displacement).norm(), 0.0, 1e-9);
      switch (s.motion) {
        case HumanMotion::PushLeft:
        case HumanMotion::PushRight: {
          // Along the camera's x axis by the scripted amount, nothing else.
          const double sign = s.motion == HumanMotion::PushLeft ? -1.0 : 1.0;
          EXPECT_NEAR((L.displacement_camera - Vec3(sign * d, 0, 0)).norm(), 0.0, 1e-9);
          if (s.complete) {
            EXPECT_GE(d, 0.02);
          }
          EXPECT_LE(d, cfg.push_max + 1e-12);
          EXPECT_NEAR(L.rotation_world.norm(), 0.0, 1e-9);
          break;
        }
        case HumanMotion::PushForward:
        case HumanMotion::Pull: {
          const double sign = s.motion == HumanMotion::PushForward ? 1.0 : -1.0;
          EXPECT_NEAR((L.displacement_world - sign * d * forward).norm(), 0.0, 1e-9);
          EXPECT_NEAR(L.displacement_world.dot(right), 0.0, 1e-9);
          if (s.complete) {
            EXPECT_GE(d, 0.02);
          }
          break;
        }
        case HumanMotion::Lift:
        case HumanMotion::Place: {
          const double sign = s.motion == HumanMotion::Lift ? 1.0 : -1.0;
          EXPECT_NEAR((L.displacement_world - Vec3(0, 0, sign * d)).norm(), 0.0, 1e-9);
          if (s.complete) {
            EXPECT_GE(d, cfg.lift_min - 1e-12);
          }
          EXPECT_LE(d, cfg.lift_max + 1e-12);
          break;
        }
        case HumanMotion::Rotate:
          // A turn about the world vertical by the scripted angle, in place.
          EXPECT_NEAR((L.rotation_world - Vec3(0, 0, s.angle)).norm(), 0.0, 1e-9);
          EXPECT_NEAR(d, 0.0, 1e-12);
          EXPECT_LE(std::abs(s.angle), cfg.rotate_max_deg * kPi / 180 + 1e-12);
          break;
        case HumanMotion::Idle:
          EXPECT_EQ(d, 0.0);
          EXPECT_EQ(L.motion, HumanMotion::Idle);
          break;
        case HumanMotion::Reach:
          EXPECT_NEAR((L.rotation_world - Vec3(0, 0, s.angle)).norm(), 0.0, 1e-9);
          break;
      }
      // The interval's class is the segment's, unless the hand barely moved.
      if (L.path_length >= kIdlePathLength || L.turn >= kIdleTurn)
        EXPECT_EQ(L.motion, s.motion) << to_string(s.motion);
      else
        EXPECT_EQ(L.motion, HumanMotion::Idle);
      checked[static_cast<int>(s.motion)] += L.motion == s.motion;
      // Camera-frame labels are the world labels seen from the camera at t.
      EXPECT_NEAR((Rc * L.displacement_camera - L.displacement_world).norm(), 0.0, 1e-12);
      EXPECT_NEAR((Rc * L.rotation_camera - L.rotation_world).norm(), 0.0, 1e-12);
    }
  }
  // Every class is produced (and so was checked above) somewhere in 60 clips.
  for (int c = 0; c < kNumHumanMotions; ++c)
    EXPECT_GT(checked[c], 0) << to_string(static_cast<HumanMotion>(c));
}

TEST(HumanClip, ObjectsInContactMoveWithTheHand) {
  int pushes = 0, lifts = 0, turns = 0;
  for (const HumanClip& clip : calm_clips()) {
    for (const HumanSegment& s : clip.segments) {
      if (s.body < 0) continue;
      const Pose& a = clip.states[s.first].bodies[s.body].pose;
      const Pose& b = clip.states[s.last].bodies[s.body].pose;
      switch (s.motion) {
        case HumanMotion::PushLeft:
        case HumanMotion::PushRight:
        case HumanMotion::PushForward:
        case HumanMotion::Pull:
        case HumanMotion::Lift:
        case HumanMotion::Place:
          EXPECT_NEAR((b.t - a.t - s.displacement).norm(), 0.0, 1e-9) << to_string(s.motion);
          pushes += s.motion != HumanMotion::Lift && s.motion != HumanMotion::Place;
          lifts += s.motion == HumanMotion::Lift;
          break;
        case HumanMotion::Rotate:
          EXPECT_NEAR(std::remainder(yaw(b.R * a.R.transpose()) - s.angle, 2 * kPi), 0.0, 1e-9);
          ++turns;
          break;
        default: break;
      }
      // Objects the segment does not touch stay where they were.
      for (size_t i = 1; i < clip.states[s.first].bodies.size(); ++i) {
        const Body& o = clip.states[s.first].bodies[i];
        if (!is_object(o) || static_cast<int>(i) == s.body) continue;
        EXPECT_TRUE(same_pose(o.pose, clip.states[s.last].bodies[i].pose));
      }
    }
  }
  EXPECT_GT(pushes, 0);
  EXPECT_GT(lifts, 0);
  EXPECT_GT(turns, 0);
}

TEST(HumanClip, ObjectsEndOnTheTableAndApart) {
  for (const HumanClip& clip : calm_clips()) {
    const SceneState& s = clip.states.back();
    for (size_t i = 0; i < s.bodies.size(); ++i) {
      if (!is_object(s.bodies[i])) continue;
      const Body& a = s.bodies[i];
      // Never below the table; above it only while held (the clip may end mid-lift).
      EXPECT_GE(a.pose.t.z(), rest_height(a.shape, a.size) - 1e-9);
      if (a.pose.t.z() > rest_height(a.shape, a.size) + 1e-9) continue;
      for (size_t j = i + 1; j < s.bodies.size(); ++j) {
        if (!is_object(s.bodies[j])) continue;
        const Body& b = s.bodies[j];
        if (b.pose.t.z() > rest_height(b.shape, b.size) + 1e-9) continue;
        EXPECT_GT(Vec3(a.pose.t.x() - b.pose.t.x(), a.pose.t.y() - b.pose.t.y(), 0).norm(),
                  footprint_radius(a.shape, a.size) + footprint_radius(b.shape, b.size));
      }
    }
  }
}

TEST(HumanClip, IntervalLabelsComposeAndFollowTheClassRule) {
  const HumanClip& clip = calm_clips()[3];
  const HumanRecord& r = clip.record;
  const int T = r.frames();
  for (int t = 0; t + 4 < T; t += 3) {
    // Displacements add up over adjacent intervals; rotations compose.
    HumanIntervalLabel a = interval_label(r, t, 2), b = interval_label(r, t + 2, 2), ab = interval_label(r, t, 4);
    EXPECT_NEAR((a.displacement_world + b.displacement_world - ab.displacement_world).norm(), 0.0, 1e-12);
    const Mat3 Ra = Eigen::AngleAxisd(a.rotation_world.norm(), a.rotation_world.norm() > 0 ? Vec3(a.rotation_world.normalized()) : Vec3::UnitZ()).toRotationMatrix();
    const Mat3 Rb = Eigen::AngleAxisd(b.rotation_world.norm(), b.rotation_world.norm() > 0 ? Vec3(b.rotation_world.normalized()) : Vec3::UnitZ()).toRotationMatrix();
    EXPECT_NEAR((rotation_vector(Rb * Ra) - ab.rotation_world).norm(), 0.0, 1e-9);
    // The class is the majority of the steps' classes (or idle when still).
    int count[kNumHumanMotions] = {};
    for (int f = t; f < t + 4; ++f) ++count[static_cast<int>(r.motion_class[f])];
    if (ab.path_length >= kIdlePathLength || ab.turn >= kIdleTurn)
      for (int c = 0; c < kNumHumanMotions; ++c) EXPECT_LE(count[c], count[static_cast<int>(ab.motion)]);
    else
      EXPECT_EQ(ab.motion, HumanMotion::Idle);
  }
  EXPECT_THROW(interval_label(r, -1, 2), std::invalid_argument);
  EXPECT_THROW(interval_label(r, 0, 0), std::invalid_argument);
  EXPECT_THROW(interval_label(r, T - 2, 2), std::invalid_argument);
  EXPECT_NO_THROW(interval_label(r, T - 3, 2));
}

TEST(HumanClip, ConfoundersActOnlyWhenDrawn) {
  HumanClipConfig calm = HumanClipConfig{}.without_confounders();
  HumanClipConfig busy = calm;
  busy.p_camera_pan = busy.p_camera_dolly = busy.p_camera_shake = 1.0;
  busy.p_light_drift = busy.p_table_change = busy.p_object_slide = 1.0;
  busy.scene.min_objects = 3;
  calm.scene.min_objects = 3;
  HumanClip a = make_human_clip(calm, 17), b = make_human_clip(busy, 17);
  const int T = a.frames();
  // Confounders draw from their own stream: the scene and the hand's look are the same.
  ASSERT_EQ(a.states[0].bodies.size(), b.states[0].bodies.size());
  for (int i = 0; i < a.hand_first_body; ++i)
    EXPECT_TRUE(same_pose(a.states[0].bodies[i].pose, b.states[0].bodies[i].pose));
  EXPECT_EQ(a.hand.skin.color, b.hand.skin.color);
  for (int f = 1; f < T; ++f) {
    EXPECT_TRUE(same_pose(a.states[f].camera.pose, a.states[0].camera.pose));
    EXPECT_EQ(a.states[f].light.direction, a.states[0].light.direction);
    EXPECT_EQ(a.states[f].bodies[0].material.color, a.states[0].bodies[0].material.color);
  }
  ASSERT_TRUE(b.confounders.pan && b.confounders.dolly && b.confounders.shake && b.confounders.light_drift);
  EXPECT_FALSE(same_pose(b.states[T - 1].camera.pose, b.states[0].camera.pose));
  EXPECT_NE(b.states[T - 1].light.diffuse, b.states[0].light.diffuse);
  ASSERT_GE(b.confounders.table_change_time, 0.0);
  EXPECT_NE(b.states[T - 1].bodies[0].material.color, b.states[0].bodies[0].material.color);
  // The sliding object moves at its velocity and the hand never acts on it.
  const int slide = b.confounders.sliding_body;
  ASSERT_GE(slide, 1);
  const double moving = b.confounders.slide_end - b.confounders.slide_start;
  EXPECT_NEAR((b.states[T - 1].bodies[slide].pose.t - b.states[0].bodies[slide].pose.t -
               b.confounders.slide_velocity * moving).norm(), 0.0, 1e-12);
  for (const HumanSegment& s : b.segments) EXPECT_NE(s.body, slide);
  // Camera-frame labels use the moving camera of frame t.
  HumanIntervalLabel L = interval_label(b, 10, 8);
  const Mat3& Rc = b.states[10].camera.pose.R;
  EXPECT_NEAR((Rc.transpose() * L.displacement_world - L.displacement_camera).norm(), 0.0, 1e-12);
  EXPECT_NEAR((Rc.transpose() * L.rotation_world - L.rotation_camera).norm(), 0.0, 1e-12);
}

TEST(HumanClip, TheHandIsRenderedAndMoves) {
  HumanClipConfig cfg;
  cfg.frames = 12;
  int seen = 0;
  for (uint64_t seed = 0; seed < 4; ++seed) {
    HumanClip clip = make_human_clip(cfg, seed);
    const int first_id = clip.states[0].bodies[static_cast<size_t>(clip.hand_first_body)].id;
    for (int f = 0; f < clip.frames(); f += 4) {
      Frame fr = render(clip.states[f], 32, 32);
      int hand = 0;
      for (int p = 0; p < 32 * 32; ++p) hand += fr.id.data()[p] >= first_id && fr.id.data()[p] < first_id + kHandParts;
      seen += hand > 0;
    }
  }
  EXPECT_GE(seen, 10);  // of 12 frames
}

// The paired-confounder test's second rendering keeps the motion and changes
// only what it names.
TEST(HumanClip, AnAppearanceChangeKeepsTheMotionAndChangesOnlyItsConfounder) {
  HumanClipConfig cfg;
  cfg.frames = 20;
  cfg.p_camera_pan = 1.0;     // the script plans pushes under these cameras
  cfg.p_object_slide = 1.0;
  const uint64_t seed = 5;
  const HumanClip own = make_human_clip(cfg, seed);
  for (int c = 0; c < kNumAppearanceChanges; ++c) {
    const auto change = static_cast<AppearanceChange>(c);
    SCOPED_TRACE(to_string(change));
    const HumanClip other = make_human_clip(cfg, seed, change, 77);
    ASSERT_EQ(other.frames(), own.frames());
    bool table = false, light = false, camera = false;
    for (int f = 0; f < own.frames(); ++f) {
      const SceneState &a = own.states[f], &b = other.states[f];
      ASSERT_EQ(a.bodies.size(), b.bodies.size());
      for (size_t i = 0; i < a.bodies.size(); ++i) EXPECT_TRUE(same_pose(a.bodies[i].pose, b.bodies[i].pose));
      EXPECT_EQ(own.record.hand_position[f], other.record.hand_position[f]);
      EXPECT_EQ(own.record.motion_class[f], other.record.motion_class[f]);
      table = table || !same_material(a.bodies[0].material, b.bodies[0].material);
      light = light || a.light.direction != b.light.direction || a.light.diffuse != b.light.diffuse;
      camera = camera || !same_pose(a.camera.pose, b.camera.pose);
    }
    EXPECT_EQ(table, change == AppearanceChange::TableCovering);
    EXPECT_EQ(light, change == AppearanceChange::LightDrift);
    EXPECT_EQ(camera, change == AppearanceChange::CameraShake);
    // The changed table covers the table from the first frame on.
    if (change == AppearanceChange::TableCovering) {
      EXPECT_FALSE(same_material(own.states[0].bodies[0].material, other.states[0].bodies[0].material));
    }
  }
  // The change's seed draws it; the same seed, the same change.
  const HumanClip a = make_human_clip(cfg, seed, AppearanceChange::CameraShake, 3);
  const HumanClip b = make_human_clip(cfg, seed, AppearanceChange::CameraShake, 3);
  const HumanClip d = make_human_clip(cfg, seed, AppearanceChange::CameraShake, 4);
  EXPECT_TRUE(same_pose(a.states[7].camera.pose, b.states[7].camera.pose));
  EXPECT_FALSE(same_pose(a.states[7].camera.pose, d.states[7].camera.pose));
}

TEST(HumanClip, ConfigJsonRoundTripsAndRejectsBadInput) {
  HumanClipConfig c;
  c.frames = 48;
  c.p_camera_pan = 0.7;
  c.scene.max_objects = 2;
  nlohmann::json j = c;
  EXPECT_EQ(j.get<HumanClipConfig>(), c);
  // Partial JSON edits the defaults.
  HumanClipConfig d = nlohmann::json({{"fps", 5.0}, {"scene", {{"min_objects", 2}}}}).get<HumanClipConfig>();
  EXPECT_EQ(d.fps, 5.0);
  EXPECT_EQ(d.scene.min_objects, 2);
  EXPECT_EQ(d.frames, HumanClipConfig{}.frames);
  EXPECT_THROW(nlohmann::json({{"frame", 3}}).get<HumanClipConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"frames", 1}}).get<HumanClipConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"p_camera_pan", 1.5}}).get<HumanClipConfig>(), std::invalid_argument);
  EXPECT_THROW(nlohmann::json({{"scene", {{"bogus", 1}}}}).get<HumanClipConfig>(), std::invalid_argument);
  EXPECT_NO_THROW(HumanClipConfig{}.validate());
}

TEST(HumanMotion, NamesRoundTrip) {
  for (int c = 0; c < kNumHumanMotions; ++c) {
    const auto m = static_cast<HumanMotion>(c);
    EXPECT_EQ(human_motion_from_string(to_string(m)), m);
    EXPECT_EQ(human_motion_from_int(c), m);
  }
  EXPECT_STREQ(to_string(HumanMotion::PushLeft), "push-left");
  EXPECT_THROW(human_motion_from_string("shove"), std::invalid_argument);
  EXPECT_THROW(human_motion_from_int(9), std::invalid_argument);
}

TEST(Rotations, RotationVectorInvertsAxisAngle) {
  const Vec3 axis = Vec3(0.3, -0.5, 0.8).normalized();
  for (double angle : {0.0, 1e-9, 1e-4, 0.5, 2.0, 3.14159265358979323846 - 1e-7, 3.14159265358979323846}) {
    const Vec3 w = rotation_vector(axis_angle_matrix(axis, angle));
    EXPECT_NEAR(w.norm(), angle, 1e-9) << angle;
    if (angle > 1e-6) {
      EXPECT_NEAR(std::abs(w.normalized().dot(axis)), 1.0, 1e-6) << angle;
    }
    // Up to the sign ambiguity at π, the vector rebuilds the rotation.
    EXPECT_NEAR((axis_angle_matrix(w.norm() > 0 ? Vec3(w.normalized()) : axis, w.norm()) -
                 axis_angle_matrix(axis, angle)).norm(), 0.0, 1e-6) << angle;
  }
  EXPECT_NEAR((rotation_vector(rot_z(-0.7)) - Vec3(0, 0, -0.7)).norm(), 0.0, 1e-12);
}
