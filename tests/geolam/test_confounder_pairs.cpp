// The paired-confounder test (probe/confounder_pairs.hpp): the pairs render
// the dataset's clips again, exactly, and under each change; the ratio tells
// an encoder that reads the changed confounder from one that does not.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "geolam/data/dataset.hpp"
#include "geolam/data/manifest.hpp"
#include "geolam/probe/confounder_pairs.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/robot.hpp"
#include "geolam_test_helpers.hpp"

namespace {

namespace fs = std::filesystem;
using geolam::test::TempDir;
using strata::Shape;
using strata::Tensor;

constexpr int kPairFrameSize = 16;

// A dataset folder of `humans` generated human clips (12 frames at 16 px) and one robot episode.
geolam::Dataset write_confounder_dataset(const TempDir& dir, int humans) {
  geolam::Manifest m;
  m.width = m.height = kPairFrameSize;
  std::vector<geolam::Episode> eps;
  geolam::RobotEpisodeConfig rc;
  rc.max_steps = 12;
  eps.push_back(geolam::to_episode(geolam::run_expert_episode(rc, 3), kPairFrameSize, kPairFrameSize));
  for (int h = 0; h < humans; ++h) {
    geolam::HumanClipConfig c;
    c.frames = 12;
    eps.push_back(geolam::to_episode(geolam::make_human_clip(c, 20 + static_cast<uint64_t>(h)), kPairFrameSize, kPairFrameSize));
  }
  for (std::size_t i = 0; i < eps.size(); ++i) {
    const std::string f = geolam::episode_file_name(static_cast<int64_t>(i));
    geolam::save_episode((fs::path(dir.str()) / f).string(), eps[i]);
    m.episodes.push_back(geolam::manifest_entry(eps[i], f));
  }
  geolam::write_manifest(dir.str(), m);
  return geolam::Dataset(dir.str());
}

bool same_pair_frames(const Tensor<uint8_t>& a, int64_t i, const Tensor<uint8_t>& b, int64_t j) {
  const int64_t per = a.numel() / a.size(0);
  const Tensor<uint8_t> x = a.contiguous(), y = b.contiguous();
  return std::equal(x.data() + i * per, x.data() + (i + 1) * per, y.data() + j * per);
}

// code [B, 1, 3]: the mean colour of I^t, a code that sees the table and the light but hardly the shake.
Tensor<float> mean_colour_code(const Tensor<float>& a, const Tensor<float>&) {
  return strata::mean(a, strata::Axes{2, 3}).contiguous().reshape({a.size(0), 1, 3});
}

}  // namespace

TEST(ConfounderPairs, RendersTheDatasetsClipsAgainAndUnderEachChange) {
  TempDir dir("confounder");
  const geolam::Dataset ds = write_confounder_dataset(dir, 3);
  geolam::ConfounderPairsOptions o;
  o.clips_per_episode = 2;
  const geolam::ConfounderPairs p = geolam::build_confounder_pairs(ds, o);
  ASSERT_EQ(p.size(), 6);  // 2 intervals of each human clip; the robot episode is skipped
  EXPECT_EQ(p.first.shape(), (Shape{6, kPairFrameSize, kPairFrameSize, 3}));
  for (std::size_t c = 0; c < p.changed_first.size(); ++c) EXPECT_EQ(p.changed_second[c].shape(), p.first.shape());
  int differs[geolam::kNumAppearanceChanges] = {};
  for (int64_t i = 0; i < p.size(); ++i) {
    const geolam::Clip& clip = p.clips[static_cast<std::size_t>(i)];
    EXPECT_GE(clip.episode, 1);
    // As generated: the frames the dataset stores, bit for bit.
    const geolam::Episode e = ds.load(clip.episode);
    EXPECT_TRUE(same_pair_frames(p.first, i, e.frames, clip.t)) << "pair " << i;
    EXPECT_TRUE(same_pair_frames(p.second, i, e.frames, clip.t + clip.k)) << "pair " << i;
    for (int c = 0; c < geolam::kNumAppearanceChanges; ++c)
      differs[c] += !same_pair_frames(p.changed_second[static_cast<std::size_t>(c)], i, p.second, i);
  }
  for (int c = 0; c < geolam::kNumAppearanceChanges; ++c)
    EXPECT_GE(differs[c], 5) << geolam::to_string(static_cast<geolam::AppearanceChange>(c));

  // Box-filtered to the encoder's size.
  o.image_size = kPairFrameSize / 2;
  o.max_episodes = 2;
  const geolam::ConfounderPairs half = geolam::build_confounder_pairs(ds, o);
  EXPECT_EQ(half.first.shape(), (Shape{4, kPairFrameSize / 2, kPairFrameSize / 2, 3}));
}

TEST(ConfounderPairs, TheRatioSeesWhatTheCodeReads) {
  TempDir dir("confounder_ratio");
  const geolam::Dataset ds = write_confounder_dataset(dir, 4);
  geolam::ConfounderPairsOptions o;
  o.clips_per_episode = 3;
  const geolam::ConfounderPairs p = geolam::build_confounder_pairs(ds, o);
  const geolam::ConfounderRatios r = geolam::confounder_ratios(p, mean_colour_code, 5);
  using C = geolam::AppearanceChange;
  const double table = r.ratio[static_cast<std::size_t>(C::TableCovering)];
  const double shake = r.ratio[static_cast<std::size_t>(C::CameraShake)];
  // The mean colour is mostly the table's: a new covering moves it about as
  // far as another clip does, a few millimetres of shake hardly at all.
  EXPECT_GT(table, 0.3);
  EXPECT_LT(shake, 0.5 * table);
  EXPECT_NEAR(r.mean, (r.ratio[0] + r.ratio[1] + r.ratio[2]) / 3, 1e-12);
  // The batch size does not change the result.
  const geolam::ConfounderRatios r1 = geolam::confounder_ratios(p, mean_colour_code, 1);
  for (std::size_t c = 0; c < r.ratio.size(); ++c) EXPECT_NEAR(r1.ratio[c], r.ratio[c], 1e-6);

  geolam::ProbeResults res;
  geolam::record_confounder_ratios(res, r);
  EXPECT_EQ(res.confounder_table, table);
  EXPECT_EQ(res.confounder_shake, shake);
  EXPECT_EQ(res.confounder_light, r.ratio[static_cast<std::size_t>(C::LightDrift)]);
  EXPECT_EQ(res.confounder_mean, r.mean);

  // An encoder that says the same for every clip cannot be measured.
  const geolam::CodeEncoder constant = [](const Tensor<float>& a, const Tensor<float>&) {
    return strata::zeros<float>({a.size(0), 1, 3});
  };
  EXPECT_THROW(geolam::confounder_ratios(p, constant), std::runtime_error);
}

TEST(ConfounderPairs, RefusesASetWithoutTwoRegenerableHumanClips) {
  TempDir dir("confounder_one");
  const geolam::Dataset ds = write_confounder_dataset(dir, 1);
  EXPECT_THROW(geolam::build_confounder_pairs(ds), std::runtime_error);
}
