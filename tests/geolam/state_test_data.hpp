#pragma once
// A small generated dataset of robot demonstrations and a feature cache of it
// (E_v tokens all zero: the state rows never read them), for the tests of
// the state-conditioned rows (state_action_model.hpp and its trainer).
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "geolam/data/dataset.hpp"
#include "geolam/data/manifest.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/world/robot.hpp"

namespace geolam::test {

// <root>/data with `robots` expert demos (tasks alternating, frames size x
// size, at most max_steps each) -> the cache of it, recording the folder and its hash.
inline FeatureCache state_test_dataset(const std::filesystem::path& root, int robots, int64_t max_steps = 300,
                                       int size = 16) {
  const std::filesystem::path dir = root / "data";
  std::filesystem::create_directories(dir);
  Manifest m;
  m.width = m.height = size;
  FeatureCacheInfo info;
  info.dataset = dir.string();
  info.image_size = size;
  info.channels = 8;
  info.latent_tokens = info.latent_dim = 0;
  std::vector<CachedEpisode> cached;
  for (int i = 0; i < robots; ++i) {
    RobotEpisodeConfig c;
    c.max_steps = max_steps;
    c.scene.task = i % 2;
    const Episode e = to_episode(run_expert_episode(c, 900 + static_cast<uint64_t>(i)), size, size, {}, "test");
    const std::string file = episode_file_name(i);
    save_episode((dir / file).string(), e);
    m.episodes.push_back(manifest_entry(e, file));
    CachedEpisode ce;
    ce.index = i;
    ce.kind = EpisodeKind::Robot;
    ce.task = e.task_id();
    ce.domain = "id";
    ce.video = strata::zeros<float>({e.num_frames(), 16, 8});
    ce.actions = e.actions.contiguous();
    ce.proprio = e.proprio.contiguous();
    cached.push_back(std::move(ce));
  }
  write_manifest(dir.string(), m);
  info.dataset_hash = dataset_content_hash(Dataset(dir.string()));
  return FeatureCache::from_parts(info, std::move(cached));
}

}  // namespace geolam::test
