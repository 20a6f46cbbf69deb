#pragma once
// The latent-action model's training clips: endpoint pairs (I^t, I^{t+k}) of
// the action-free episodes of a dataset folder — human clips and imported
// videos, never robot demonstrations (the paper pretrains "exclusively from
// action-free human RGB videos"; robot data is for the probes) — with the
// geometry-motion tokens M* of a token folder when one is given.
//
//   geolam::LamClipSource data({.data = "data/train", .tokens = "data/train/tokens", .image_size = 64});
//   geolam::LamBatch<float> b = data.batch(data.train(), {0, 1, 2, 3});
//
// Which clips:
//   with tokens     exactly the (t, k, episode) rows of the token files, so M*
//                   describes the clip the model sees; rows of robot episodes
//                   are dropped (the teacher also describes robot episodes, for
//                   the probes), and the token files' strides are kept as they are.
//   without tokens  every valid pair (t, t + k), k in `strides`, of every
//                   eligible episode; the trainer's loader shuffles them, which
//                   draws pairs uniformly over the valid (t, k) as
//                   data/endpoints.hpp does. The batches carry no M*, and the
//                   geometry loss is off (a dataset of real videos).
// Held-out split by episode, so a held-out clip shares no frame with a
// training clip: the episodes whose hash of (split_seed, index) is smallest,
// a fixed fraction of them. The split depends on split_seed, not on the
// training seed, so runs with different seeds are evaluated on the same clips.
//
// Frames are kept in memory as u8 at the model's image size (box-filtered
// down when the dataset is larger): a few MB for the demo, ~80 MB for 200
// human clips of 32 frames at 64x64.
//
// The teacher targets are standardized per channel before L_geo sees them
// (token_standardizer, standardize_tokens): the tokenizer's cues have very
// different ranges (on the demo's clips δ3d and δ2d have a spread of 0.15–0.18,
// δn 0.0026, δm 0.17 about a mean of 0.19), so a raw MSE is dominated by a few
// channels, ignores δn, and its scale depends on the tokenizer's bounds. With
// training-split statistics (as LARYBench standardizes its regression targets)
// every channel counts alike and the mean predictor scores L_geo ≈ 1.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "../data/dataset.hpp"
#include "../data/standardizer.hpp"
#include "../data/endpoints.hpp"
#include "../gfm/frame_source.hpp"
#include "../gfm/images.hpp"
#include "../tokenizer/token_file.hpp"
#include "../world/frame_size.hpp"
#include "lam_batch.hpp"

namespace geolam {

struct LamDataOptions {
  std::string data;    // dataset folder (manifest.json + episode files)
  std::string tokens;  // token folder (or one token file) from geolam_tokenizer; empty: no geometry
  int64_t image_size = kFrameSize;  // S of the GFM the clips are for
  std::vector<int64_t> strides = paper_strides();  // used without tokens
  double holdout_fraction = 0.2;  // share of the eligible episodes held out
  uint64_t split_seed = 0;
};

struct LamClip {
  int64_t episode = 0;  // index in the dataset (the manifest's order)
  int64_t t = 0, k = 1;
  int64_t row = -1;     // row of the token table (LamClipSource::tokens), -1 without tokens
};

struct LamDataSummary {
  int64_t human_episodes = 0, video_episodes = 0, robot_episodes = 0;  // in the dataset
  int64_t train_episodes = 0, held_out_episodes = 0;
  int64_t token_files = 0, token_rows = 0, token_rows_robot = 0;  // rows read / dropped as robot
  double valid_fraction = 0;  // of the kept token regions
};

namespace lam_data_detail {

// A uniform draw per (seed, episode), independent of the other episodes.
inline double split_key(uint64_t seed, int64_t episode) {
  return strata::Generator(seed).uniform_at(0, static_cast<uint64_t>(episode));
}

// A complete token folder's files, as its tokens.json lists them, or the one
// file given.
inline std::vector<std::string> token_paths(const std::string& where) {
  namespace fs = std::filesystem;
  if (fs::is_regular_file(where)) return {where};
  if (!fs::is_directory(where))
    throw std::runtime_error("tokens: '" + where + "' is neither a token file nor a folder of token files");
  std::vector<std::string> out = token_folder_files(where);
  if (out.empty()) throw std::runtime_error("tokens: folder '" + where + "' lists no token files");
  return out;
}

}  // namespace lam_data_detail

class LamClipSource {
 public:
  explicit LamClipSource(const LamDataOptions& o) : opt_(o) {
    if (o.data.empty()) throw std::runtime_error("LamClipSource: no dataset folder given");
    if (!std::filesystem::is_directory(o.data))
      throw std::runtime_error("dataset: '" + o.data + "' is not a folder (expected a dataset made by geolam_data)");
    if (o.image_size < 1) throw std::invalid_argument("LamClipSource: image_size must be positive");
    if (!(o.holdout_fraction >= 0 && o.holdout_fraction < 1))
      throw std::invalid_argument("LamClipSource: holdout_fraction must be in [0, 1), got " +
                                  std::to_string(o.holdout_fraction));
    count_endpoint_pairs(0, o.strides);  // checks the strides
    Dataset data(o.data);                // throws EpisodeError for a missing or malformed manifest
    load_episodes(data);
    split_episodes();
    if (o.tokens.empty())
      enumerate_pairs();
    else
      read_tokens(data);
    if (train_.empty())
      throw std::runtime_error("dataset '" + o.data + "': no training clips (" + std::to_string(eligible_.size()) +
                               " human/video episodes" + (o.tokens.empty() ? "" : ", tokens from '" + o.tokens + "'") +
                               ")");
  }

  bool has_geometry() const { return !opt_.tokens.empty(); }
  int64_t regions() const { return has_geometry() ? tokens_.size(1) : 0; }
  const std::vector<LamClip>& train() const { return train_; }
  const std::vector<LamClip>& held_out() const { return held_out_; }
  const LamDataSummary& summary() const { return summary_; }
  const LamDataOptions& options() const { return opt_; }
  bool is_held_out(int64_t episode) const {
    return std::binary_search(held_episodes_.begin(), held_episodes_.end(), episode);
  }

  // Per-channel mean and spread of M* over the valid regions of the training
  // clips (held-out clips never enter): the statistics standardize_tokens
  // applies to every batch, training and held-out alike. [channels] each.
  Standardizer<float> token_standardizer() const {
    if (!has_geometry()) throw std::logic_error("LamClipSource::token_standardizer: the data has no tokens");
    const int64_t r = tokens_.size(1), ch = tokens_.size(2), n = static_cast<int64_t>(train_.size());
    strata::Tensor<float> x({n * r, ch}), mask({n * r});
    for (int64_t i = 0; i < n; ++i) {
      const int64_t row = train_[static_cast<std::size_t>(i)].row;
      std::copy(tokens_.data() + row * r * ch, tokens_.data() + (row + 1) * r * ch, x.data() + i * r * ch);
      std::copy(valid_.data() + row * r, valid_.data() + (row + 1) * r, mask.data() + i * r);
    }
    return Standardizer<float>::fit(x, 1, mask);  // throws when no training region is valid
  }

  // clips[idx[i]] for each i -> a batch: images [B,3,S,S] in [0,1], and with tokens M* [B,R,7] (as in the
  // token files; the trainer standardizes them, standardize_tokens), valid [B,R].
  LamBatch<float> batch(const std::vector<LamClip>& clips, const std::vector<int64_t>& idx) const {
    std::vector<LamClip> picked;
    picked.reserve(idx.size());
    for (int64_t i : idx) {
      if (i < 0 || i >= static_cast<int64_t>(clips.size()))
        throw std::out_of_range("LamClipSource::batch: clip " + std::to_string(i) + " of " +
                                std::to_string(clips.size()));
      picked.push_back(clips[static_cast<std::size_t>(i)]);
    }
    return batch(picked);
  }
  LamBatch<float> batch(const std::vector<LamClip>& clips) const {
    const auto b = static_cast<int64_t>(clips.size());
    const int64_t s = opt_.image_size, frame = s * s * 3;
    strata::Tensor<uint8_t> a({b, s, s, 3}), z({b, s, s, 3});
    for (int64_t n = 0; n < b; ++n) {
      const LamClip& c = clips[static_cast<std::size_t>(n)];
      const uint8_t* f = frames_.at(static_cast<std::size_t>(c.episode)).data();
      std::copy(f + c.t * frame, f + (c.t + 1) * frame, a.data() + n * frame);
      std::copy(f + (c.t + c.k) * frame, f + (c.t + c.k + 1) * frame, z.data() + n * frame);
    }
    LamBatch<float> out;
    out.image_t = to_images(a);
    out.image_tk = to_images(z);
    if (!has_geometry()) {
      out.tokens = strata::Tensor<float>(strata::Shape{0});
      out.valid = strata::Tensor<float>(strata::Shape{0});
      return out;
    }
    const int64_t r = tokens_.size(1), ch = tokens_.size(2);
    out.tokens = strata::Tensor<float>({b, r, ch});
    out.valid = strata::Tensor<float>({b, r});
    for (int64_t n = 0; n < b; ++n) {
      const int64_t row = clips[static_cast<std::size_t>(n)].row;
      std::copy(tokens_.data() + row * r * ch, tokens_.data() + (row + 1) * r * ch, out.tokens.data() + n * r * ch);
      std::copy(valid_.data() + row * r, valid_.data() + (row + 1) * r, out.valid.data() + n * r);
    }
    return out;
  }

 private:
  void load_episodes(const Dataset& data) {
    frames_.resize(static_cast<std::size_t>(data.size()));
    num_frames_.assign(static_cast<std::size_t>(data.size()), 0);
    for (int64_t e = 0; e < data.size(); ++e) {
      const ManifestEntry& m = data.manifest().episodes[static_cast<std::size_t>(e)];
      if (m.kind == EpisodeKind::Robot) {
        ++summary_.robot_episodes;
        continue;
      }
      ++(m.kind == EpisodeKind::Human ? summary_.human_episodes : summary_.video_episodes);
      Episode ep = data.load(e);  // validates the file against its manifest entry
      try {
        frames_[static_cast<std::size_t>(e)] = downsample_frames(ep.frames, opt_.image_size).contiguous();
      } catch (const std::exception& err) {
        throw std::runtime_error("dataset '" + opt_.data + "': '" + m.file + "': " + err.what());
      }
      num_frames_[static_cast<std::size_t>(e)] = ep.num_frames();
      eligible_.push_back(e);
    }
    if (eligible_.empty())
      throw std::runtime_error("dataset '" + opt_.data + "' has no human or video episodes (" +
                               std::to_string(summary_.robot_episodes) +
                               " robot demonstrations, which the latent-action model does not train on)");
  }

  void split_episodes() {
    std::vector<std::pair<double, int64_t>> keyed;
    for (int64_t e : eligible_) keyed.emplace_back(lam_data_detail::split_key(opt_.split_seed, e), e);
    std::sort(keyed.begin(), keyed.end());
    const auto n = static_cast<int64_t>(keyed.size());
    int64_t held = static_cast<int64_t>(std::llround(opt_.holdout_fraction * static_cast<double>(n)));
    if (opt_.holdout_fraction > 0 && n >= 2) held = std::max<int64_t>(held, 1);
    held = std::min(held, n - 1);  // keep at least one training episode
    for (int64_t i = 0; i < held; ++i) held_episodes_.push_back(keyed[static_cast<std::size_t>(i)].second);
    std::sort(held_episodes_.begin(), held_episodes_.end());
    summary_.held_out_episodes = held;
    summary_.train_episodes = n - held;
  }

  void add(const LamClip& c) { (is_held_out(c.episode) ? held_out_ : train_).push_back(c); }

  void enumerate_pairs() {
    for (int64_t e : eligible_) {
      const int64_t frames = num_frames_[static_cast<std::size_t>(e)];
      const int64_t n = count_endpoint_pairs(frames, opt_.strides);
      for (int64_t i = 0; i < n; ++i) {
        const EndpointPair p = endpoint_pair_at(frames, opt_.strides, i);
        add({e, p.t, p.k, -1});
      }
    }
  }

  void read_tokens(const Dataset& data) {
    std::vector<strata::Tensor<float>> tok;
    std::vector<strata::Tensor<uint8_t>> val;
    int64_t rows = 0, r = -1, kept_valid = 0, kept_regions = 0;
    for (const std::string& path : lam_data_detail::token_paths(opt_.tokens)) {
      const GeometryTokens g = load_tokens(path).tokens;  // validates every tensor
      if (r >= 0 && g.regions() != r)
        throw std::runtime_error("tokens: '" + path + "' has " + std::to_string(g.regions()) +
                                 " regions, the files before it " + std::to_string(r));
      r = g.regions();
      ++summary_.token_files;
      const strata::Tensor<int64_t> ts = g.t.contiguous(), ks = g.k.contiguous(), es = g.episode.contiguous();
      const strata::Tensor<float> gt = g.tokens.contiguous();
      const strata::Tensor<uint8_t> gv = g.valid.contiguous();
      for (int64_t b = 0; b < g.clips(); ++b) {
        ++summary_.token_rows;
        const int64_t e = es.data()[b], t = ts.data()[b], k = ks.data()[b];
        auto where = [&] { return "tokens: '" + path + "' clip " + std::to_string(b) + ": "; };
        if (e >= data.size())
          throw std::runtime_error(where() + "episode " + std::to_string(e) + ", but dataset '" + opt_.data +
                                   "' has " + std::to_string(data.size()) +
                                   " episodes (tokens made from another dataset?)");
        const ManifestEntry& m = data.manifest().episodes[static_cast<std::size_t>(e)];
        if (m.kind == EpisodeKind::Robot) {
          ++summary_.token_rows_robot;
          continue;
        }
        if (t + k >= m.frames)
          throw std::runtime_error(where() + "frames " + std::to_string(t) + " and " + std::to_string(t + k) +
                                   " of episode " + std::to_string(e) + " ('" + m.file + "'), which has " +
                                   std::to_string(m.frames) + " frames (tokens made from another dataset?)");
        tok.push_back(gt.slice(0, b, b + 1));
        val.push_back(gv.slice(0, b, b + 1));
        for (int64_t i = 0; i < r; ++i) kept_valid += gv.data()[b * r + i];
        kept_regions += r;
        add({e, t, k, rows++});
      }
    }
    if (rows == 0)
      throw std::runtime_error("tokens: '" + opt_.tokens + "' describes no clip of a human episode of '" + opt_.data +
                               "' (" + std::to_string(summary_.token_rows_robot) + " robot clips)");
    tokens_ = strata::Tensor<float>({rows, r, kTokenChannels});
    valid_ = strata::Tensor<float>({rows, r});
    for (int64_t i = 0; i < rows; ++i) {
      const strata::Tensor<float> a = tok[static_cast<std::size_t>(i)].contiguous();
      std::copy(a.data(), a.data() + r * kTokenChannels, tokens_.data() + i * r * kTokenChannels);
      const strata::Tensor<uint8_t> v = val[static_cast<std::size_t>(i)].contiguous();
      for (int64_t j = 0; j < r; ++j) valid_.data()[i * r + j] = static_cast<float>(v.data()[j]);
    }
    summary_.valid_fraction = kept_regions > 0 ? static_cast<double>(kept_valid) / static_cast<double>(kept_regions) : 0;
  }

  LamDataOptions opt_;
  std::vector<strata::Tensor<uint8_t>> frames_;  // [T, S, S, 3] per episode; empty for robot episodes
  std::vector<int64_t> num_frames_;
  std::vector<int64_t> eligible_, held_episodes_;  // sorted
  std::vector<LamClip> train_, held_out_;
  strata::Tensor<float> tokens_, valid_;  // [rows, R, 7], [rows, R]
  LamDataSummary summary_;
};

// M* -> (M* − mean) / std per channel (LamClipSource::token_standardizer's
// statistics); invalid regions stay 0, as in the token files (L_geo skips them).
// A batch without tokens is left as it is.
inline void standardize_tokens(LamBatch<float>& b, const Standardizer<float>& s) {
  if (!b.has_geometry()) return;
  b.tokens = strata::mul(s.transform(b.tokens), b.valid.unsqueeze(2)).contiguous();  // [B, R, ch] · [B, R, 1]
}

}  // namespace geolam
