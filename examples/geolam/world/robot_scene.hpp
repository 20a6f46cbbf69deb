#pragma once
// The robot task's scenes: a table, a plate, a bowl and a parallel gripper,
// laid out at random from a seed (robot_sim.hpp moves them). The layout is a
// function of (config, seed) only, and never of the task, so one layout can
// be posed as either task; the task only chooses the goal:
//   task 0  put the bowl on the plate;
//   task 1  put the bowl on the table beside the plate, at the plate's right
//           (+y, the camera's right) at a fixed offset.
// The bowl starts at least `min_bowl_goal` from both goals, so a policy that
// does nothing never succeeds, and anywhere in a region several times wider
// than the capture funnel (capture_funnel.hpp), so a blind policy rarely does.
//
// In-domain scenes share the table, the light and a family of white ceramic
// bowls (as the paper's training scenes do). Out-of-domain scenes shift what
// the paper's OOD trials shift: a novel bowl (another shape and colour), or a
// novel table covering with 2-3 distractor objects, or both.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/generator.hpp>

#include "config_json.hpp"
#include "gripper.hpp"
#include "sampler.hpp"
#include "scene.hpp"
#include "task_variant.hpp"

namespace geolam {

enum class Domain : int { InDomain, OutOfDomain };
// What an out-of-domain scene changes; Any draws Bowl, Background or Both from the seed.
enum class OodShift : int { Any, Bowl, Background, Both };

const char* to_string(Domain d);
Domain domain_from_string(const std::string& s);  // "id" | "ood"
const char* to_string(OodShift s);
OodShift ood_shift_from_string(const std::string& s);

// The simulator's constants. They are part of the config (and so of each
// episode's metadata) because the recorded states depend on them.
struct RobotPhysics {
  double dt = 0.1;                       // simulated seconds per control step
  double max_step = 0.03;                // largest end-effector move per step, metres (0.3 m/s)
  double gripper_rate = 0.1;             // largest opening change per step (a full stroke in 1 s)
  Vec3 workspace_lo{-0.30, -0.34, 0.0};  // end-effector box; z is raised to keep the finger tips
  Vec3 workspace_hi{0.30, 0.34, 0.30};   //   tip_clearance above the table
  double tip_clearance = 0.002;
  // Which grasp rule (task_variant.hpp): the capture funnel of capture_funnel.hpp,
  // or (strict) the end effector within grasp_tolerance of the bowl's axis.
  TaskVariant variant = TaskVariant::Calibrated;
  double grasp_tolerance = 0.012;
  double release_margin = 0.004;         // pads this far beyond the bowl's width let it go
  double contact_slack = 0.002;          // a closing gap this far inside the wall still grasps
  double place_tolerance = 0.03;         // success: bowl centre within this of the goal
  double beside_offset = 0.15;           // task 1 goal: plate centre + (0, beside_offset, 0)
  GripperGeometry gripper;
};

struct RobotSceneConfig {
  Domain domain = Domain::InDomain;
  OodShift ood_shift = OodShift::Any;  // out-of-domain scenes only
  int task = 0;                        // 0: bowl onto plate, 1: bowl beside plate
  RobotPhysics physics;
};
inline constexpr int kRobotTasks = 2;

struct BowlSpec {
  double radius = 0.05;       // outer sphere radius (ShapeKind::Bowl size.x)
  double rim_height = 0.038;  // size.z
  double thickness = 0.004;   // size.y
  Material material;

  // Outer width of the bowl at height z above its base (0 outside [0, rim]).
  double width_at(double z) const {
    if (!(z >= 0.0) || z > rim_height) return 0.0;
    const double r2 = radius * radius - (radius - z) * (radius - z);
    return 2.0 * std::sqrt(std::max(r2, 0.0));
  }
  // Horizontal radius of the widest part below the rim.
  double outer_radius() const { return 0.5 * width_at(std::min(rim_height, radius)); }
};

struct RobotLayout {
  Domain domain = Domain::InDomain;
  OodShift shift = OodShift::Any;  // resolved for OOD scenes (Bowl, Background or Both); Any for ID
  int task = 0;
  BowlSpec bowl;
  Vec3 bowl_start = Vec3::Zero();  // bowl base centre on the table
  Vec3 plate_position = Vec3::Zero();  // plate centre (its base is on the table)
  double plate_radius = 0.075, plate_half_height = 0.006;
  Vec3 goal = Vec3::Zero();        // where task `task` wants the bowl's base centre
  Vec3 ee_start = Vec3::Zero();
  SceneState base;                 // every body at its start pose; robot_sim.hpp moves bowl and gripper
  int bowl_index = -1, plate_index = -1, gripper_index = -1;  // gripper: first of three bodies

  double plate_top() const { return plate_position.z() + plate_half_height; }
};

// The robot scenes' camera, the same in every layout. Nearly overhead (8° from
// vertical, from the +x side) and framed on the start region plus the largest
// object's radius: a tilt foreshortens the far side of the table, and the
// far side is where the capture funnel spans the fewest pixels (calibration.hpp,
// docs/geolam/calibration.md); at 45° it frames the region with 2 % to spare.
struct RobotCameraSpec {
  Vec3 eye{0.10, 0.0, 0.80};
  Vec3 target{0.0, 0.0, 0.0};
  double fov_x_deg = 45.0;
};
inline Camera robot_camera(const RobotCameraSpec& c = {}) { return Camera::look_at(c.eye, c.target, c.fov_x_deg); }

// Bowl base-centre goal of `task` in a layout (the table or the plate top).
Vec3 robot_goal(const RobotLayout& layout, int task, const RobotPhysics& physics);

RobotLayout sample_robot_layout(const RobotSceneConfig& config, uint64_t seed);

// Splits one seed into independent streams (SplitMix64 of seed and stream).
uint64_t mix_seed(uint64_t seed, uint64_t stream);

void to_json(nlohmann::json& j, const RobotPhysics& p);
void from_json(const nlohmann::json& j, RobotPhysics& p);
void to_json(nlohmann::json& j, const RobotSceneConfig& c);
void from_json(const nlohmann::json& j, RobotSceneConfig& c);

// ---------------------------------------------------------------- inline definitions

inline const char* to_string(Domain d) { return d == Domain::InDomain ? "id" : "ood"; }
inline Domain domain_from_string(const std::string& s) {
  if (s == "id") return Domain::InDomain;
  if (s == "ood") return Domain::OutOfDomain;
  throw std::invalid_argument("domain: expected \"id\" or \"ood\", got \"" + s + "\"");
}
inline const char* to_string(OodShift s) {
  switch (s) {
    case OodShift::Any: return "any";
    case OodShift::Bowl: return "bowl";
    case OodShift::Background: return "background";
    case OodShift::Both: return "both";
  }
  return "?";
}
inline OodShift ood_shift_from_string(const std::string& s) {
  for (OodShift v : {OodShift::Any, OodShift::Bowl, OodShift::Background, OodShift::Both})
    if (s == to_string(v)) return v;
  throw std::invalid_argument("ood_shift: expected any, bowl, background or both, got \"" + s + "\"");
}

inline uint64_t mix_seed(uint64_t seed, uint64_t stream) {
  uint64_t z = seed + 0x9E3779B97F4A7C15ull * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

namespace robot_detail {

// A colour moved by up to ±amount per channel, kept in [0,1].
inline Vec3 jitter(Sampler& d, const Vec3& c, double amount) {
  const double a = d.uniform(-amount, amount), b = d.uniform(-amount, amount), e = d.uniform(-amount, amount);
  return (c + Vec3(a, b, e)).cwiseMax(0.0).cwiseMin(1.0);
}

inline double dist_xy(const Vec3& a, const Vec3& b) { return std::hypot(a.x() - b.x(), a.y() - b.y()); }

// Where objects may start (the end-effector workspace is a little larger).
inline constexpr double kRegionX = 0.17, kRegionY = 0.23;
inline constexpr double kMinBowlPlate = 0.19;   // centre to centre
inline constexpr double kMinBowlGoal = 0.12;    // bowl start to either task's goal
inline constexpr double kMinDistractor = 0.11;  // distractor to bowl, plate, goals and each other

inline bool in_region(const Vec3& p) { return std::abs(p.x()) <= kRegionX && std::abs(p.y()) <= kRegionY; }

inline Material solid(const Vec3& c, double specular) {
  Material m;
  m.color = c;
  m.color2 = c;
  m.pattern = Pattern::Solid;
  m.specular = specular;
  return m;
}

inline Body make_body(int id, BodyRole role, ShapeKind shape, const Vec3& size, const Material& m, const Vec3& t) {
  Body b;
  b.id = id;
  b.role = role;
  b.shape = shape;
  b.size = size;
  b.material = m;
  b.pose.t = t;
  return b;
}

// The in-domain bowl family: white-to-cream ceramic, nearly the same size.
inline BowlSpec in_domain_bowl(Sampler& d) {
  BowlSpec b;
  b.radius = d.uniform(0.048, 0.052);
  b.rim_height = d.uniform(0.036, 0.040);
  b.thickness = 0.004;
  b.material = solid(jitter(d, Vec3(0.86, 0.84, 0.78), 0.03), 0.35);
  return b;
}

// A novel bowl: smaller and deeper, saturated colour, sometimes striped.
inline BowlSpec novel_bowl(Sampler& d) {
  static const std::array<Vec3, 5> palette{Vec3(0.75, 0.12, 0.10), Vec3(0.12, 0.30, 0.75), Vec3(0.15, 0.55, 0.20),
                                           Vec3(0.85, 0.45, 0.08), Vec3(0.45, 0.15, 0.55)};
  BowlSpec b;
  b.radius = d.uniform(0.041, 0.046);
  b.rim_height = b.radius * d.uniform(0.85, 0.95);
  b.thickness = 0.003;
  b.material = solid(jitter(d, palette[static_cast<std::size_t>(d.integer(0, 4))], 0.04), 0.25);
  if (d.uniform() < 0.5) {
    b.material.pattern = Pattern::Stripes;
    b.material.color2 = b.material.color * 0.45;
    b.material.scale = 0.012;
  }
  return b;
}

inline Material in_domain_table() {
  Material m;
  m.color = Vec3(0.50, 0.32, 0.18);
  m.color2 = Vec3(0.34, 0.20, 0.10);
  m.pattern = Pattern::Wood;
  m.scale = 0.09;
  m.seed = 7;
  m.specular = 0.08;
  return m;
}

// Another covering: a checked or striped cloth, or a mottled mat.
inline Material novel_table(Sampler& d) {
  static const std::array<std::array<Vec3, 2>, 4> pairs{{{Vec3(0.15, 0.25, 0.55), Vec3(0.85, 0.85, 0.82)},
                                                        {Vec3(0.20, 0.45, 0.25), Vec3(0.90, 0.86, 0.70)},
                                                        {Vec3(0.60, 0.15, 0.15), Vec3(0.55, 0.55, 0.55)},
                                                        {Vec3(0.30, 0.30, 0.32), Vec3(0.70, 0.68, 0.60)}}};
  const auto& pair = pairs[static_cast<std::size_t>(d.integer(0, 3))];
  Material m;
  m.color = jitter(d, pair[0], 0.04);
  m.color2 = jitter(d, pair[1], 0.04);
  const int kind = d.integer(0, 2);
  m.pattern = kind == 0 ? Pattern::Checker : (kind == 1 ? Pattern::Stripes : Pattern::Noise);
  m.scale = kind == 2 ? d.uniform(0.05, 0.08) : d.uniform(0.06, 0.10);  // coarse: visible, not aliased, at 96 px
  m.seed = d.bits();
  m.specular = 0.04;
  return m;
}

// A small box, cylinder or sphere resting on the table.
inline Body distractor(Sampler& d, int id, const Vec3& at) {
  static const std::array<Vec3, 6> palette{Vec3(0.80, 0.70, 0.10), Vec3(0.10, 0.60, 0.65), Vec3(0.70, 0.20, 0.50),
                                           Vec3(0.25, 0.25, 0.25), Vec3(0.90, 0.50, 0.40), Vec3(0.35, 0.55, 0.15)};
  const int kind = d.integer(0, 2);
  const Material m = solid(jitter(d, palette[static_cast<std::size_t>(d.integer(0, 5))], 0.05), 0.2);
  if (kind == 0) {
    Vec3 half(d.uniform(0.015, 0.03), d.uniform(0.015, 0.03), d.uniform(0.015, 0.035));
    Body b = make_body(id, BodyRole::Distractor, ShapeKind::Box, half, m, Vec3(at.x(), at.y(), half.z()));
    const double yaw = d.uniform(0.0, 3.14159265358979323846);
    b.pose.R = Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix();
    return b;
  }
  if (kind == 1) {
    Vec3 size(d.uniform(0.015, 0.025), 0.0, d.uniform(0.02, 0.04));
    return make_body(id, BodyRole::Distractor, ShapeKind::Cylinder, size, m, Vec3(at.x(), at.y(), size.z()));
  }
  const double r = d.uniform(0.015, 0.028);
  return make_body(id, BodyRole::Distractor, ShapeKind::Sphere, Vec3(r, r, r), m, Vec3(at.x(), at.y(), r));
}

inline Vec3 region_point(Sampler& d) { return Vec3(d.uniform(-kRegionX, kRegionX), d.uniform(-kRegionY, kRegionY), 0); }

}  // namespace robot_detail

inline Vec3 robot_goal(const RobotLayout& layout, int task, const RobotPhysics& physics) {
  if (task == 0) return Vec3(layout.plate_position.x(), layout.plate_position.y(), layout.plate_top());
  return Vec3(layout.plate_position.x(), layout.plate_position.y() + physics.beside_offset, 0.0);
}

inline RobotLayout sample_robot_layout(const RobotSceneConfig& config, uint64_t seed) {
  using namespace robot_detail;
  if (config.task < 0 || config.task >= kRobotTasks)
    throw std::runtime_error("robot scene: task must be 0 (bowl onto plate) or 1 (bowl beside plate), got " +
                             std::to_string(config.task));
  strata::Generator gen(mix_seed(seed, 1));
  Sampler d(gen);
  RobotLayout L;
  L.domain = config.domain;
  L.task = config.task;
  const double u = d.uniform();
  if (config.domain == Domain::OutOfDomain) {
    L.shift = config.ood_shift;
    if (L.shift == OodShift::Any)
      L.shift = u < 1.0 / 3 ? OodShift::Bowl : (u < 2.0 / 3 ? OodShift::Background : OodShift::Both);
  }
  const bool novel_bowl = L.shift == OodShift::Bowl || L.shift == OodShift::Both;
  const bool novel_background = L.shift == OodShift::Background || L.shift == OodShift::Both;
  L.bowl = novel_bowl ? robot_detail::novel_bowl(d) : in_domain_bowl(d);
  L.plate_radius = d.uniform(0.071, 0.079);
  L.plate_half_height = 0.006;

  // Rejection sampling; the constraints leave most of the region feasible, so
  // a few dozen tries suffice and the cap is never reached in practice.
  const RobotPhysics& P = config.physics;
  bool placed = false;
  for (int attempt = 0; attempt < 10000 && !placed; ++attempt) {
    Vec3 plate = region_point(d), bowl = region_point(d);
    RobotLayout probe = L;
    probe.plate_position = plate;
    const Vec3 g0 = robot_goal(probe, 0, P), g1 = robot_goal(probe, 1, P);
    placed = in_region(g1) && dist_xy(bowl, plate) >= kMinBowlPlate && dist_xy(bowl, g0) >= kMinBowlGoal &&
             dist_xy(bowl, g1) >= kMinBowlGoal;
    if (placed) {
      L.plate_position = plate;
      L.bowl_start = bowl;
    }
  }
  if (!placed)
    throw std::runtime_error("robot scene: could not place the bowl and the plate (seed " + std::to_string(seed) + ")");
  L.goal = robot_goal(L, config.task, P);
  L.ee_start = Vec3(d.uniform(-0.08, -0.02), d.uniform(-0.06, 0.06), d.uniform(0.20, 0.24));

  // Bodies, in index order = id order.
  SceneState& S = L.base;
  S.camera = robot_camera();
  S.light = Light{};
  S.light.direction = Vec3(-0.35, -0.25, -1.0);
  const Material table = novel_background ? novel_table(d) : in_domain_table();
  S.bodies.push_back(make_body(0, BodyRole::Table, ShapeKind::Plane, Vec3(0.9, 0.9, 0.0), table, Vec3::Zero()));
  Material plate_m = solid(jitter(d, Vec3(0.90, 0.91, 0.93), 0.02), 0.3);
  L.plate_index = static_cast<int>(S.bodies.size());
  S.bodies.push_back(make_body(1, BodyRole::Plate, ShapeKind::Plate, Vec3(L.plate_radius, 0.0, L.plate_half_height),
                               plate_m, L.plate_position + Vec3(0, 0, L.plate_half_height)));
  L.bowl_index = static_cast<int>(S.bodies.size());
  const Vec3 bowl_size(L.bowl.radius, L.bowl.thickness, L.bowl.rim_height);
  S.bodies.push_back(make_body(2, BodyRole::Bowl, ShapeKind::Bowl, bowl_size, L.bowl.material, L.bowl_start));
  L.gripper_index = static_cast<int>(S.bodies.size());
  const Material finger = solid(Vec3(0.18, 0.18, 0.20), 0.5), wrist = solid(Vec3(0.40, 0.42, 0.45), 0.5);
  for (const Body& b : gripper_bodies(P.gripper, L.ee_start, 1.0, 3, finger, wrist)) S.bodies.push_back(b);
  if (novel_background) {
    const int n = d.integer(2, 3);
    std::vector<Vec3> taken{L.bowl_start, L.plate_position, robot_goal(L, 0, P), robot_goal(L, 1, P)};
    for (int i = 0, attempt = 0; i < n && attempt < 10000; ++attempt) {
      Vec3 at(d.uniform(-kRegionX - 0.05, kRegionX + 0.05), d.uniform(-kRegionY - 0.05, kRegionY + 0.05), 0);
      bool ok = true;
      for (const Vec3& p : taken) ok = ok && dist_xy(at, p) >= kMinDistractor;
      if (!ok) continue;
      taken.push_back(at);
      S.bodies.push_back(distractor(d, 6 + i, at));
      ++i;
    }
  }
  return L;
}

// ---------------------------------------------------------------- JSON
// Readers follow config_json.hpp: unknown keys and wrong types are errors
// that name the key; a missing key keeps its default.

namespace robot_detail {

inline nlohmann::json vec_json(const Vec3& v) { return nlohmann::json::array({v.x(), v.y(), v.z()}); }
inline void read_vec(const nlohmann::json& j, const char* key, Vec3& v, const char* what) {
  auto it = j.find(key);
  if (it == j.end()) return;
  if (!it->is_array() || it->size() != 3 || !(*it)[0].is_number() || !(*it)[1].is_number() || !(*it)[2].is_number())
    throw std::invalid_argument(std::string(what) + ": '" + key + "' must be an array of 3 numbers, got " + it->dump());
  v = Vec3((*it)[0].get<double>(), (*it)[1].get<double>(), (*it)[2].get<double>());
}
inline void read_string(const nlohmann::json& j, const char* key, std::string& v, const char* what) {
  auto it = j.find(key);
  if (it == j.end()) return;
  if (!it->is_string())
    throw std::invalid_argument(std::string(what) + ": '" + key + "' must be a string, got " + it->dump());
  v = it->get<std::string>();
}

}  // namespace robot_detail

inline void to_json(nlohmann::json& j, const RobotPhysics& p) {
  using robot_detail::vec_json;
  j = nlohmann::json{{"dt", p.dt},
                     {"max_step", p.max_step},
                     {"gripper_rate", p.gripper_rate},
                     {"workspace_lo", vec_json(p.workspace_lo)},
                     {"workspace_hi", vec_json(p.workspace_hi)},
                     {"tip_clearance", p.tip_clearance},
                     {"task_variant", to_string(p.variant)},
                     {"grasp_tolerance", p.grasp_tolerance},
                     {"release_margin", p.release_margin},
                     {"contact_slack", p.contact_slack},
                     {"place_tolerance", p.place_tolerance},
                     {"beside_offset", p.beside_offset},
                     {"gap_min", p.gripper.gap_min},
                     {"gap_max", p.gripper.gap_max},
                     {"finger_half", vec_json(p.gripper.finger_half)},
                     {"wrist_half", vec_json(p.gripper.wrist_half)}};
}

inline void from_json(const nlohmann::json& j, RobotPhysics& p) {
  using config_json::read;
  using robot_detail::read_vec;
  const char* w = "robot physics";
  p = RobotPhysics{};
  config_json::check_keys(j, nlohmann::json(p), w);
  read(j, "dt", p.dt, w);
  read(j, "max_step", p.max_step, w);
  read(j, "gripper_rate", p.gripper_rate, w);
  read_vec(j, "workspace_lo", p.workspace_lo, w);
  read_vec(j, "workspace_hi", p.workspace_hi, w);
  read(j, "tip_clearance", p.tip_clearance, w);
  std::string variant = to_string(p.variant);
  robot_detail::read_string(j, "task_variant", variant, w);
  p.variant = task_variant_from_string(variant);
  read(j, "grasp_tolerance", p.grasp_tolerance, w);
  read(j, "release_margin", p.release_margin, w);
  read(j, "contact_slack", p.contact_slack, w);
  read(j, "place_tolerance", p.place_tolerance, w);
  read(j, "beside_offset", p.beside_offset, w);
  read(j, "gap_min", p.gripper.gap_min, w);
  read(j, "gap_max", p.gripper.gap_max, w);
  read_vec(j, "finger_half", p.gripper.finger_half, w);
  read_vec(j, "wrist_half", p.gripper.wrist_half, w);
  if (!(p.dt > 0) || !(p.max_step > 0) || !(p.gripper_rate > 0) || !(p.gripper.gap_max > p.gripper.gap_min) ||
      !(p.workspace_lo.array() < p.workspace_hi.array()).all())
    throw std::invalid_argument(
        "robot physics: dt, max_step and gripper_rate must be positive, gap_max > gap_min and workspace_lo < "
        "workspace_hi");
}

inline void to_json(nlohmann::json& j, const RobotSceneConfig& c) {
  j = nlohmann::json{{"domain", to_string(c.domain)},
                     {"ood_shift", to_string(c.ood_shift)},
                     {"task", c.task},
                     {"physics", c.physics}};
}

inline void from_json(const nlohmann::json& j, RobotSceneConfig& c) {
  const char* w = "robot scene config";
  c = RobotSceneConfig{};
  config_json::check_keys(j, nlohmann::json(c), w);
  std::string domain = to_string(c.domain), shift = to_string(c.ood_shift);
  robot_detail::read_string(j, "domain", domain, w);
  robot_detail::read_string(j, "ood_shift", shift, w);
  c.domain = domain_from_string(domain);
  c.ood_shift = ood_shift_from_string(shift);
  config_json::read(j, "task", c.task, w);
  if (c.task < 0 || c.task >= kRobotTasks)
    throw std::invalid_argument("robot scene config: task must be 0 or 1, got " + std::to_string(c.task));
  if (j.contains("physics")) c.physics = j.at("physics").get<RobotPhysics>();
}

}  // namespace geolam
