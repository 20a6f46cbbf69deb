#pragma once
// What the synthetic teacher gets wrong, and how much. A learned 4D teacher
// such as D4RT is not exact: its 3D error grows with distance, it is unsure
// near depth edges and about hidden points, it sometimes calls a visible point
// hidden (or the reverse), and a few of its tracks are simply wrong while it
// stays confident about them. Every one of these is a field here; exact()
// turns them all off, which gives the geometry as it is.
//
// Serialized as a JSON object with these field names; missing fields keep
// their defaults, unknown fields are an error (a typo must not pass silently).
#include <cmath>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace geolam {

struct TeacherConfig {
  int64_t grid_h = 32, grid_w = 32;  // query grid at the source frame (cell centres)

  // Noise. rho is the point's distance from the reference camera, metres.
  double point_noise = 0.01;    // 3D error std per axis = point_noise · rho (1 cm at 1 m)
  double uv_noise = 0.002;      // 2D error std per axis, normalized image units (0.5 px at 256)
  double normal_noise = 0.05;   // std per axis of a perturbation added to the unit normal, then renormalized

  // Confidence = exp(-confidence_decay · rho) · (edge_confidence near a depth edge)
  //                                           · (occluded_confidence where the point is hidden).
  double confidence_decay = 0.1;     // per metre
  double edge_threshold = 0.1;       // a relative depth jump |z_a - z_b| / min(z_a, z_b) above this is an edge
  int64_t edge_radius = 1;           // neighbourhood, in grid cells, searched for an edge (a miss counts as one)
  double edge_confidence = 0.3;
  double occluded_confidence = 0.5;

  // Visibility as a probability rather than a bit.
  double visibility_noise = 0.05;  // |N(0, visibility_noise)| away from the exact 0 or 1
  double visibility_flip = 0.02;   // chance that visibility at t+k is reported the wrong way round

  // Outliers: the track is wrong at that endpoint, confidence unchanged.
  double outlier_fraction = 0.01;  // per (query, endpoint)
  double outlier_scale = 0.2;      // displacement in [0.5, 1]·outlier_scale·rho (3D) and ·1 image (2D)

  // Geometry, not noise: how close the ray from camera t+k must come to the
  // point for it to count as visible.
  double visibility_tolerance = 1e-4;  // metres

  uint64_t seed = 0;  // the teacher's own noise realisation

  // Everything off: the teacher reports the geometry exactly.
  static TeacherConfig exact() {
    TeacherConfig c;
    c.point_noise = c.uv_noise = c.normal_noise = 0.0;
    c.confidence_decay = 0.0;
    c.edge_confidence = c.occluded_confidence = 1.0;
    c.visibility_noise = c.visibility_flip = 0.0;
    c.outlier_fraction = 0.0;
    return c;
  }
  bool is_exact() const {
    return point_noise == 0 && uv_noise == 0 && normal_noise == 0 && confidence_decay == 0 && edge_confidence == 1 &&
           occluded_confidence == 1 && visibility_noise == 0 && visibility_flip == 0 && outlier_fraction == 0;
  }
};

// Throws std::runtime_error naming the first field out of range.
inline void validate(const TeacherConfig& c) {
  auto bad = [](const char* name, double v, const char* want) {
    throw std::runtime_error(std::string("TeacherConfig: ") + name + " is " + std::to_string(v) + ", expected " + want);
  };
  if (c.grid_h < 1 || c.grid_h > 4096) bad("grid_h", static_cast<double>(c.grid_h), "1..4096");
  if (c.grid_w < 1 || c.grid_w > 4096) bad("grid_w", static_cast<double>(c.grid_w), "1..4096");
  if (c.edge_radius < 0 || c.edge_radius > 16) bad("edge_radius", static_cast<double>(c.edge_radius), "0..16");
  struct Range {
    const char* name;
    double v, lo, hi;
  };
  const double inf = INFINITY;
  const Range ranges[] = {{"point_noise", c.point_noise, 0, inf},
                          {"uv_noise", c.uv_noise, 0, inf},
                          {"normal_noise", c.normal_noise, 0, inf},
                          {"confidence_decay", c.confidence_decay, 0, inf},
                          {"edge_threshold", c.edge_threshold, 0, inf},
                          {"edge_confidence", c.edge_confidence, 0, 1},
                          {"occluded_confidence", c.occluded_confidence, 0, 1},
                          {"visibility_noise", c.visibility_noise, 0, inf},
                          {"visibility_flip", c.visibility_flip, 0, 1},
                          {"outlier_fraction", c.outlier_fraction, 0, 1},
                          {"outlier_scale", c.outlier_scale, 0, inf},
                          {"visibility_tolerance", c.visibility_tolerance, 0, inf}};
  for (const Range& r : ranges)
    if (!(r.v >= r.lo && r.v <= r.hi) || !std::isfinite(r.v))
      bad(r.name, r.v, r.hi == 1 ? "a number in [0, 1]" : "a finite number >= 0");
  if (c.edge_threshold <= 0) bad("edge_threshold", c.edge_threshold, "a number > 0");
  if (c.visibility_tolerance <= 0) bad("visibility_tolerance", c.visibility_tolerance, "a number > 0");
}

namespace teacher_detail {
// Calls f(name, member) for every serialized field, in one place for both directions.
template <class C, class F>
void for_each_field(C& c, F&& f) {
  f("grid_h", c.grid_h);
  f("grid_w", c.grid_w);
  f("point_noise", c.point_noise);
  f("uv_noise", c.uv_noise);
  f("normal_noise", c.normal_noise);
  f("confidence_decay", c.confidence_decay);
  f("edge_threshold", c.edge_threshold);
  f("edge_radius", c.edge_radius);
  f("edge_confidence", c.edge_confidence);
  f("occluded_confidence", c.occluded_confidence);
  f("visibility_noise", c.visibility_noise);
  f("visibility_flip", c.visibility_flip);
  f("outlier_fraction", c.outlier_fraction);
  f("outlier_scale", c.outlier_scale);
  f("visibility_tolerance", c.visibility_tolerance);
  f("seed", c.seed);
}
}  // namespace teacher_detail

inline void to_json(nlohmann::json& j, const TeacherConfig& c) {
  j = nlohmann::json::object();
  teacher_detail::for_each_field(c, [&](const char* name, const auto& v) { j[name] = v; });
}

inline void from_json(const nlohmann::json& j, TeacherConfig& c) {
  if (!j.is_object())
    throw std::runtime_error("TeacherConfig: expected a JSON object, got " + std::string(j.type_name()));
  TeacherConfig out;
  std::size_t known = 0;
  teacher_detail::for_each_field(out, [&](const char* name, auto& v) {
    auto it = j.find(name);
    if (it == j.end()) return;
    ++known;
    using V = std::remove_reference_t<decltype(v)>;
    bool ok = std::is_floating_point_v<V> ? it->is_number() : it->is_number_integer();
    if (ok && std::is_unsigned_v<V>) ok = it->is_number_unsigned();
    if (!ok)
      throw std::runtime_error(std::string("TeacherConfig: '") + name + "' must be " +
                               (std::is_floating_point_v<V>  ? "a number"
                                : std::is_unsigned_v<V>      ? "a non-negative integer"
                                                             : "an integer") +
                               ", got " + it->dump());
    v = it->template get<V>();
  });
  if (known != j.size()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      const std::string& key = it.key();
      bool found = false;
      teacher_detail::for_each_field(out, [&](const char* name, auto&) { found = found || key == name; });
      if (!found) throw std::runtime_error("TeacherConfig: unknown field '" + key + "'");
    }
  }
  validate(out);
  c = out;
}

}  // namespace geolam
