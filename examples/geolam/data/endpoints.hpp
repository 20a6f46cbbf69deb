#pragma once
// Endpoint pairs (t, t + k) of a clip, as the latent-action model trains on
// them: the paper samples the temporal stride k from {5, 10, 15, 20}.
//
//   auto pairs = geolam::sample_endpoint_pairs(episode_frames, geolam::paper_strides(), 256, seed);
//   for (auto [t, k] : pairs) use(frames[t], frames[t + k]);
//
// A pair is valid when t >= 0 and t + k < num_frames. The sampler draws
// uniformly, with replacement, over the set of valid (t, k): every valid pair is
// equally likely, so a long stride, which fits fewer start frames, is drawn a
// little less often than a short one; strides that do not fit at all are left
// out. Works for any clip (synthetic or video); the numbers depend only on
// (num_frames, strides, seed), and the i-th pair does not depend on count.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <strata/core/error.hpp>
#include <strata/core/generator.hpp>

namespace geolam {

struct EndpointPair {
  int64_t t = 0;  // first endpoint (frame index)
  int64_t k = 0;  // stride: the second endpoint is frame t + k
  bool operator==(const EndpointPair&) const = default;
};

inline const std::vector<int64_t>& paper_strides() {
  static const std::vector<int64_t> strides{5, 10, 15, 20};
  return strides;
}

namespace detail {
inline void check_strides(const std::vector<int64_t>& strides) {
  strata::check<strata::ValueError>(!strides.empty(), "endpoint pairs: the stride set is empty");
  for (std::size_t i = 0; i < strides.size(); ++i) {
    strata::check<strata::ValueError>(strides[i] > 0, "endpoint pairs: strides must be positive, got ", strides[i]);
    for (std::size_t j = 0; j < i; ++j)
      strata::check<strata::ValueError>(strides[i] != strides[j], "endpoint pairs: stride ", strides[i],
                                        " is listed twice (it would be drawn twice as often)");
  }
}
}  // namespace detail

// How many valid (t, k) a clip of num_frames frames has: sum over k of max(0, num_frames - k).
inline int64_t count_endpoint_pairs(int64_t num_frames, const std::vector<int64_t>& strides = paper_strides()) {
  detail::check_strides(strides);
  strata::check<strata::ValueError>(num_frames >= 0, "endpoint pairs: num_frames must be >= 0, got ", num_frames);
  int64_t n = 0;
  for (int64_t k : strides) n += std::max<int64_t>(0, num_frames - k);
  return n;
}

namespace detail {
// index in [0, count_endpoint_pairs(num_frames, strides)).
inline EndpointPair pair_at(int64_t num_frames, const std::vector<int64_t>& strides, int64_t index) {
  for (int64_t k : strides) {
    const int64_t starts = std::max<int64_t>(0, num_frames - k);
    if (index < starts) return {index, k};
    index -= starts;
  }
  throw strata::Error("endpoint pairs: internal error: index past the last stride");  // unreachable
}
}  // namespace detail

// The index-th valid pair, enumerated stride by stride (in the order given), then by t.
inline EndpointPair endpoint_pair_at(int64_t num_frames, const std::vector<int64_t>& strides, int64_t index) {
  const int64_t total = count_endpoint_pairs(num_frames, strides);
  strata::check<strata::ValueError>(index >= 0 && index < total, "endpoint pairs: index ", index,
                                    " is out of range for ", total, " valid pairs");
  return detail::pair_at(num_frames, strides, index);
}

// count pairs drawn uniformly over the valid (t, k) of a clip of num_frames.
// Throws when not even the smallest stride fits.
inline std::vector<EndpointPair> sample_endpoint_pairs(int64_t num_frames,
                                                       const std::vector<int64_t>& strides = paper_strides(),
                                                       int64_t count = 1, uint64_t seed = 0) {
  strata::check<strata::ValueError>(count >= 0, "sample_endpoint_pairs: count must be >= 0, got ", count);
  const int64_t total = count_endpoint_pairs(num_frames, strides);
  if (total == 0) {
    const int64_t smallest = *std::min_element(strides.begin(), strides.end());
    throw strata::ValueError(strata::str("sample_endpoint_pairs: too short: ", num_frames,
                                                 " frames, need at least ", smallest + 1, " for stride ", smallest));
  }
  // Pair i is a function of counter i alone (counter-based Philox), so any
  // prefix of a longer draw equals the shorter draw.
  const strata::Generator gen(seed);
  std::vector<EndpointPair> pairs;
  pairs.reserve(static_cast<std::size_t>(count));
  for (int64_t i = 0; i < count; ++i) {
    const double u = gen.uniform_at(0, static_cast<uint64_t>(i));  // [0, 1)
    const auto index = std::min(total - 1, static_cast<int64_t>(u * static_cast<double>(total)));
    pairs.push_back(detail::pair_at(num_frames, strides, index));
  }
  return pairs;
}

}  // namespace geolam
