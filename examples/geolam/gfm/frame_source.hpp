#pragma once
// Where pretraining frames come from.
//
// WorldFrames renders them on the fly: sample i is a tabletop scene, a frame
// of a human clip or a frame of a robot demonstration, drawn from
// Generator(sample_seed(seed, i)) alone, so a batch is a pure function of
// (seed, indices) whatever the thread count, and a resumed run sees the
// batches it would have seen.
//
// DatasetFrames reads a dataset folder (data/dataset.hpp). Its RGB comes from
// the files; the geometry targets come from the world: an episode that
// carries its generator's config and seed is regenerated (its scene states
// re-simulated) and rendered for depth and normals, after checking that the
// regenerated first frame is the stored one. Episodes that cannot be
// regenerated (videos, a different generator version) give RGB only: their
// depth is 0, which masks the geometry losses out.
#include <atomic>
#include <cstdint>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "../data/dataset.hpp"
#include "../world/human.hpp"
#include "../world/render.hpp"
#include "../world/robot.hpp"
#include "../world/tabletop.hpp"
#include "frame_batch.hpp"
#include "images.hpp"

namespace geolam {

namespace gfm_detail {
// Runs make(i) for i in [0, n) in parallel (one frame per task; the renderer
// then runs serially inside) and rethrows the first exception.
template <class Make>
void parallel_frames(int64_t n, Make make) {
  std::exception_ptr error;
  std::atomic<bool> failed{false};
  strata::parallel_for(n, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t i = lo; i < hi; ++i) {
      if (failed.load()) return;
      try {
        make(i);
      } catch (...) {
        if (!failed.exchange(true)) error = std::current_exception();
      }
    }
  });
  if (error) std::rethrow_exception(error);
}
}  // namespace gfm_detail

// The seed of sample `index` of a run seeded `seed` (its own stream of the
// seed, so GFM frames are not the scenes the dataset generator draws).
inline uint64_t sample_seed(uint64_t seed, int64_t index) {
  return mix_seed(mix_seed(seed, 0x47464Dull /* "GFM" */), static_cast<uint64_t>(index));
}

class WorldFrames {
 public:
  // human_fraction + robot_fraction <= 1; the rest are static tabletop scenes.
  WorldFrames(int image_size, uint64_t seed, double human_fraction, double robot_fraction)
      : size_(image_size), seed_(seed), human_(human_fraction), robot_(robot_fraction) {
    if (image_size < 1) throw std::invalid_argument("WorldFrames: image_size must be positive");
    if (human_fraction < 0 || robot_fraction < 0 || human_fraction + robot_fraction > 1)
      throw std::invalid_argument("WorldFrames: the human and robot fractions must be non-negative and sum to at most 1");
  }

  // The scene of sample i.
  SceneState scene(int64_t index) const {
    strata::Generator gen(sample_seed(seed_, index));
    Sampler rng(gen);
    const double kind = rng.uniform();
    const uint64_t hi = rng.bits();
    const uint64_t sub = hi << 32 | rng.bits();  // the scene's own seed
    if (kind < human_) {
      HumanClip clip = make_human_clip(HumanClipConfig{}, sub);
      return clip.states[static_cast<std::size_t>(rng.integer(0, clip.frames() - 1))];
    }
    if (kind < human_ + robot_) {
      RobotEpisodeConfig cfg;
      cfg.scene.task = rng.integer(0, kRobotTasks - 1);
      RobotEpisode ep = run_expert_episode(cfg, sub);
      return ep.states[static_cast<std::size_t>(rng.integer(0, static_cast<int>(ep.frames()) - 1))];
    }
    return make_tabletop(TabletopConfig{}, sub);
  }

  // indices -> a batch of len(indices) rendered frames
  GfmBatch batch(const std::vector<int64_t>& indices) const {
    std::vector<Frame> frames(indices.size());
    gfm_detail::parallel_frames(static_cast<int64_t>(indices.size()), [&](int64_t i) {
      frames[static_cast<std::size_t>(i)] = render(scene(indices[static_cast<std::size_t>(i)]), size_, size_);
    });
    return batch_from_frames(frames);
  }

 private:
  int size_;
  uint64_t seed_;
  double human_, robot_;
};

// frames: [T, H, W, 3] with H, W multiples of s -> [T, s, s, 3] (box filter)
inline strata::Tensor<uint8_t> downsample_frames(const strata::Tensor<uint8_t>& frames, int64_t s) {
  const int64_t t = frames.size(0), h = frames.size(1), w = frames.size(2);
  if (h % s != 0 || w % s != 0 || h / s != w / s)
    throw std::invalid_argument("downsample_frames: frames of " + std::to_string(w) + "x" + std::to_string(h) +
                                " cannot be box-filtered to " + std::to_string(s) + "x" + std::to_string(s) +
                                " (square frames whose side is a multiple of " + std::to_string(s) + " can)");
  const int64_t f = h / s;
  if (f == 1) return frames;
  strata::Tensor<uint8_t> src = frames.contiguous(), out({t, s, s, 3});
  const uint8_t* a = src.data();
  uint8_t* o = out.data();
  for (int64_t n = 0; n < t; ++n)
    for (int64_t i = 0; i < s; ++i)
      for (int64_t j = 0; j < s; ++j)
        for (int64_t c = 0; c < 3; ++c) {
          int64_t acc = 0;
          for (int64_t di = 0; di < f; ++di)
            for (int64_t dj = 0; dj < f; ++dj) acc += a[((n * h + i * f + di) * w + j * f + dj) * 3 + c];
          o[((n * s + i) * s + j) * 3 + c] = static_cast<uint8_t>((acc + f * f / 2) / (f * f));
        }
  return out;
}

class DatasetFrames {
 public:
  struct Summary {
    int64_t episodes = 0, frames = 0, with_geometry = 0;  // with_geometry: episodes regenerated
    std::vector<std::string> notes;                       // why an episode has no geometry
  };

  DatasetFrames(const std::string& dir, int image_size) : size_(image_size) {
    Dataset data(dir);  // throws EpisodeError for a missing or malformed manifest
    if (data.size() == 0) throw std::runtime_error("DatasetFrames: '" + dir + "' lists no episodes");
    for (int64_t e = 0; e < data.size(); ++e) {
      Episode ep = data.load(e);
      Item item;
      item.frames = downsample_frames(ep.frames, size_);
      item.states = regenerate(ep, data.manifest().episodes[static_cast<std::size_t>(e)].file);
      summary_.frames += ep.num_frames();
      if (!item.states.empty()) ++summary_.with_geometry;
      for (int64_t t = 0; t < ep.num_frames(); ++t) index_.push_back({static_cast<int>(items_.size()), t});
      items_.push_back(std::move(item));
    }
    summary_.episodes = data.size();
  }

  int64_t size() const { return static_cast<int64_t>(index_.size()); }  // frames in all episodes
  const Summary& summary() const { return summary_; }

  // Global frame indices -> a batch (RGB from the files, geometry re-rendered where known).
  GfmBatch batch(const std::vector<int64_t>& indices) const {
    const int64_t b = static_cast<int64_t>(indices.size()), s = size_, plane = s * s;
    strata::Tensor<uint8_t> rgb({b, s, s, 3});
    GfmBatch out;
    out.depth = strata::zeros<float>({b, s, s});
    out.normals = strata::zeros<float>({b, 3, s, s});
    gfm_detail::parallel_frames(b, [&](int64_t n) {
      const Ref r = index_.at(static_cast<std::size_t>(indices[static_cast<std::size_t>(n)]));
      const Item& it = items_[static_cast<std::size_t>(r.item)];
      const uint8_t* src = it.frames.data() + r.frame * plane * 3;
      std::copy(src, src + plane * 3, rgb.data() + n * plane * 3);
      if (it.states.empty()) return;
      Frame f = render(it.states[static_cast<std::size_t>(r.frame)], size_, size_);
      std::copy(f.depth.data(), f.depth.data() + plane, out.depth.data() + n * plane);
      for (int64_t px = 0; px < plane; ++px)
        for (int64_t c = 0; c < 3; ++c) out.normals.data()[(n * 3 + c) * plane + px] = f.normal.data()[px * 3 + c];
    });
    out.images = to_images(rgb);
    return out;
  }

 private:
  struct Item {
    strata::Tensor<uint8_t> frames;  // [T, S, S, 3]
    std::vector<SceneState> states;  // empty: no geometry
  };
  struct Ref {
    int item;
    int64_t frame;
  };

  // The episode's scene states if its generator can be rerun and reproduces frame 0.
  std::vector<SceneState> regenerate(const Episode& ep, const std::string& file) {
    auto skip = [&](const std::string& why) {
      summary_.notes.push_back(file + ": " + why);
      return std::vector<SceneState>{};
    };
    if (ep.kind == EpisodeKind::Video) return skip("a video (RGB only)");
    if (!ep.seed || ep.config.is_null()) return skip("no generator seed/config in its metadata (RGB only)");
    std::vector<SceneState> states;
    try {
      if (ep.kind == EpisodeKind::Human) {
        HumanClipConfig cfg;
        from_json(ep.config, cfg);
        states = make_human_clip(cfg, *ep.seed).states;
      } else {
        RobotEpisodeConfig cfg;
        from_json(ep.config, cfg);
        states = run_expert_episode(cfg, *ep.seed).states;
      }
    } catch (const std::exception& e) {
      return skip(std::string("cannot regenerate (") + e.what() + "), RGB only");
    }
    if (static_cast<int64_t>(states.size()) != ep.num_frames())
      return skip("regenerates " + std::to_string(states.size()) + " frames, the file has " +
                  std::to_string(ep.num_frames()) + " (another generator version?), RGB only");
    Frame f0 = render(states[0], static_cast<int>(ep.width()), static_cast<int>(ep.height()));
    const strata::Tensor<uint8_t> stored = ep.frames.contiguous();
    if (!std::equal(f0.rgb.data(), f0.rgb.data() + f0.rgb.numel(), stored.data()))
      return skip("its regenerated first frame differs from the stored one, RGB only");
    return states;
  }

  int size_;
  std::vector<Item> items_;
  std::vector<Ref> index_;
  Summary summary_;
};

}  // namespace geolam
