#pragma once
// How a human clip is scripted (human.hpp has the motion rules): the chain of
// segments the hand performs, each a minimum-jerk move of the hand with any
// object it holds or pushes, and the confounders drawn for the clip. Internal
// to make_human_clip except for the two records it leaves in a HumanClip.
#include <algorithm>
#include <array>
#include <cmath>
#include <utility>
#include <vector>

#include "hand.hpp"
#include "human_config.hpp"
#include "human_motion.hpp"
#include "sampler.hpp"
#include "scene.hpp"
#include "tabletop.hpp"

namespace geolam {

// One scripted segment: frames [first, last], the hand's scripted motion.
struct HumanSegment {
  HumanMotion motion = HumanMotion::Idle;
  int first = 0, last = 0;
  int body = -1;                        // index of the object it acts on or carries, -1 if none
  Vec3 displacement = Vec3::Zero();     // hand, last minus first, world
  double angle = 0.0;                   // hand turn about world z, radians
  bool complete = true;                 // false if the clip ends before the segment does
};

// Which confounders act in a clip, with their drawn parameters.
struct HumanConfounders {
  CameraMotion camera;  // zero rates/amplitudes when absent
  LightDrift light;
  bool pan = false, dolly = false, shake = false, light_drift = false;
  double table_change_time = -1.0;  // seconds; < 0: no change
  Material table_after;
  int sliding_body = -1;            // index; -1: none
  Vec3 slide_velocity = Vec3::Zero();  // m/s, world
  double slide_start = 0.0, slide_end = 0.0;  // seconds
};

namespace human_detail {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

inline double min_jerk(double s) { return s * s * s * (10.0 + s * (-15.0 + 6.0 * s)); }

inline double wrap_angle(double a) { return std::remainder(a, 2.0 * kPi); }

// Unit horizontal part of v (v must not be vertical).
inline Vec3 horizontal(const Vec3& v) { return Vec3(v.x(), v.y(), 0.0).normalized(); }

inline double yaw_of(const Mat3& hand_rotation) {
  const Vec3 f = hand_rotation.col(1);  // the fingers' direction
  return std::atan2(f.y(), f.x());
}

// The scripting state: per-frame hand poses and body poses written so far,
// and what the hand holds. Frame f (the planning cursor) is the last written.
class Script {
 public:
  Script(const HumanClipConfig& cfg, Sampler& rng, const SceneState& base, const HandAppearance& look,
         const std::vector<Camera>& cameras, const HumanConfounders& conf, std::vector<int> movable)
      : cfg_(cfg), rng_(rng), base_(base), look_(look), cameras_(cameras), conf_(conf), movable_(std::move(movable)) {
    const int T = cfg.frames;
    hand.resize(static_cast<size_t>(T));
    poses.assign(static_cast<size_t>(T), std::vector<Pose>(base.bodies.size()));
    step_class.assign(static_cast<size_t>(T), HumanMotion::Idle);
    for (size_t i = 0; i < base.bodies.size(); ++i) poses[0][i] = base.bodies[i].pose;
    for (const Body& b : base.bodies)
      if (is_object(b)) tallest_ = std::max(tallest_, b.pose.t.z() + top_offset(b.shape, b.size));
    const Vec3 fwd = horizontal(cameras[0].pose.R.col(2));
    yaw_ref_ = std::atan2(fwd.y(), fwd.x());
  }

  std::vector<HandPose> hand;                 // [T]
  std::vector<std::vector<Pose>> poses;       // [T][bodies]
  std::vector<HumanMotion> step_class;        // [T]
  std::vector<HumanSegment> segments;

  void start(const HandPose& h) { hand[0] = h; }

  void run() {
    const int T = cfg_.frames;
    while (f_ < T - 1) {
      if (remaining() < 3) {  // too short for a motion at a human pace
        segment(HumanMotion::Idle, hand_at(), lifted_ ? grasped_ : -1, 0.0, remaining());
        break;
      }
      // A class the state cannot do now (place with nothing held, a push with
      // no room) is redrawn a few times before the hand rests instead.
      bool done = false;
      for (int attempt = 0; attempt < 3 && !done; ++attempt) done = act(draw_motion());
      if (!done) segment(HumanMotion::Idle, hand_at(), lifted_ ? grasped_ : -1, 0.0, rng_.integer(2, 4));
    }
  }

 private:
  const HumanClipConfig& cfg_;
  Sampler& rng_;
  const SceneState& base_;
  const HandAppearance& look_;
  const std::vector<Camera>& cameras_;
  const HumanConfounders& conf_;
  std::vector<int> movable_;  // objects the hand may touch
  int f_ = 0;
  int grasped_ = -1;      // object held from above (on the table or lifted)
  bool lifted_ = false;
  double lift_height_ = 0.0;
  int contact_body_ = -1;  // the hand rests against this object, ready to push it again...
  HumanMotion contact_motion_ = HumanMotion::Idle;  // ...in this direction
  double tallest_ = 0.0;
  double yaw_ref_ = 0.0;

  static bool is_object(const Body& b) {
    return b.role == BodyRole::Object || b.role == BodyRole::Bowl || b.role == BodyRole::Plate;
  }
  int remaining() const { return cfg_.frames - 1 - f_; }
  HandPose hand_at() const { return hand[static_cast<size_t>(f_)]; }
  const Pose& pose_of(int body) const { return poses[static_cast<size_t>(f_)][static_cast<size_t>(body)]; }
  const Body& body(int i) const { return base_.bodies[static_cast<size_t>(i)]; }
  double palm_half_thickness() const { return look_.scale * HandGeometry::palm_half_thickness; }
  double top_of(int i) const { return pose_of(i).t.z() + top_offset(body(i).shape, body(i).size); }
  Body body_now(int i) const {
    Body b = body(i);
    b.pose = pose_of(i);
    return b;
  }

  // Largest curl (up to `want`) whose finger tips stay above the table.
  double safe_curl(double z, double want) const {
    const double reach = 2.0 * look_.scale * (HandGeometry::finger_half_length[1] + HandGeometry::finger_radius);
    const double room = z - 0.2 * palm_half_thickness() - 0.004;
    if (room <= 0) return 0.0;
    return std::min(want, std::asin(std::min(1.0, room / reach)));
  }

  // A hand turn of about `angle` that keeps the fingers within ±100° of the
  // camera's initial viewing direction (the arm comes from the camera's side).
  double bounded_turn(const Mat3& R, double angle) const {
    const double rel = wrap_angle(yaw_of(R) - yaw_ref_);
    const double limit = 100.0 * kDeg;
    if (std::abs(rel + angle) <= limit) return angle;
    if (std::abs(rel - angle) <= limit) return -angle;
    return std::clamp(-rel, -std::abs(angle), std::abs(angle));
  }

  // Camera directions at the cursor, projected on the table.
  Vec3 camera_right() const { return horizontal(cameras_[static_cast<size_t>(f_)].pose.R.col(0)); }
  Vec3 camera_forward() const { return horizontal(cameras_[static_cast<size_t>(f_)].pose.R.col(2)); }

  // Can object `i` stand at horizontal centre c (on the table, clear of the others)?
  bool object_fits(int i, const Vec3& c) const {
    const double r = footprint_radius(body(i).shape, body(i).size);
    if (Vec3(c.x(), c.y(), 0).norm() + r > cfg_.scene.placement_radius + 0.1) return false;
    for (size_t j = 0; j < base_.bodies.size(); ++j) {
      if (static_cast<int>(j) == i || !is_object(base_.bodies[j])) continue;
      const Vec3& p = poses[static_cast<size_t>(f_)][j].t;
      const double need = r + footprint_radius(base_.bodies[j].shape, base_.bodies[j].size) + 0.005;
      if (Vec3(p.x() - c.x(), p.y() - c.y(), 0).norm() < need) return false;
    }
    return true;
  }

  // Is the hand at pose h clear of every object but `except` that reaches up to it?
  bool hand_fits(const HandPose& h, int except) const {
    const HandOutline o = hand_outline(look_, h.curl);
    const double bottom = h.position.z() - palm_half_thickness();
    for (size_t j = 0; j < base_.bodies.size(); ++j) {
      if (static_cast<int>(j) == except || !is_object(base_.bodies[j])) continue;
      if (top_of(static_cast<int>(j)) < bottom) continue;
      const Vec3& p = poses[static_cast<size_t>(f_)][j].t;
      const double r = footprint_radius(base_.bodies[j].shape, base_.bodies[j].size);
      for (int q = 0; q < o.count; ++q) {
        const Vec3 w = h.rotation * o.points[static_cast<size_t>(q)] + h.position;
        if (Vec3(w.x() - p.x(), w.y() - p.y(), 0).norm() < r + o.radius[static_cast<size_t>(q)] + 0.005) return false;
      }
    }
    return true;
  }

  std::vector<int> shuffled_movable() {
    std::vector<int> v = movable_;
    for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[static_cast<size_t>(rng_.integer(0, static_cast<int>(i) - 1))]);
    return v;
  }

  // Writes frames f+1 .. f+n: the hand moves to `goal` (turning by `angle`
  // about the vertical) with an arc of height `arc`, carrying `carried`. A
  // segment the clip's end cuts short keeps its pace and stops part way.
  void segment(HumanMotion motion, const HandPose& goal, int carried, double arc, int n, double angle = 0.0) {
    if (remaining() <= 0) return;
    n = std::max(n, 1);
    const int written = std::min(n, remaining());
    const HandPose h0 = hand_at();
    const Pose hand0 = h0.pose();
    const Pose carried0 = carried >= 0 ? pose_of(carried) : Pose{};
    const bool rolls = carried >= 0 && body(carried).shape == ShapeKind::Sphere &&
                       motion != HumanMotion::Lift && motion != HumanMotion::Place && motion != HumanMotion::Rotate;
    const int first = f_;
    for (int step = 1; step <= written; ++step) {
      const size_t f = static_cast<size_t>(first + step);
      const double m = min_jerk(static_cast<double>(step) / n);
      HandPose h;
      h.position = h0.position + m * (goal.position - h0.position) + Vec3(0, 0, arc * std::sin(kPi * m));
      h.rotation = rot_z(angle * m) * h0.rotation;
      h.curl = h0.curl + m * (goal.curl - h0.curl);
      hand[f] = h;
      poses[f] = poses[f - 1];
      if (conf_.sliding_body >= 0) {
        const double t = static_cast<double>(f) / cfg_.fps;
        const double moving = std::clamp(t, conf_.slide_start, conf_.slide_end) - conf_.slide_start;
        Pose p = poses[0][static_cast<size_t>(conf_.sliding_body)];
        p.t += conf_.slide_velocity * moving;
        poses[f][static_cast<size_t>(conf_.sliding_body)] = p;
      }
      if (carried >= 0) {
        Pose p = h.pose() * hand0.inverse() * carried0;
        if (rolls) {
          const Vec3 moved = p.t - carried0.t;
          const Vec3 axis = Vec3::UnitZ().cross(moved);
          if (axis.norm() > 1e-12) p.R = axis_angle_matrix(axis, moved.norm() / body(carried).size.x()) * carried0.R;
        }
        poses[f][static_cast<size_t>(carried)] = p;
      }
      step_class[f - 1] = motion;
    }
    f_ = first + written;
    HumanSegment s;
    s.motion = motion;
    s.first = first;
    s.last = f_;
    s.body = carried;
    s.displacement = hand_at().position - h0.position;
    s.angle = angle * min_jerk(static_cast<double>(written) / n);
    s.complete = written == n;
    segments.push_back(s);
  }

  int duration() { return rng_.integer(cfg_.min_segment_frames, cfg_.max_segment_frames); }

  // Desired classes are drawn with these weights; reaches also come as the
  // prerequisite of most others, so free reaches are drawn less often.
  HumanMotion draw_motion() {
    static constexpr std::array<double, kNumHumanMotions> kWeight = {0.4, 1.2, 1.2, 1.2, 1.0, 1.2, 1.5, 1.0, 0.6};
    double total = 0;
    for (double w : kWeight) total += w;
    double u = rng_.uniform() * total;
    for (int c = 0; c < kNumHumanMotions; ++c) {
      u -= kWeight[static_cast<size_t>(c)];
      if (u < 0) return static_cast<HumanMotion>(c);
    }
    return HumanMotion::Idle;
  }

  // A reach to `goal` (a yaw change already folded into goal.rotation, by `angle`).
  void reach(const HandPose& goal, double angle) {
    const HandPose h0 = hand_at();
    const double travel = Vec3(goal.position.x() - h0.position.x(), goal.position.y() - h0.position.y(), 0).norm();
    double arc = 0.0;
    if (travel > 0.02) arc = std::max(0.03, tallest_ + 0.05 - std::max(h0.position.z(), goal.position.z()));
    // A reach takes as long as its path needs at a human pace (0.45-0.75 m/s on average).
    const double path = (goal.position - h0.position).norm() + 2.0 * arc;
    const int n = std::clamp(static_cast<int>(std::lround(path * cfg_.fps / rng_.uniform(0.45, 0.75))),
                             std::min(3, cfg_.max_segment_frames), cfg_.max_segment_frames);
    segment(HumanMotion::Reach, goal, -1, arc, n, angle);
    grasped_ = -1;
    contact_body_ = -1;
  }

  HandPose turned(double angle) const {
    HandPose g = hand_at();
    g.rotation = rot_z(angle) * g.rotation;
    return g;
  }

  // Reaches to grasp object i from above; false (and nothing written) if the hand would not fit.
  bool reach_grasp(int i) {
    const double angle = bounded_turn(hand_at().rotation, rng_.uniform(-20.0, 20.0) * kDeg);
    HandPose g = turned(angle);
    const Vec3 c = pose_of(i).t;
    g.position = Vec3(c.x(), c.y(), top_of(i) + palm_half_thickness() + 0.003);
    g.curl = safe_curl(g.position.z(), 0.9);
    if (!hand_fits(g, i)) return false;
    reach(g, angle);
    grasped_ = i;
    return true;
  }

  bool place() {
    if (!lifted_) return false;
    HandPose g = hand_at();
    g.position.z() -= lift_height_;
    segment(HumanMotion::Place, g, grasped_, 0.0, duration());
    lifted_ = false;
    lift_height_ = 0.0;
    return true;
  }

  // Puts a lifted object down first, if any; false if that used up the clip.
  bool put_down() {
    if (!lifted_) return true;
    place();
    return remaining() >= 3;
  }

  // The longest of a few shrinking distances (from a random one in [push_min,
  // push_max]) that moves object i along dir through free space; 0 if none.
  double free_distance(int i, const Vec3& dir) {
    double d = rng_.uniform(cfg_.push_min, cfg_.push_max);
    const Vec3 c = pose_of(i).t;
    for (int attempt = 0; attempt < 4 && d >= 0.02; ++attempt, d *= 0.7) {
      bool clear = true;  // along the whole way, not just at the end
      for (double part : {0.25, 0.5, 0.75, 1.0}) clear = clear && object_fits(i, c + part * d * dir);
      if (clear) return d;
    }
    return 0.0;
  }

  bool push(HumanMotion want) {
    if (!put_down()) return true;
    const Vec3 dir = want == HumanMotion::PushLeft ? Vec3(-camera_right())
                     : want == HumanMotion::PushRight ? camera_right()
                                                      : camera_forward();
    const double angle = bounded_turn(hand_at().rotation, rng_.uniform(-20.0, 20.0) * kDeg);
    for (int i : shuffled_movable()) {
      const double d = free_distance(i, dir);
      if (d <= 0) continue;
      const bool ready = contact_body_ == i && contact_motion_ == want;
      HandPose g = ready ? hand_at() : turned(angle);
      if (!ready) {
        g.position.z() = palm_half_thickness() + 0.004;
        g.curl = safe_curl(g.position.z(), 0.15);
        const Vec3 c = pose_of(i).t;
        const double gap = horizontal_support(body_now(i), dir) + hand_support(look_, g, dir) + 0.004;
        g.position.x() = c.x() - gap * dir.x();
        g.position.y() = c.y() - gap * dir.y();
        if (!hand_fits(g, i)) continue;
        reach(g, angle);
        if (remaining() < 3) return true;
      }
      HandPose end = hand_at();
      end.position += d * dir;
      segment(want, end, i, 0.0, duration());
      contact_body_ = i;
      contact_motion_ = want;
      grasped_ = -1;
      return true;
    }
    return false;
  }

  // Grasps some object from above (the held one if any); false if none fits.
  bool ensure_grasp() {
    if (grasped_ >= 0) return true;
    for (int i : shuffled_movable())
      if (reach_grasp(i)) return true;
    return false;
  }

  bool pull() {
    if (!put_down()) return true;
    const Vec3 dir = -camera_forward();
    if (grasped_ < 0) {
      // Pick an object that has room to come toward the camera before reaching for it.
      for (int i : shuffled_movable()) {
        if (free_distance(i, dir) > 0 && reach_grasp(i)) break;
      }
      if (grasped_ < 0) return false;
      if (remaining() < 3) return true;
    }
    const double d = free_distance(grasped_, dir);
    if (d <= 0) return false;
    HandPose end = hand_at();
    end.position += d * dir;
    segment(HumanMotion::Pull, end, grasped_, 0.0, duration());
    return true;
  }

  bool lift() {
    if (lifted_) return false;
    if (!ensure_grasp()) return false;
    if (remaining() < 3) return true;
    const double h = rng_.uniform(cfg_.lift_min, cfg_.lift_max);
    HandPose end = hand_at();
    end.position.z() += h;
    segment(HumanMotion::Lift, end, grasped_, 0.0, duration());
    lifted_ = true;
    lift_height_ = h;
    return true;
  }

  bool rotate() {
    // Most turns hold an object; some turn the empty hand.
    if (grasped_ < 0 && rng_.bernoulli(0.6)) {
      if (!ensure_grasp()) return false;
      if (remaining() < 3) return true;
    }
    const double angle =
        bounded_turn(hand_at().rotation, rng_.sign() * rng_.uniform(cfg_.rotate_min_deg, cfg_.rotate_max_deg) * kDeg);
    segment(HumanMotion::Rotate, turned(angle), grasped_, 0.0, duration(), angle);
    contact_body_ = -1;
    return true;
  }

  bool free_reach() {
    if (!put_down()) return true;
    std::vector<int> all;
    for (size_t j = 0; j < base_.bodies.size(); ++j)
      if (is_object(base_.bodies[j])) all.push_back(static_cast<int>(j));
    if (all.empty()) return false;
    const int i = all[static_cast<size_t>(rng_.integer(0, static_cast<int>(all.size()) - 1))];
    const double angle = bounded_turn(hand_at().rotation, rng_.uniform(-20.0, 20.0) * kDeg);
    HandPose g = turned(angle);
    const Vec3 c = pose_of(i).t;
    const double r = rng_.uniform(0.0, 0.04), a = rng_.uniform(0.0, 2.0 * kPi);
    g.position = Vec3(c.x() + r * std::cos(a), c.y() + r * std::sin(a), top_of(i) + rng_.uniform(0.04, 0.08));
    g.curl = rng_.uniform(0.2, 0.5);
    reach(g, angle);
    return true;
  }

  bool act(HumanMotion want) {
    switch (want) {
      case HumanMotion::Reach: return free_reach();
      case HumanMotion::PushLeft:
      case HumanMotion::PushRight:
      case HumanMotion::PushForward: return push(want);
      case HumanMotion::Pull: return pull();
      case HumanMotion::Lift: return lift();
      case HumanMotion::Place: return place();
      case HumanMotion::Rotate: return rotate();
      case HumanMotion::Idle:
        segment(HumanMotion::Idle, hand_at(), lifted_ ? grasped_ : -1, 0.0, rng_.integer(2, 5));
        return true;
    }
    return false;
  }
};

inline HumanConfounders sample_confounders(const HumanClipConfig& cfg, const SceneState& scene, Sampler& rng) {
  HumanConfounders c;
  const double duration = (cfg.frames - 1) / cfg.fps;
  auto amount = [&](double max) { return rng.sign() * rng.uniform(0.3, 1.0) * max; };
  // Every draw happens whether or not the confounder is on, so switching one
  // off leaves the others (and the rest of the clip) unchanged.
  c.pan = rng.bernoulli(cfg.p_camera_pan);
  double pan = amount(cfg.max_pan_deg_per_s * kDeg);
  c.dolly = rng.bernoulli(cfg.p_camera_dolly);
  double dolly = amount(cfg.max_dolly_m_per_s);
  c.shake = rng.bernoulli(cfg.p_camera_shake);
  double shake_angle = rng.uniform(0.3, 1.0) * cfg.max_shake_deg * kDeg;
  double shake_offset = rng.uniform(0.3, 1.0) * cfg.max_shake_m;
  sample_shake(c.camera, rng);
  if (c.pan) c.camera.pan_rate = pan;
  if (c.dolly) c.camera.dolly_rate = dolly;
  if (c.shake) {
    c.camera.shake_angle = shake_angle;
    c.camera.shake_offset = shake_offset;
  }
  c.light_drift = rng.bernoulli(cfg.p_light_drift);
  double yaw = amount(cfg.max_light_yaw_deg_per_s * kDeg), intensity = amount(cfg.max_light_intensity_per_s);
  if (c.light_drift) c.light = LightDrift{yaw, intensity};
  bool change = rng.bernoulli(cfg.p_table_change);
  double when = rng.uniform(0.2, 0.8) * duration;
  c.table_after = random_table_material(rng);
  if (change) c.table_change_time = when;

  bool slide = rng.bernoulli(cfg.p_object_slide);
  std::vector<int> objects;
  for (size_t j = 0; j < scene.bodies.size(); ++j)
    if (scene.bodies[j].role != BodyRole::Table) objects.push_back(static_cast<int>(j));
  int pick = objects.empty() ? -1 : objects[static_cast<size_t>(rng.integer(0, static_cast<int>(objects.size()) - 1))];
  double heading = rng.uniform(0.0, 2.0 * kPi), speed = rng.uniform(0.3, 1.0) * cfg.max_slide_m_per_s;
  double start = rng.uniform(0.0, 0.5) * duration;
  // The hand needs something to touch: only a scene of two or more objects lends one out.
  if (slide && objects.size() >= 2 && speed > 0) {
    const Body& b = scene.bodies[static_cast<size_t>(pick)];
    Vec3 v(std::cos(heading), std::sin(heading), 0.0);
    // Head back toward the centre if the slide would leave the placement area.
    const Vec3 end = b.pose.t + v * speed * (duration - start);
    if (Vec3(end.x(), end.y(), 0).norm() > cfg.scene.placement_radius + 0.05) v = -v;
    c.sliding_body = pick;
    c.slide_velocity = v * speed;
    c.slide_start = start;
    c.slide_end = duration;
  }
  return c;
}

}  // namespace human_detail

}  // namespace geolam
