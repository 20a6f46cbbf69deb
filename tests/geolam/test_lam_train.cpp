// The latent-action trainer (examples/geolam/lam/lam_trainer.hpp) on a tiny
// synthetic dataset made here with the data-side functions (human clips ->
// episode files + manifest, synthetic teacher -> token files) and a small GFM
// pretrained here for 150 steps (GfmPretrainer on the same frames):
//   - the clip source: human clips only, the held-out split by episode,
//     batches equal to the frames and tokens they come from;
//   - M* standardized per channel with training-split statistics (round
//     trip, invalid regions 0, the statistics in the checkpoint), and the
//     λ_pixel default that balances the two losses;
//   - resume: a run stopped by SIGINT and resumed ends with the bitwise
//     parameters of an uninterrupted run;
//   - bad input (corrupt checkpoint, missing dataset, broken config, a fresh
//     run into a used folder) throws a sentence and leaves the good
//     checkpoint byte for byte as it was;
//   - end to end: after a short run (pixel objective), held-out L_pixel with
//     the clip's own Z is lower than with Z taken from another clip.
#include <gtest/gtest.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "geolam_test_helpers.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/gfm/frame_source.hpp"
#include "geolam/gfm/gfm_io.hpp"
#include "geolam/gfm/pretrain.hpp"
#include "geolam/lam/lam_data.hpp"
#include "geolam/lam/lam_trainer.hpp"
#include "geolam/teacher/clips.hpp"
#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/tokenizer/token_file.hpp"
#include "geolam/tokenizer/tokenizer.hpp"

using namespace geolam;
namespace fs = std::filesystem;

namespace {

using geolam::test::read_bytes;

constexpr int kSize = 32;        // frames and GFM input, pixels
constexpr int kEpisodes = 16;    // human clips
constexpr int kClipFrames = 24;      // per clip (stride 20 fits)
constexpr int64_t kClipsPerEpisode = 46;  // every (t, k) of 24 frames and strides {5, 10, 15, 20}

// GFM for 32x32 frames: 16 tokens of width 32.
GfmConfig test_gfm_config() { return geolam::test::narrow_gfm_config(kSize, 8, 32); }

// The LAM on top of it: the tiny preset, narrower.
LamConfig test_lam_config() {
  LamConfig c = lam_preset("tiny");
  c.width = 32;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.idm_blocks = 1;
  c.fdm_blocks = 1;
  c.geo_width = 32;
  c.geo_heads = 2;
  return c;
}

// One dataset, token folder, GFM file and LAM config for the whole suite.
class LamTrainTest : public ::testing::Test {
 protected:
  static fs::path root;

  static void SetUpTestSuite() {
    root = fs::temp_directory_path() / ("geolam-lamtrain-" + std::to_string(::getpid()));
    fs::remove_all(root);
    fs::create_directories(root / "data");
    fs::create_directories(root / "tokens");
    Manifest m;
    m.width = m.height = kSize;
    TeacherConfig tc;
    tc.grid_h = tc.grid_w = 16;
    nlohmann::json token_files = nlohmann::json::array();
    for (int i = 0; i < kEpisodes; ++i) {
      HumanClipConfig hc;
      hc.frames = kClipFrames;
      const uint64_t seed = 1000 + static_cast<uint64_t>(i);
      HumanClip clip = make_human_clip(hc, seed);
      Episode e = to_episode(clip, kSize, kSize, {}, "test_lam_train");
      const std::string file = episode_file_name(i);
      save_episode((root / "data" / file).string(), e);
      m.episodes.push_back(manifest_entry(e, file));
      const std::vector<Clip> clips = sample_clips(kClipFrames, paper_strides(), kClipsPerEpisode, 7, i);
      const TeacherOutputs t = synthetic_teacher(clip.states, clips, tc, seed);
      const std::string token_file = "tokens_" + std::to_string(i) + ".safetensors";
      save_tokens((root / "tokens" / token_file).string(), tokenize(t, TokenizerConfig{}));
      token_files.push_back({{"file", token_file}});
    }
    write_token_index((root / "tokens").string(), token_files, TokenizerConfig{});
    write_manifest((root / "data").string(), m);

    // A GFM pretrained for a few dozen steps on these frames, so its decoder
    // maps features to images (a random decoder barely does).
    strata::Generator gen(3);
    GeometricModel<float> gfm(test_gfm_config(), gen);
    GfmTrainOptions go;
    go.steps = 150;
    go.batch = 8;
    go.lr = 3e-3;
    go.warmup = 5;
    GfmPretrainer pre(gfm, go);
    DatasetFrames frames((root / "data").string(), kSize);
    for (int64_t s = 0; s < go.steps; ++s) {
      std::vector<int64_t> idx;
      for (int64_t b = 0; b < go.batch; ++b) idx.push_back((s * go.batch + b) * 7 % frames.size());
      pre.step(frames.batch(idx));
    }
    save_geometric_model((root / "gfm.safetensors").string(), gfm);
    std::ofstream((root / "lam.json")) << nlohmann::json(test_lam_config()).dump();
  }
  static void TearDownTestSuite() { fs::remove_all(root); }

  static LamTrainOptions options(const std::string& run) {
    LamTrainOptions o;
    o.data = (root / "data").string();
    o.tokens = (root / "tokens").string();
    o.gfm = (root / "gfm.safetensors").string();
    o.config = (root / "lam.json").string();
    o.out = (root / run).string();
    o.steps = 8;
    o.batch = 8;
    o.lr = 2e-3;
    o.seed = 5;
    o.progress = false;
    o.prefetch = 1;
    return o;
  }
  static std::vector<std::pair<std::string, std::vector<float>>> parameters(const std::string& checkpoint) {
    auto model = load_lam_checkpoint(checkpoint, load_geometric_model((root / "gfm.safetensors").string()));
    std::vector<std::pair<std::string, std::vector<float>>> out;
    for (const auto& [name, t] : model->trainable_named_parameters()) out.emplace_back(name, t.to_vector());
    return out;
  }
};
fs::path LamTrainTest::root;

TEST_F(LamTrainTest, ClipSourceUsesTokenClipsAndSplitsByEpisode) {
  LamClipSource data({.data = (root / "data").string(), .tokens = (root / "tokens").string(), .image_size = kSize,
                      .holdout_fraction = 0.25});
  ASSERT_TRUE(data.has_geometry());
  EXPECT_EQ(data.regions(), 16);
  EXPECT_EQ(data.summary().human_episodes, kEpisodes);
  EXPECT_EQ(data.summary().held_out_episodes, 4);
  EXPECT_EQ(static_cast<int64_t>(data.train().size() + data.held_out().size()), kEpisodes * kClipsPerEpisode);
  std::set<int64_t> train_eps, held_eps;
  for (const LamClip& c : data.train()) train_eps.insert(c.episode);
  for (const LamClip& c : data.held_out()) held_eps.insert(c.episode);
  EXPECT_EQ(train_eps.size(), 12u);
  EXPECT_EQ(held_eps.size(), 4u);
  for (int64_t e : held_eps) EXPECT_EQ(train_eps.count(e), 0u) << "episode " << e << " is in both splits";

  // A batch holds exactly the frames and tokens of its clips.
  const LamBatch<float> b = data.batch(data.held_out(), {0, 3});
  ASSERT_EQ(b.image_t.shape(), (strata::Shape{2, 3, kSize, kSize}));
  ASSERT_EQ(b.tokens.shape(), (strata::Shape{2, 16, 7}));
  const LamClip& c = data.held_out()[3];
  const Episode e = Dataset((root / "data").string()).load(c.episode);
  const int64_t y = 5, x = 9, ch = 1;
  const float expect_t = e.frames.contiguous().data()[((c.t * kSize + y) * kSize + x) * 3 + ch] / 255.0f;
  const float expect_tk = e.frames.contiguous().data()[(((c.t + c.k) * kSize + y) * kSize + x) * 3 + ch] / 255.0f;
  EXPECT_EQ(b.image_t.contiguous().data()[((1 * 3 + ch) * kSize + y) * kSize + x], expect_t);
  EXPECT_EQ(b.image_tk.contiguous().data()[((1 * 3 + ch) * kSize + y) * kSize + x], expect_tk);

  // The token file row of that clip.
  const GeometryTokens g =
      load_tokens((root / "tokens" / ("tokens_" + std::to_string(c.episode) + ".safetensors")).string()).tokens;
  int64_t row = -1;
  for (int64_t i = 0; i < g.clips(); ++i)
    if (g.t.data()[i] == c.t && g.k.data()[i] == c.k) row = i;
  ASSERT_GE(row, 0);
  for (int64_t i = 0; i < 16 * 7; ++i)
    ASSERT_EQ(b.tokens.contiguous().data()[16 * 7 + i], g.tokens.contiguous().data()[row * 16 * 7 + i]);

  // The same split for another training run; another split seed moves it.
  LamClipSource again({.data = (root / "data").string(), .tokens = (root / "tokens").string(), .image_size = kSize,
                       .holdout_fraction = 0.25});
  EXPECT_EQ(again.held_out()[3].episode, c.episode);
  std::set<int64_t> other;
  for (uint64_t s = 1; s < 6; ++s) {
    LamClipSource d({.data = (root / "data").string(), .tokens = "", .image_size = kSize, .holdout_fraction = 0.25,
                     .split_seed = s});
    for (const LamClip& h : d.held_out()) other.insert(h.episode);
  }
  EXPECT_GT(other.size(), 4u);
}

TEST_F(LamTrainTest, ClipSourceWithoutTokensTakesEveryEndpointPair) {
  LamClipSource data({.data = (root / "data").string(), .tokens = "", .image_size = kSize, .strides = {5, 20}});
  EXPECT_FALSE(data.has_geometry());
  EXPECT_EQ(static_cast<int64_t>(data.train().size() + data.held_out().size()),
            kEpisodes * count_endpoint_pairs(kClipFrames, {5, 20}));
  for (const LamClip& c : data.train()) ASSERT_TRUE((c.k == 5 || c.k == 20) && c.t + c.k < kClipFrames);
  const LamBatch<float> b = data.batch(data.train(), {0, 1});
  EXPECT_FALSE(b.has_geometry());
  EXPECT_EQ(b.tokens.numel(), 0);
}

TEST_F(LamTrainTest, ClipSourceRejectsTokensOfAnotherDataset) {
  // A dataset with fewer episodes than the token files name.
  const fs::path small = root / "data_small";
  fs::create_directories(small);
  Manifest m = read_manifest((root / "data").string());
  m.episodes.resize(2);
  for (const ManifestEntry& e : m.episodes) fs::copy_file(root / "data" / e.file, small / e.file);
  write_manifest(small.string(), m);
  try {
    LamClipSource d({.data = small.string(), .tokens = (root / "tokens").string(), .image_size = kSize});
    FAIL() << "expected an error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("another dataset"), std::string::npos) << e.what();
  }
}

TEST_F(LamTrainTest, TeacherTargetsAreStandardizedWithTrainingSplitStatistics) {
  LamClipSource data({.data = (root / "data").string(), .tokens = (root / "tokens").string(), .image_size = kSize});
  const Standardizer<float> st = data.token_standardizer();
  ASSERT_EQ(st.mean().shape(), (strata::Shape{7}));
  // The statistics are those of the valid regions of the training clips, per channel.
  std::vector<int64_t> all(data.train().size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int64_t>(i);
  const LamBatch<float> raw = data.batch(data.train(), all);
  const std::vector<float> t = raw.tokens.to_vector(), v = raw.valid.to_vector();
  for (int64_t c = 0; c < 7; ++c) {
    double n = 0, s1 = 0, s2 = 0;
    for (std::size_t i = 0; i < v.size(); ++i)
      if (v[i] > 0) {
        n += 1;
        s1 += t[i * 7 + c];
      }
    const double mean = s1 / n;
    for (std::size_t i = 0; i < v.size(); ++i)
      if (v[i] > 0) s2 += (t[i * 7 + c] - mean) * (t[i * 7 + c] - mean);
    EXPECT_NEAR(st.mean().data()[c], mean, 1e-6) << "channel " << c;
    EXPECT_NEAR(st.std().data()[c], std::sqrt(s2 / n), 1e-6) << "channel " << c;
  }
  // Held-out clips are standardized with the training statistics, not their own
  // (positive control: their own statistics differ).
  std::vector<int64_t> held(data.held_out().size());
  for (std::size_t i = 0; i < held.size(); ++i) held[i] = static_cast<int64_t>(i);
  const LamBatch<float> h = data.batch(data.held_out(), held);
  const Standardizer<float> own = Standardizer<float>::fit(h.tokens.reshape({-1, 7}), 1, h.valid.reshape({-1}));
  EXPECT_NE(own.mean().to_vector(), st.mean().to_vector());
  LamBatch<float> z = h;
  standardize_tokens(z, st);
  // Round trip: inverting gives M* back on the valid regions; invalid ones stay 0.
  const std::vector<float> back = st.inverse_transform(z.tokens).to_vector(), orig = h.tokens.to_vector(),
                           zs = z.tokens.to_vector(), hv = h.valid.to_vector();
  int64_t invalid = 0;
  for (std::size_t i = 0; i < hv.size(); ++i)
    for (int64_t c = 0; c < 7; ++c) {
      const std::size_t j = i * 7 + static_cast<std::size_t>(c);
      if (hv[i] > 0) {
        ASSERT_NEAR(back[j], orig[j], 1e-5) << "region " << i << " channel " << c;
      } else {
        ++invalid;
        ASSERT_EQ(zs[j], 0.0f) << "region " << i << " channel " << c;
      }
    }
  EXPECT_GT(invalid, 0) << "no invalid region: the masking was not exercised";
  // A batch without tokens is left alone.
  LamBatch<float> none = LamClipSource({.data = (root / "data").string(), .tokens = "", .image_size = kSize}).batch(
      data.train(), {0});
  standardize_tokens(none, st);
  EXPECT_FALSE(none.has_geometry());

  // The run's checkpoint records the statistics (so its h_geo's units are known), bit for bit;
  // a run without tokens records none.
  LamTrainOptions o = options("standardized");
  o.steps = 2;
  const LamTrainResult r = train_lam(o);
  const Standardizer<float> saved = lam_geo_standardization(r.checkpoint);
  ASSERT_TRUE(saved.fitted());
  EXPECT_EQ(saved.mean().to_vector(), st.mean().to_vector());
  EXPECT_EQ(saved.std().to_vector(), st.std().to_vector());
  LamTrainOptions video = options("no-tokens");
  video.tokens = "";
  video.steps = 1;
  EXPECT_FALSE(lam_geo_standardization(train_lam(video).checkpoint).fitted());
}

TEST_F(LamTrainTest, DefaultsBalanceTheTwoLosses) {
  // The defaults of lam_train_options.hpp (measured there): λ_pixel scaled so
  // L_pixel's gradient at the IDM is comparable to L_geo's on standardized M*,
  // in both presets and for a default-constructed run.
  EXPECT_EQ(LamTrainOptions{}.lambda_pixel, kDefaultLambdaPixel);
  for (const char* preset : {"tiny", "small"})
    EXPECT_EQ(lam_train_preset(preset).lambda_pixel, kDefaultLambdaPixel) << preset;
  EXPECT_GT(kDefaultLambdaPixel, 1.0);
  // The λ_geo schedule still holds, then ramps to 1.
  const LamTrainOptions t = lam_train_preset("tiny");
  EXPECT_EQ(lambda_geo(t.resolved_geo_hold() - 1, t.resolved_geo_hold(), t.resolved_geo_ramp()), 0.0);
  EXPECT_EQ(lambda_geo(t.steps - 1, t.resolved_geo_hold(), t.resolved_geo_ramp()), 1.0);
}

TEST_F(LamTrainTest, ResumedRunEndsBitwiseEqualToAnUninterruptedOne) {
  const LamTrainResult full = train_lam(options("full"));
  ASSERT_FALSE(full.stopped);
  EXPECT_EQ(full.steps, 8);
  EXPECT_TRUE(fs::exists(full.encoder));

  LamTrainOptions o = options("resumed");
  o.checkpoint_every = 2;
  o.on_step = [](int64_t done) {
    if (done == 3) std::raise(SIGINT);  // the trainer's StopSignal turns it into a checkpoint at step 3
  };
  const LamTrainResult part = train_lam(o);
  ASSERT_TRUE(part.stopped);
  EXPECT_EQ(part.signal, SIGINT);
  EXPECT_EQ(part.steps, 3);
  EXPECT_FALSE(fs::exists(fs::path(o.out) / kLamRunEncoder));
  o.on_step = nullptr;
  o.resume = "auto";
  const LamTrainResult rest = train_lam(o);
  ASSERT_FALSE(rest.stopped);
  EXPECT_EQ(rest.steps, 8);

  const auto a = parameters(full.checkpoint), b = parameters(rest.checkpoint);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].first, b[i].first);
    ASSERT_EQ(a[i].second, b[i].second) << a[i].first << " differs after resume";
  }
  // ...and the parameters did move from the initialization.
  LamTrainOptions u = options("untrained");
  u.train = false;
  const auto init = parameters(train_lam(u).checkpoint);
  EXPECT_NE(init[0].second, a[0].second);
}

TEST_F(LamTrainTest, BadInputFailsWithASentenceAndKeepsTheGoodCheckpoint) {
  LamTrainOptions o = options("guarded");
  o.steps = 2;
  const LamTrainResult good = train_lam(o);
  const std::string bytes = read_bytes(good.checkpoint);
  ASSERT_FALSE(bytes.empty());

  auto expect_error = [&](LamTrainOptions bad, const std::string& phrase) {
    try {
      train_lam(bad);
      ADD_FAILURE() << "expected an error mentioning '" << phrase << "'";
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
    EXPECT_EQ(read_bytes(good.checkpoint), bytes) << "the good checkpoint changed";
    EXPECT_EQ(strata::io::CheckpointManager(fs::path(o.out) / kLamRunCheckpoints).steps(), std::vector<int64_t>{2});
  };
  // A fresh run into a folder that holds a run.
  expect_error(o, "already holds checkpoints");
  // A missing dataset, when resuming.
  LamTrainOptions missing = o;
  missing.resume = "auto";
  missing.data = (root / "no-such-folder").string();
  expect_error(missing, "no-such-folder");
  // A broken config file.
  std::ofstream((root / "broken.json")) << "{\"width\": 32,";
  LamTrainOptions broken = o;
  broken.resume = "auto";
  broken.config = (root / "broken.json").string();
  expect_error(broken, "broken.json");
  // Other settings than the checkpoint's.
  LamTrainOptions other = o;
  other.resume = "auto";
  other.lr = 1e-3;
  expect_error(other, "other settings");
  // A corrupt checkpoint given by path, and as the newest of the folder.
  const fs::path corrupt = root / "corrupt.safetensors";
  std::ofstream(corrupt, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  LamTrainOptions by_path = o;
  by_path.resume = corrupt.string();
  expect_error(by_path, "cannot be read");
  const fs::path newest = strata::io::CheckpointManager(fs::path(o.out) / kLamRunCheckpoints).path_for(5);
  fs::copy_file(corrupt, newest);
  LamTrainOptions newest_corrupt = o;
  newest_corrupt.resume = "auto";
  // The resume policy (strata/train/loop.hpp): the unreadable newest file is
  // skipped, by name, for the good one at step 2; the run had nothing left to
  // train, so no checkpoint is written.
  const LamTrainResult fallback = train_lam(newest_corrupt);
  EXPECT_EQ(fallback.steps, 2);
  EXPECT_EQ(fallback.checkpoint, good.checkpoint);
  EXPECT_EQ(read_bytes(good.checkpoint), bytes);
  EXPECT_EQ(read_bytes(newest), read_bytes(corrupt)) << "the trainer wrote over a checkpoint file";
}

TEST_F(LamTrainTest, OwnLatentActionPredictsHeldOutFramesBetterThanAShuffledOne) {
  // The pixel objective: this is a property of the pixel path (IDM -> Z ->
  // FDM -> frozen decoder). 600 steps of 16 clips, a few seconds.
  LamTrainOptions o = options("e2e");
  o.objective = LamObjective::pixel_only;
  o.steps = 600;
  o.batch = 16;
  const LamTrainResult r = train_lam(o);
  ASSERT_GE(r.eval_end.pixel_own, 0.0);
  // Before training Z means nothing: own and shuffled agree to a few percent.
  EXPECT_NEAR(r.eval_start.pixel_own / r.eval_start.pixel_shuffled, 1.0, 0.02);
  // After: the clip's own code predicts its future frame better than another clip's.
  EXPECT_LT(r.eval_end.pixel_own, 0.99 * r.eval_end.pixel_shuffled)
      << "own " << r.eval_end.pixel_own << ", shuffled " << r.eval_end.pixel_shuffled;
  EXPECT_LT(r.eval_end.pixel_own, r.eval_start.pixel_own);

  // The exported encoder gives the trained model's codes.
  const LatentActionEncoder enc = LatentActionEncoder::load(r.encoder);
  auto model = load_lam_checkpoint(r.checkpoint, load_geometric_model(o.gfm));
  LamClipSource data({.data = o.data, .tokens = o.tokens, .image_size = kSize});
  const LamBatch<float> b = data.batch(data.held_out(), {0, 1});
  strata::NoGradGuard ng;
  EXPECT_EQ(enc.encode(b.image_t, b.image_tk).to_vector(), model->encode(b.image_t, b.image_tk).to_vector());
}

// bf16 mixed precision end to end: 300 steps of the full objective with the
// same seed reach a held-out L_pixel within 3 % of fp32's. Measured for seeds
// 5 to 9: bf16 − fp32 −0.5 % to +2.3 % (seed 5, this test's: −0.2 %), while
// fp32's own seeds spread by 2.0 % (standard deviation; 5 % from lowest to
// highest): the precision moves the result by less than a seed does.
TEST_F(LamTrainTest, Bf16RunReachesTheHeldOutPixelLossOfFp32) {
  auto run = [](strata::Precision p) {
    LamTrainOptions o = options(std::string("bf16-") + std::string(strata::precision_name(p)));
    o.steps = 300;
    o.batch = 16;
    o.precision = p;
    return train_lam(o);
  };
  const LamTrainResult fp32 = run(strata::Precision::fp32), bf16 = run(strata::Precision::bf16);
  std::printf("held-out L_pixel after 300 steps: fp32 %.6f, bf16 %.6f (%+.2f %%)\n", fp32.eval_end.pixel_own,
              bf16.eval_end.pixel_own, 100.0 * (bf16.eval_end.pixel_own / fp32.eval_end.pixel_own - 1.0));
  ASSERT_GT(fp32.eval_end.pixel_own, 0.0);
  EXPECT_NE(bf16.eval_end.pixel_own, fp32.eval_end.pixel_own) << "bf16 changed nothing";
  EXPECT_NEAR(bf16.eval_end.pixel_own / fp32.eval_end.pixel_own, 1.0, 0.03);
  EXPECT_LT(bf16.eval_end.pixel_own, bf16.eval_start.pixel_own) << "the bf16 run learned";
}

}  // namespace
