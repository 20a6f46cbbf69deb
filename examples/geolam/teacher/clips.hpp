#pragma once
// A clip is a pair of endpoints (t, t+k) of one episode: what the latent-action
// model sees and what the teacher describes. sample_clips picks distinct
// clips of an episode for a teacher file (the valid pairs are enumerated by
// data/endpoints.hpp, the trainer's own pair sampler), seeded per
// (seed, episode) so that the choice does not depend on which other episodes
// are processed or in which order.
#include <algorithm>
#include <cstdint>
#include <numeric>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/core/generator.hpp>

#include "geolam/data/endpoints.hpp"

namespace geolam {

struct Clip {
  int64_t t = 0;        // source frame
  int64_t k = 1;        // stride: the second endpoint is frame t + k
  int64_t episode = 0;  // index of the episode in its dataset
};

// Up to `count` distinct clips (t, k), k from `strides`, t + k < frames, drawn
// uniformly without replacement over the valid pairs; all of them when there
// are fewer (none when no stride fits). Sorted by (t, k).
inline std::vector<Clip> sample_clips(int64_t frames, const std::vector<int64_t>& strides, int64_t count,
                                      uint64_t seed, int64_t episode) {
  if (count < 0) throw std::runtime_error("sample_clips: count must be >= 0, got " + std::to_string(count));
  const int64_t total = count_endpoint_pairs(frames, strides);
  std::vector<int64_t> index(static_cast<std::size_t>(total));
  std::iota(index.begin(), index.end(), int64_t{0});
  if (total > count) {
    // Partial Fisher-Yates: the first `count` entries become a uniform sample.
    const strata::Generator gen(seed ^ (0x9E3779B97F4A7C15ull * static_cast<uint64_t>(episode + 1)));
    for (int64_t i = 0; i < count; ++i) {
      const int64_t n = total - i;
      const auto u = gen.uniform_at(0, static_cast<uint64_t>(i));
      const int64_t j = i + std::min<int64_t>(n - 1, static_cast<int64_t>(u * static_cast<double>(n)));
      std::swap(index[static_cast<std::size_t>(i)], index[static_cast<std::size_t>(j)]);
    }
    index.resize(static_cast<std::size_t>(count));
  }
  std::vector<Clip> clips;
  clips.reserve(index.size());
  for (int64_t i : index) {
    const EndpointPair p = endpoint_pair_at(frames, strides, i);
    clips.push_back({p.t, p.k, episode});
  }
  std::sort(clips.begin(), clips.end(),
            [](const Clip& a, const Clip& b) { return a.t != b.t ? a.t < b.t : a.k < b.k; });
  return clips;
}

}  // namespace geolam
