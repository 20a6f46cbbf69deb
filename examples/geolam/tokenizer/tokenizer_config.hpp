#pragma once
// The geometry-motion tokenizer's settings: every number the paper's
// equations leave open (Method, "4D Geometric Teacher"), with the reason for
// its default. Units: image motion in normalized image coordinates (a
// fraction of the image width for u, of the height for v); 3D displacement in
// units of the scene scale (median depth of the clip's reliable points, so a
// motion target does not depend on how far the camera stood).
//
// Serialized as a JSON object with these field names ("regions": [rows,
// cols], "reliability": "product" | "min"); missing fields keep their
// defaults, unknown fields and out-of-range values are errors.
#include <cmath>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "geolam/world/config_json.hpp"

namespace geolam {

// How a query's reliability ω comes from visibility v and confidence c at the two endpoints.
enum class ReliabilityRule {
  // ω = v_t · c_t · v_{t+k} · c_{t+k}: the chance that the point is seen and
  // correctly tracked at both ends, were the four independent. Any zero
  // factor makes ω zero, and an uncertain pair is penalized more than by min.
  product,
  // ω = min(v_t, c_t, v_{t+k}, c_{t+k}): the weakest link only.
  min,
};

struct TokenizerConfig {
  // Region grid over the image of frame t ("coarse spatial regions"). 4x4
  // leaves 64 queries of a 32x32 query grid per region, enough for a stable
  // weighted mean under teacher noise, and a region is ~1/4 of the image
  // across: about the size of a hand or a manipulated object in a tabletop
  // view, so "which part of the scene moved" survives while M* stays a small
  // target (16 tokens x 7) for the lightweight projector h_geo.
  int64_t regions_h = 4, regions_w = 4;

  // δ3d = tanh(Δp / (alpha · scale)): a displacement of alpha scene scales
  // maps to tanh(1) = 0.76. 0.1 = 10 cm at 1 m, the size of a tabletop
  // manipulation over a clip; small motions stay in tanh's linear range.
  double alpha = 0.1;
  // δ2d = tanh(r / beta), δm = tanh(|r| / beta): 0.1 = a tenth of the image.
  double beta = 0.1;
  // g(x) = epsilon + (1 - epsilon)·(1 - exp(-x / gamma)), x = |r|: bounded in
  // [epsilon, 1), increasing. gamma = 0.01 (2.5 px at 256 px) is where motion
  // becomes "observable" (g reaches 63 % of its range; 95 % at 3·gamma),
  // above a good teacher's track noise.
  double gamma = 0.01;
  // The floor of g: a reliable static query keeps a small weight, so a static
  // region is reported as valid with a zero token (the scene was seen and did
  // not move) rather than as missing. With epsilon = 0 it is invalid instead.
  // 0.05: a region that is 10 % moving keeps ~70 % of the moving value.
  double epsilon = 0.05;
  ReliabilityRule reliability = ReliabilityRule::product;
  // Lower bound of the scene scale (metres): a broken teacher that puts the
  // reliable points at depth ~0 must not blow δ3d's denominator up.
  double min_scale = 1e-3;

  int64_t regions() const { return regions_h * regions_w; }
};

inline const char* to_string(ReliabilityRule r) { return r == ReliabilityRule::product ? "product" : "min"; }

inline ReliabilityRule reliability_rule_from_string(const std::string& s) {
  if (s == "product") return ReliabilityRule::product;
  if (s == "min") return ReliabilityRule::min;
  throw std::invalid_argument("TokenizerConfig: reliability must be \"product\" or \"min\", got \"" + s + "\"");
}

// Throws std::invalid_argument naming the first field out of range.
inline void validate(const TokenizerConfig& c) {
  auto bad = [](const char* name, double v, const char* want) {
    throw std::invalid_argument(std::string("TokenizerConfig: ") + name + " is " + std::to_string(v) + ", expected " +
                                want);
  };
  if (c.regions_h < 1 || c.regions_h > 256) bad("regions_h", static_cast<double>(c.regions_h), "1..256");
  if (c.regions_w < 1 || c.regions_w > 256) bad("regions_w", static_cast<double>(c.regions_w), "1..256");
  auto positive = [&](const char* name, double v) {
    if (!(v > 0) || !std::isfinite(v)) bad(name, v, "a finite number > 0");
  };
  positive("alpha", c.alpha);
  positive("beta", c.beta);
  positive("gamma", c.gamma);
  positive("min_scale", c.min_scale);
  if (!(c.epsilon >= 0 && c.epsilon < 1)) bad("epsilon", c.epsilon, "a number in [0, 1)");
}

inline void to_json(nlohmann::json& j, const TokenizerConfig& c) {
  j = nlohmann::json{{"regions", {c.regions_h, c.regions_w}},
                     {"alpha", c.alpha},
                     {"beta", c.beta},
                     {"gamma", c.gamma},
                     {"epsilon", c.epsilon},
                     {"reliability", to_string(c.reliability)},
                     {"min_scale", c.min_scale}};
}

inline void from_json(const nlohmann::json& j, TokenizerConfig& c) {
  const char* what = "TokenizerConfig";
  TokenizerConfig out;
  config_json::check_keys(j, nlohmann::json(out), what);
  if (auto it = j.find("regions"); it != j.end()) {
    if (!it->is_array() || it->size() != 2 || !(*it)[0].is_number_integer() || !(*it)[1].is_number_integer())
      throw std::invalid_argument("TokenizerConfig: 'regions' must be [rows, cols] (two integers), got " + it->dump());
    out.regions_h = (*it)[0].get<int64_t>();
    out.regions_w = (*it)[1].get<int64_t>();
  }
  config_json::read(j, "alpha", out.alpha, what);
  config_json::read(j, "beta", out.beta, what);
  config_json::read(j, "gamma", out.gamma, what);
  config_json::read(j, "epsilon", out.epsilon, what);
  config_json::read(j, "min_scale", out.min_scale, what);
  if (auto it = j.find("reliability"); it != j.end()) {
    if (!it->is_string())
      throw std::invalid_argument("TokenizerConfig: 'reliability' must be a string, got " + it->dump());
    out.reliability = reliability_rule_from_string(it->get<std::string>());
  }
  validate(out);
  c = out;
}

}  // namespace geolam
