#pragma once
// The geometry-motion tokenizer: teacher outputs of a batch of clips ->
// the regional motion tokens M* of eq. (geometry_tokens),
//
//   m*_j = Σ_{i∈R_j} a_i φ_i / Σ_{i∈R_j} a_i,   a_i = ω_i·g(|r_i|),
//
// with the per-query cues of motion_cues.hpp and the sparse region operator
// of region_pooling.hpp (both sums for the whole batch in one sparse_mm).
// A region whose weights sum to zero (no reliable query in it) gets the zero
// token and valid = 0, never a NaN; with epsilon > 0 that happens only where
// no query is reliable, so a seen static region is valid with a zero token.
//
//   geolam::GeometryTokens m = geolam::tokenize(teacher, geolam::TokenizerConfig{});
//   // m.tokens [B, R, 7] (δ3d xyz, δ2d uv, δn, δm), m.valid [B, R]
//
// Tokens are training targets (sg(M*) in L_geo): nothing here is recorded by autograd.
#include <cstdint>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/teacher/teacher_file.hpp"
#include "geolam/teacher/teacher_outputs.hpp"
#include "geolam/tokenizer/motion_cues.hpp"
#include "geolam/tokenizer/region_pooling.hpp"
#include "geolam/tokenizer/tokenizer_config.hpp"

namespace geolam {

struct GeometryTokens {
  TokenizerConfig config;             // what made them (regions_h x regions_w = R)
  int64_t grid_h = 0, grid_w = 0;     // the teacher's query grid
  strata::Tensor<float> tokens;       // [B, R, 7] channels kTokenChannelNames; 0 where !valid
  strata::Tensor<uint8_t> valid;      // [B, R] 1 = the region holds a query with reliability > 0
  strata::Tensor<int64_t> t, k, episode;  // [B] as in the teacher outputs
  // Per clip (ClipSummary):
  strata::Tensor<float> mean_reliability;  // [B] mean ω over the clip's queries
  strata::Tensor<float> scale;             // [B] scene scale s, metres
  strata::Tensor<float> median_motion;     // [B, 2] median image displacement (the camera-motion estimate)

  int64_t clips() const { return tokens.defined() ? tokens.shape()[0] : 0; }
  int64_t regions() const { return tokens.defined() ? tokens.shape()[1] : 0; }
  // Fraction of (clip, region) pairs that are valid; 0 for no clips.
  double valid_fraction() const {
    if (!valid.defined() || valid.numel() == 0) return 0.0;
    int64_t n = 0;
    const uint8_t* v = valid.contiguous().data();
    for (int64_t i = 0; i < valid.numel(); ++i) n += v[i];
    return static_cast<double>(n) / static_cast<double>(valid.numel());
  }
};

// teacher: B clips, Q queries -> tokens [B, R, 7], valid [B, R] and the per-clip stats.
// Throws std::runtime_error / std::invalid_argument for invalid teacher
// outputs (validate() of teacher_file.hpp: shapes, NaN/Inf, ranges) or config.
inline GeometryTokens tokenize(const TeacherOutputs& teacher, const TokenizerConfig& cfg) {
  validate(teacher, "tokenize");
  validate(cfg);
  if (cfg.regions_h > teacher.grid_h || cfg.regions_w > teacher.grid_w)
    throw std::invalid_argument(strata::str("tokenize: a ", cfg.regions_h, "x", cfg.regions_w,
                                                    " region grid is finer than the ", teacher.grid_h, "x",
                                                    teacher.grid_w, " query grid; some regions would hold no query"));
  strata::NoGradGuard no_grad;
  const int64_t B = teacher.clips(), Q = teacher.queries(), R = cfg.regions();
  auto pooling = region_pooling(teacher.query_uv, cfg.regions_h, cfg.regions_w);

  const strata::Tensor<float> points = teacher.points.contiguous(), normals = teacher.normals.contiguous(),
                              uv = teacher.uv.contiguous(), vis = teacher.visibility.contiguous(),
                              conf = teacher.confidence.contiguous();
  strata::Tensor<double> x{strata::Shape{B, Q, kPoolColumns}};
  std::vector<ClipSummary> summary(static_cast<std::size_t>(B));
  // One clip per chunk: clips are independent, so any thread count gives the same bits.
  strata::parallel_for(B, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t b = lo; b < hi; ++b) {
      ClipInput in{Q,
                   points.data() + b * Q * 6,
                   normals.data() + b * Q * 6,
                   uv.data() + b * Q * 4,
                   vis.data() + b * Q * 2,
                   conf.data() + b * Q * 2};
      summary[static_cast<std::size_t>(b)] = clip_cues(in, cfg, x.data() + b * Q * kPoolColumns);
    }
  });
  const strata::Tensor<double> sums = pooling->sum(x);  // [B, R, 8]: Σ a·φ, Σ a

  GeometryTokens out;
  out.config = cfg;
  out.grid_h = teacher.grid_h;
  out.grid_w = teacher.grid_w;
  out.tokens = strata::zeros<float>({B, R, kTokenChannels});
  out.valid = strata::zeros<uint8_t>({B, R});
  const double* s = sums.data();
  float* tok = out.tokens.data();
  uint8_t* val = out.valid.data();
  for (int64_t i = 0; i < B * R; ++i) {
    const double* row = s + i * kPoolColumns;
    const double wsum = row[kTokenChannels];
    if (!(wsum > 0)) continue;  // zero token, invalid
    val[i] = 1;
    for (int64_t c = 0; c < kTokenChannels; ++c) tok[i * kTokenChannels + c] = static_cast<float>(row[c] / wsum);
  }
  out.t = teacher.t.contiguous().clone();
  out.k = teacher.k.contiguous().clone();
  out.episode = teacher.episode.contiguous().clone();
  out.mean_reliability = strata::Tensor<float>(strata::Shape{B});
  out.scale = strata::Tensor<float>(strata::Shape{B});
  out.median_motion = strata::Tensor<float>(strata::Shape{B, 2});
  for (int64_t b = 0; b < B; ++b) {
    const ClipSummary& c = summary[static_cast<std::size_t>(b)];
    out.mean_reliability.data()[b] = static_cast<float>(c.mean_reliability);
    out.scale.data()[b] = static_cast<float>(c.scale);
    out.median_motion.data()[2 * b] = static_cast<float>(c.median_motion[0]);
    out.median_motion.data()[2 * b + 1] = static_cast<float>(c.median_motion[1]);
  }
  return out;
}

}  // namespace geolam
