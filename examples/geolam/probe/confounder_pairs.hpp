#pragma once
// The paired-confounder test: what geometry should buy a latent action,
// measured directly. A clip's hand motion is rendered twice — as generated,
// and with one confounder changed (world/human.hpp's AppearanceChange:
// another table covering, another light drift, added camera shake) — and the
// same interval (t, t+k) of both is encoded. A code that describes the motion
// and not the pixels barely moves:
//
//   ratio_c = mean_i ‖z_i − z_i^c‖ / mean_i ‖z_i − z_σ(i)‖
//
// where z_i is clip i's code, z_i^c the code of the same interval under change
// c, and σ pairs each clip with one of another episode (another motion). A
// ratio of 0 means the change is invisible to the code; 1 means it moves the
// code as far as a different motion does. The ratio does not depend on the
// codes' scale, so encoders of any objective compare.
//
//   geolam::ConfounderPairs pairs = geolam::build_confounder_pairs(probe_set, {.image_size = 96});
//   geolam::ConfounderRatios r = geolam::confounder_ratios(pairs, encoder);
#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/data/dataset.hpp"
#include "geolam/data/endpoints.hpp"
#include "geolam/gfm/frame_source.hpp"
#include "geolam/gfm/images.hpp"
#include "geolam/probe/probe_data.hpp"
#include "geolam/probe/probe_results.hpp"
#include "geolam/teacher/clips.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/render.hpp"

namespace geolam {

struct ConfounderPairsOptions {
  int64_t clips_per_episode = 4;  // intervals per human episode, strides {5, 10, 15, 20}
  std::vector<int64_t> strides = paper_strides();
  int64_t image_size = 0;         // box-filter the renders to S x S (the encoder's GFM size); 0 = the episode's size
  int64_t max_episodes = -1;      // human episodes used; -1 = all
  uint64_t seed = 0;              // the clip choice and the changes' draws
};

// Frames [N, S, S, 3] u8 of every pair: the endpoints as generated, and per
// change the same endpoints under it.
struct ConfounderPairs {
  strata::Tensor<uint8_t> first, second;                                      // I^t, I^{t+k}
  std::array<strata::Tensor<uint8_t>, kNumAppearanceChanges> changed_first, changed_second;
  std::vector<Clip> clips;  // episode = dataset index

  int64_t size() const { return static_cast<int64_t>(clips.size()); }
};

struct ConfounderRatios {
  std::array<double, kNumAppearanceChanges> ratio{};  // per AppearanceChange
  double mean = std::nan("");                         // of the three
};

// Renders the pairs of up to max_episodes human episodes of `dataset` (each
// must carry its generator's seed and config, as geolam_data writes them).
ConfounderPairs build_confounder_pairs(const Dataset& dataset, const ConfounderPairsOptions& o = {});

ConfounderRatios confounder_ratios(const ConfounderPairs& pairs, const CodeEncoder& encoder, int64_t batch = 32);

// Copies the ratios into one unit's results (probe_results.hpp's columns).
void record_confounder_ratios(ProbeResults& r, const ConfounderRatios& c);

// ---------------------------------------------------------------- inline definitions

namespace confounder_detail {

// Renders `state` at size × size and box-filters it to `side` (a divisor of size).
inline void append_frame(std::vector<uint8_t>& out, const SceneState& state, int size, int64_t side) {
  const Frame f = render(state, size, size);
  strata::Tensor<uint8_t> rgb = f.rgb.contiguous().reshape({1, size, size, 3});
  if (side != size) rgb = downsample_frames(rgb, side).contiguous();
  out.insert(out.end(), rgb.data(), rgb.data() + rgb.numel());
}

// Codes [N, tokens·width] of the pairs (first[i], second[i]), row by row.
inline std::vector<std::vector<float>> encode_all(const strata::Tensor<uint8_t>& first,
                                                  const strata::Tensor<uint8_t>& second, const CodeEncoder& encoder,
                                                  int64_t batch) {
  const int64_t n = first.size(0);
  std::vector<std::vector<float>> codes;
  for (int64_t lo = 0; lo < n; lo += batch) {
    const int64_t hi = std::min(n, lo + batch);
    std::vector<int64_t> rows;
    for (int64_t i = lo; i < hi; ++i) rows.push_back(i);
    strata::Tensor<float> z;
    {
      strata::NoGradGuard no_grad;
      z = encoder(probe_detail::frames_at(first, rows), probe_detail::frames_at(second, rows)).contiguous();
    }
    if (z.ndim() < 2 || z.size(0) != hi - lo)
      throw std::runtime_error("confounder_ratios: the encoder must return one code per pair, got " + z.shape().str());
    const int64_t per = z.numel() / (hi - lo);
    for (int64_t i = 0; i < hi - lo; ++i) codes.emplace_back(z.data() + i * per, z.data() + (i + 1) * per);
  }
  return codes;
}

inline double distance(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (std::size_t j = 0; j < a.size(); ++j) {
    const double d = static_cast<double>(a[j]) - b[j];
    s += d * d;
  }
  return std::sqrt(s);
}

}  // namespace confounder_detail

inline ConfounderPairs build_confounder_pairs(const Dataset& dataset, const ConfounderPairsOptions& o) {
  if (o.clips_per_episode < 1) throw std::invalid_argument("build_confounder_pairs: clips_per_episode must be >= 1");
  ConfounderPairs p;
  std::vector<uint8_t> first, second;
  std::array<std::vector<uint8_t>, kNumAppearanceChanges> changed_first, changed_second;
  int64_t used = 0, side = 0;
  for (int64_t i = 0; i < dataset.size(); ++i) {
    if (dataset.manifest().episodes[static_cast<std::size_t>(i)].kind != EpisodeKind::Human) continue;
    if (o.max_episodes >= 0 && used >= o.max_episodes) break;
    const Episode e = dataset.load(i);
    if (!e.seed || e.config.is_null())
      throw std::runtime_error("build_confounder_pairs: " + dataset.path(i) +
                               " has no generator seed and config, so its clip cannot be rendered again");
    const int size = static_cast<int>(e.width());
    const int64_t s = o.image_size > 0 ? o.image_size : size;
    if (side == 0) side = s;
    if (s != side)
      throw std::runtime_error("build_confounder_pairs: " + dataset.path(i) + " is " + std::to_string(size) +
                               " px wide, unlike the episodes before it");
    HumanClipConfig config;
    from_json(e.config, config);
    const HumanClip own = make_human_clip(config, *e.seed);
    std::array<HumanClip, kNumAppearanceChanges> changed;
    for (int c = 0; c < kNumAppearanceChanges; ++c)
      changed[static_cast<std::size_t>(c)] = make_human_clip(
          config, *e.seed, static_cast<AppearanceChange>(c), (o.seed * 1000003u + *e.seed) * kNumAppearanceChanges + c);
    for (const Clip& clip : sample_clips(own.frames(), o.strides, o.clips_per_episode, o.seed, i)) {
      const auto t = static_cast<std::size_t>(clip.t), tk = static_cast<std::size_t>(clip.t + clip.k);
      confounder_detail::append_frame(first, own.states[t], size, side);
      confounder_detail::append_frame(second, own.states[tk], size, side);
      for (std::size_t c = 0; c < changed.size(); ++c) {
        confounder_detail::append_frame(changed_first[c], changed[c].states[t], size, side);
        confounder_detail::append_frame(changed_second[c], changed[c].states[tk], size, side);
      }
      p.clips.push_back(clip);
    }
    ++used;
  }
  if (used < 2)
    throw std::runtime_error("build_confounder_pairs: needs at least 2 human episodes, found " + std::to_string(used));
  const strata::Shape shape{p.size(), side, side, 3};
  p.first = strata::from_vector<uint8_t>(first, shape);
  p.second = strata::from_vector<uint8_t>(second, shape);
  for (std::size_t c = 0; c < changed_first.size(); ++c) {
    p.changed_first[c] = strata::from_vector<uint8_t>(changed_first[c], shape);
    p.changed_second[c] = strata::from_vector<uint8_t>(changed_second[c], shape);
  }
  return p;
}

inline ConfounderRatios confounder_ratios(const ConfounderPairs& pairs, const CodeEncoder& encoder, int64_t batch) {
  const int64_t n = pairs.size();
  if (n < 2) throw std::invalid_argument("confounder_ratios: needs at least 2 pairs");
  if (batch < 1) throw std::invalid_argument("confounder_ratios: batch must be >= 1");
  using confounder_detail::distance;
  const auto own = confounder_detail::encode_all(pairs.first, pairs.second, encoder, batch);
  // σ(i): the clip half the set away, from another episode whenever one
  // episode holds less than half of the clips (clips come grouped by episode).
  double other = 0;
  int64_t counted = 0;
  for (int64_t i = 0; i < n; ++i) {
    int64_t j = (i + n / 2) % n;
    for (int64_t step = 0; step < n && pairs.clips[static_cast<std::size_t>(j)].episode ==
                                           pairs.clips[static_cast<std::size_t>(i)].episode;
         ++step)
      j = (j + 1) % n;
    if (pairs.clips[static_cast<std::size_t>(j)].episode == pairs.clips[static_cast<std::size_t>(i)].episode) continue;
    other += distance(own[static_cast<std::size_t>(i)], own[static_cast<std::size_t>(j)]);
    ++counted;
  }
  if (counted == 0 || other <= 0)
    throw std::runtime_error("confounder_ratios: the codes of different motions do not differ (a constant encoder?)");
  other /= static_cast<double>(counted);
  ConfounderRatios r;
  double sum = 0;
  for (std::size_t c = 0; c < r.ratio.size(); ++c) {
    const auto changed = confounder_detail::encode_all(pairs.changed_first[c], pairs.changed_second[c], encoder, batch);
    double moved = 0;
    for (int64_t i = 0; i < n; ++i) moved += distance(own[static_cast<std::size_t>(i)], changed[static_cast<std::size_t>(i)]);
    r.ratio[c] = moved / static_cast<double>(n) / other;
    sum += r.ratio[c];
  }
  r.mean = sum / static_cast<double>(r.ratio.size());
  return r;
}

inline void record_confounder_ratios(ProbeResults& r, const ConfounderRatios& c) {
  r.confounder_table = c.ratio[static_cast<std::size_t>(AppearanceChange::TableCovering)];
  r.confounder_light = c.ratio[static_cast<std::size_t>(AppearanceChange::LightDrift)];
  r.confounder_shake = c.ratio[static_cast<std::size_t>(AppearanceChange::CameraShake)];
  r.confounder_mean = c.mean;
}

}  // namespace geolam
