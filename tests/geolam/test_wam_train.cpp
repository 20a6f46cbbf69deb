// The world-action model's trainer, artifact and held-out evaluation
// (examples/geolam/wam/wam_trainer.hpp, wam_artifact.hpp, wam_eval.hpp) on a
// synthetic feature cache made here with FeatureCache::from_parts (no world,
// E_v or LAM is run: the trainer reads only the cache).
//
// The cache is structured so that there is something to learn and the test
// can fail: each demo drives the end effector p towards a goal g with
// a_t = 0.15·(g − p_t) (gripper closing near the goal), and the E_v tokens of
// frame t are a fixed random linear image of the displacement d_t = g − p_t
// plus noise. q_t = p_t alone does not give the action (g is unknown), so the
// chunk must be read from the video context C^t: the trained model's
// open-loop action MSE must beat the mean predictor (0 after
// standardization) and the same model with C^t shuffled across samples. Z*
// is a linear image of the transition d_t − d_{t+k}.
//
//   - artifact: the EMA weights of the checkpoint and the fitted statistics
//     come back from wam.safetensors; only model.* and stats.* tensors; the
//     baseline has no latent parameters or statistics; strict load errors;
//   - resume: a run stopped by SIGINT and resumed ends with the bitwise
//     checkpoint (weights, AdamW, EMA) and artifact of an uninterrupted one;
//   - a fresh run refuses a used run folder, a resume with other settings fails;
//   - bad input (missing cache or prior, a config the cache does not fit, an
//     unknown LAM, a prior of another E_v or split) fails with a sentence and
//     writes nothing;
//   - the tiny preset learns (see above).
// Gradient routing, masks and the cached sampler are test_wam_model.cpp's.
#include <gtest/gtest.h>

#include <csignal>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "geolam_test_helpers.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/video_prior.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_eval.hpp"
#include "geolam/wam/wam_trainer.hpp"

using namespace geolam;
namespace fs = std::filesystem;
using strata::Tensor;

namespace {

using geolam::test::read_bytes;

constexpr int64_t kRobot = 32, kVideo = 4, kFrames = 30;
constexpr int64_t kNv = 16, kCv = 32, kL = 4, kZ = 32;

// The synthetic cache described at the top; `ev_hash` names its E_v.
FeatureCache synthetic_cache(const std::string& ev_hash = "e0e0e0e0e0e0e0e0") {
  strata::Generator gen(11);
  // Fixed random maps: displacement (3) + bias -> every token's channels, transition -> Z*.
  const Tensor<float> mv = strata::randn<float>(strata::Shape{4, kNv * kCv}, gen);
  const Tensor<float> mz = strata::randn<float>(strata::Shape{3, kL * kZ}, gen);
  FeatureCacheInfo info;
  info.dataset = "synthetic (test_wam_train.cpp)";
  info.dataset_hash = "d0d0d0d0d0d0d0d0";
  info.ev_hash = ev_hash;
  info.lam_hash = {{"geolam", "a1a1a1a1a1a1a1a1"}, {"pixel", "b2b2b2b2b2b2b2b2"}};
  info.k = 10;
  info.image_size = 32;
  std::vector<CachedEpisode> episodes;
  for (int64_t e = 0; e < kRobot + kVideo; ++e) {
    const bool robot = e < kRobot;
    std::vector<float> d(static_cast<std::size_t>(kFrames * 3)), act(static_cast<std::size_t>(kFrames * 4)),
        q(static_cast<std::size_t>(kFrames * 4));
    const Tensor<float> g = strata::rand<float>(strata::Shape{3}, gen), p0 = strata::rand<float>(strata::Shape{3}, gen);
    float p[3], grip = 1.0f;
    for (int i = 0; i < 3; ++i) p[i] = 2.0f * p0.data()[i] - 1.0f;
    for (int64_t t = 0; t < kFrames; ++t) {
      float norm = 0;
      for (int i = 0; i < 3; ++i) {
        d[t * 3 + i] = 2.0f * g.data()[i] - 1.0f - p[i];
        norm += d[t * 3 + i] * d[t * 3 + i];
      }
      if (std::sqrt(norm) < 0.3f) grip = 0.0f;  // close the gripper near the goal
      for (int i = 0; i < 3; ++i) {
        q[t * 4 + i] = p[i];
        act[t * 4 + i] = 0.15f * d[t * 3 + i];
        p[i] += act[t * 4 + i];
      }
      q[t * 4 + 3] = grip;
      act[t * 4 + 3] = grip;
    }
    // video [T, Nv, Cv] = [d_t, 1] · mv + noise
    Tensor<float> video = strata::randn<float>(strata::Shape{kFrames, kNv * kCv}, gen) * 0.05f;
    Tensor<float> z = strata::randn<float>(strata::Shape{kFrames, kL * kZ}, gen) * 0.05f;
    for (int64_t t = 0; t < kFrames; ++t) {
      const int64_t tk = std::min(t + info.k, kFrames - 1);
      for (int64_t j = 0; j < kNv * kCv; ++j) {
        float v = mv.data()[3 * kNv * kCv + j];
        for (int i = 0; i < 3; ++i) v += d[t * 3 + i] * mv.data()[i * kNv * kCv + j];
        video.data()[t * kNv * kCv + j] += v;
      }
      for (int64_t j = 0; j < kL * kZ; ++j)
        for (int i = 0; i < 3; ++i) z.data()[t * kL * kZ + j] += (d[t * 3 + i] - d[tk * 3 + i]) * mz.data()[i * kL * kZ + j];
    }
    CachedEpisode c;
    c.index = e;
    c.kind = robot ? EpisodeKind::Robot : EpisodeKind::Video;
    c.task = robot ? static_cast<int>(e % 2) : -1;
    c.domain = robot ? "id" : "";
    c.video = video.reshape({kFrames, kNv, kCv}).contiguous();
    if (robot) {
      c.actions = strata::from_vector<float>(act, strata::Shape{kFrames, 4});
      c.proprio = strata::from_vector<float>(q, strata::Shape{kFrames, 4});
      c.latents["geolam"] = z.reshape({kFrames, kL, kZ}).contiguous();
      c.latents["pixel"] = (z * 0.5f).reshape({kFrames, kL, kZ}).contiguous();
    }
    episodes.push_back(std::move(c));
  }
  return FeatureCache::from_parts(info, std::move(episodes));
}

class WamTrainTest : public ::testing::Test {
 protected:
  static fs::path root;

  static void SetUpTestSuite() {
    root = geolam::test::temp_path("wamtrain", "suite");
    fs::remove_all(root);
    fs::create_directories(root);
    synthetic_cache().save((root / "cache.safetensors").string());
    synthetic_cache("f1f1f1f1f1f1f1f1").save((root / "other_ev.safetensors").string());
  }
  static void TearDownTestSuite() { fs::remove_all(root); }

  // A short run of the tiny preset.
  static WamTrainOptions options(const std::string& run) {
    WamTrainOptions o;
    o.cache = (root / "cache.safetensors").string();
    o.out = (root / run).string();
    o.steps = 8;
    o.batch = 8;
    o.seed = 3;
    o.holdout_fraction = 0.2;
    o.eval_clips = 16;
    o.euler_steps = 4;
    o.progress = false;
    return o;
  }
  static std::map<std::string, std::vector<float>> section(const std::string& checkpoint, const std::string& prefix) {
    return geolam::test::checkpoint_section(checkpoint, prefix);
  }
};
fs::path WamTrainTest::root;

TEST(WamEvalPieces, SampleFromAPrecomputedContextIsTheCachedSampler) {
  // On a model with randomized adaLN gates and heads (a fresh one ignores C^t).
  strata::Generator gen(5);
  WorldActionModel<float> model(wam_preset("tiny"), gen);
  randomize_zero_init(model, gen);
  const int64_t B = 3;
  const Tensor<float> v0 = strata::randn<float>(strata::Shape{B, kNv, kCv}, gen);
  const Tensor<float> q = strata::randn<float>(strata::Shape{B, 4}, gen);
  const Tensor<float> el = strata::randn<float>(strata::Shape{B, kL, kZ}, gen);
  const Tensor<float> ea = strata::randn<float>(strata::Shape{B, 10, 4}, gen);
  const strata::Tensor<int64_t> task = strata::zeros<int64_t>(strata::Shape{B});
  const WamSample<float> a = model.sample(v0, task, q, el, ea, 4);
  const AnchorContext<float> ctx = model.video->anchor(v0, task);
  const WamSample<float> b = model.sample(ctx, task, q, el, ea, 4);
  EXPECT_EQ(a.actions.to_vector(), b.actions.to_vector());
  EXPECT_EQ(a.latent.to_vector(), b.latent.to_vector());
  // Positive control: another sample's C^t changes the chunk.
  const std::vector<int64_t> perm = wam_eval_detail::derangement(B, 1, 0);
  for (int64_t i = 0; i < B; ++i) EXPECT_NE(perm[static_cast<std::size_t>(i)], i);
  const WamSample<float> c = model.sample(wam_eval_detail::permute_context(ctx, perm), task, q, el, ea, 4);
  EXPECT_NE(a.actions.to_vector(), c.actions.to_vector());
  AnchorContext<float> shallow = ctx;
  shallow.layers.pop_back();
  EXPECT_THROW(model.sample(shallow, task, q, el, ea, 4), std::invalid_argument);
}

TEST_F(WamTrainTest, ArtifactHoldsTheEmaWeightsAndTheFittedStatistics) {
  const WamTrainResult r = train_wam(options("artifact"));
  ASSERT_FALSE(r.stopped);
  ASSERT_TRUE(fs::exists(r.artifact));
  const WamArtifact a = load_wam_artifact(r.artifact);

  // The weights are the checkpoint's EMA shadow, not its raw weights.
  const auto ema = section(r.checkpoint, "ema.shadow.");
  const auto raw = section(r.checkpoint, "model.");
  int64_t differ = 0;
  for (const auto& [name, p] : a.model->named_parameters()) {
    ASSERT_TRUE(ema.count(name)) << name;
    ASSERT_EQ(p.to_vector(), ema.at(name)) << name << " is not the EMA weight";
    differ += raw.at(name) != ema.at(name);
  }
  EXPECT_GT(differ, 0) << "EMA and raw weights agree everywhere: the test could not tell them apart";
  EXPECT_FALSE(a.model->parameters()[0].requires_grad()) << "the deployed model is frozen";

  // The statistics are the ones the clip source fits on this split.
  const FeatureCache cache = FeatureCache::load(options("").cache);
  const WamClipSource data(cache, wam_preset("tiny"), {.spec = {}, .lam = "geolam", .holdout_fraction = 0.2});
  const auto want = data.standardization().named_tensors(), got = a.stats.named_tensors();
  ASSERT_EQ(want.size(), got.size());
  for (std::size_t i = 0; i < want.size(); ++i) {
    EXPECT_EQ(want[i].first, got[i].first);
    EXPECT_EQ(want[i].second.to_vector(), got[i].second.to_vector()) << want[i].first;
  }
  EXPECT_EQ(a.spec, WamClipSpec{});
  EXPECT_EQ(a.model->config(), wam_preset("tiny"));
  EXPECT_EQ(a.ev_hash, cache.info().ev_hash);
  EXPECT_EQ(a.lam, "geolam");
  EXPECT_EQ(a.lam_hash, cache.info().lam_hash.at("geolam"));
  EXPECT_EQ(a.cache_hash, cache.hash());

  // Only the WAM and its statistics are in the file: no E_la, LAM or GFM key.
  strata::io::SafetensorsFile file(r.artifact);
  for (const std::string& k : file.keys()) {
    EXPECT_TRUE(k.rfind("model.", 0) == 0 || k.rfind("stats.", 0) == 0) << k;
    for (const char* foreign : {"gfm", "idm", "state_encoder", "bottleneck", "lam."})
      EXPECT_EQ(k.find(foreign), std::string::npos) << k;
  }

  // The baseline: no latent parameters, no latent statistics, no LAM named.
  WamTrainOptions b = options("artifact-baseline");
  b.latent = false;
  const WamArtifact base = load_wam_artifact(train_wam(b).artifact);
  EXPECT_FALSE(base.model->config().latent);
  EXPECT_EQ(base.lam, "");
  EXPECT_EQ(base.lam_hash, "");
  EXPECT_FALSE(base.stats.latent.fitted());
  for (const std::string& k : strata::io::SafetensorsFile(fs::path(b.out) / kWamRunArtifact).keys())
    EXPECT_TRUE(k.find("latent") == std::string::npos) << k;

  // Strict load: another kind of file, a missing tensor.
  auto expect_load_error = [](const std::string& path, const std::string& phrase) {
    try {
      load_wam_artifact(path);
      ADD_FAILURE() << "expected an error mentioning '" << phrase << "'";
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
  };
  expect_load_error(r.checkpoint, "format");
  {
    module_file::NamedTensors kept;
    for (const std::string& k : file.keys())
      if (k != "stats.action.std") kept.emplace_back(k, file.get<float>(k));
    strata::io::save_safetensors_atomic((root / "cut.safetensors").string(), strata::io::to_entries(kept),
                                        file.metadata());
  }
  expect_load_error((root / "cut.safetensors").string(), "stats.action.std");
  // The writer refuses statistics that do not fit the model (the baseline's have no latent part).
  EXPECT_THROW(save_wam_artifact((root / "bad.safetensors").string(), *a.model, base.stats, a.spec, a.ev_hash, a.lam,
                                 a.lam_hash, a.cache_hash),
               std::runtime_error);
  EXPECT_FALSE(fs::exists(root / "bad.safetensors"));
}

TEST_F(WamTrainTest, ResumedRunEndsBitwiseEqualToAnUninterruptedOne) {
  WamTrainOptions f = options("full");
  f.eval_every = 4;
  const WamTrainResult full = train_wam(f);
  ASSERT_FALSE(full.stopped);
  EXPECT_EQ(full.steps, 8);

  WamTrainOptions o = options("resumed");
  o.eval_every = 4;
  o.checkpoint_every = 2;
  o.on_step = [](int64_t done) {
    if (done == 3) std::raise(SIGINT);  // the trainer's StopSignal turns it into a checkpoint at step 3
  };
  const WamTrainResult part = train_wam(o);
  ASSERT_TRUE(part.stopped);
  EXPECT_EQ(part.signal, SIGINT);
  EXPECT_EQ(part.steps, 3);
  EXPECT_FALSE(fs::exists(fs::path(o.out) / kWamRunArtifact));
  o.on_step = nullptr;
  o.resume = "auto";
  const WamTrainResult rest = train_wam(o);
  ASSERT_FALSE(rest.stopped);
  EXPECT_EQ(rest.steps, 8);

  for (const char* prefix : {"model.", "ema.", "optim."}) {
    const auto a = section(full.checkpoint, prefix), b = section(rest.checkpoint, prefix);
    ASSERT_EQ(a.size(), b.size()) << prefix;
    ASSERT_FALSE(a.empty()) << prefix;
    for (const auto& [name, v] : a) ASSERT_EQ(v, b.at(name)) << prefix << name << " differs after resume";
  }
  EXPECT_EQ(read_bytes(full.artifact), read_bytes(rest.artifact));
  EXPECT_EQ(full.eval_end.action_mse, rest.eval_end.action_mse);
  // ...and training did move the weights (a positive control for the comparison).
  WamTrainOptions shorter = options("shorter");
  shorter.steps = 7;
  const auto a = section(full.checkpoint, "model."), s = section(train_wam(shorter).checkpoint, "model.");
  int64_t differ = 0;
  for (const auto& [name, v] : a) differ += v != s.at(name);
  EXPECT_GT(differ, 0);
}

TEST_F(WamTrainTest, AFreshRunRefusesAUsedFolderAndAResumeOtherSettings) {
  WamTrainOptions o = options("guarded");
  o.steps = 2;
  const WamTrainResult good = train_wam(o);
  const std::string bytes = read_bytes(good.checkpoint);
  auto expect_error = [&](const WamTrainOptions& bad, const std::string& phrase) {
    try {
      train_wam(bad);
      ADD_FAILURE() << "expected an error mentioning '" << phrase << "'";
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
    EXPECT_EQ(read_bytes(good.checkpoint), bytes) << "the good checkpoint changed";
    EXPECT_EQ(strata::io::CheckpointManager((fs::path(o.out) / kWamRunCheckpoints).string()).steps(),
              std::vector<int64_t>{2});
  };
  expect_error(o, "already holds checkpoints");
  WamTrainOptions other = o;
  other.resume = "auto";
  other.lr = 3e-4;
  expect_error(other, "other settings");
  WamTrainOptions pixel = o;
  pixel.resume = "auto";
  pixel.lam = "pixel";
  expect_error(pixel, "other settings");
  // A corrupt newest checkpoint is skipped, by name, for the good one at step 2
  // (strata/train/loop.hpp's resume policy): nothing is left to train, nothing is written.
  const fs::path newest = strata::io::CheckpointManager((fs::path(o.out) / kWamRunCheckpoints).string()).path_for(5);
  std::ofstream(newest, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  WamTrainOptions corrupt = o;
  corrupt.resume = "auto";
  const WamTrainResult fallback = train_wam(corrupt);
  EXPECT_EQ(fallback.steps, 2);
  EXPECT_EQ(fallback.checkpoint, good.checkpoint);
  EXPECT_EQ(read_bytes(good.checkpoint), bytes);
  fs::remove(newest);
  // Resuming the finished run with its own settings is allowed: nothing left to train.
  WamTrainOptions same = o;
  same.resume = "auto";
  EXPECT_EQ(train_wam(same).steps, 2);
}

TEST_F(WamTrainTest, BadInputFailsWithASentenceAndWritesNothing) {
  auto expect_error = [&](const WamTrainOptions& bad, const std::string& phrase) {
    try {
      train_wam(bad);
      ADD_FAILURE() << "expected an error mentioning '" << phrase << "'";
    } catch (const std::exception& e) {
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(bad.out)) << "a failed run created its folder";
  };
  WamTrainOptions o = options("bad");
  WamTrainOptions missing = o;
  missing.cache = (root / "no-such-cache.safetensors").string();
  expect_error(missing, "no-such-cache");
  WamTrainOptions no_prior = o;
  no_prior.prior = (root / "no-such-prior.safetensors").string();
  expect_error(no_prior, "no-such-prior");
  // A config the cache does not fit (its E_v tokens have 32 channels).
  std::ofstream(root / "channels.json") << R"({"video_channels": 16})";
  WamTrainOptions mismatched = o;
  mismatched.config = (root / "channels.json").string();
  expect_error(mismatched, "channels");
  std::ofstream(root / "broken.json") << R"({"video_width": 48,)";
  WamTrainOptions broken = o;
  broken.config = (root / "broken.json").string();
  expect_error(broken, "broken.json");
  WamTrainOptions unknown = o;
  unknown.lam = "dino";
  expect_error(unknown, "dino");
  WamTrainOptions horizon = o;
  horizon.spec.horizon = 8;
  horizon.spec.execute = 4;
  expect_error(horizon, "horizon");

  // Priors: one of another E_v, and one of this cache fitted on another split.
  VideoPriorOptions po;
  po.steps = 2;
  po.batch = 4;
  po.holdout_fraction = 0.2;
  const FeatureCache other_ev = FeatureCache::load((root / "other_ev.safetensors").string());
  train_video_prior(other_ev, wam_preset("tiny"), po, (root / "prior_other_ev.safetensors").string());
  WamTrainOptions wrong_ev = o;
  wrong_ev.prior = (root / "prior_other_ev.safetensors").string();
  expect_error(wrong_ev, "E_v");
  const FeatureCache cache = FeatureCache::load(o.cache);
  po.split_seed = 9;
  train_video_prior(cache, wam_preset("tiny"), po, (root / "prior_split9.safetensors").string());
  WamTrainOptions wrong_split = o;
  wrong_split.prior = (root / "prior_split9.safetensors").string();
  expect_error(wrong_split, "split");
  // The prior of this split loads, and the run starts from it.
  po.split_seed = 0;
  train_video_prior(cache, wam_preset("tiny"), po, (root / "prior.safetensors").string());
  WamTrainOptions with_prior = o;
  with_prior.out = (root / "with-prior").string();
  with_prior.prior = (root / "prior.safetensors").string();
  with_prior.steps = 1;
  EXPECT_EQ(train_wam(with_prior).steps, 1);
}

TEST_F(WamTrainTest, TinyModelBeatsTheMeanPredictorAndAShuffledContext) {
  // The tiny preset's model and schedule, fewer steps to keep the test short.
  WamTrainOptions o = options("learn");
  o.steps = 150;
  o.batch = -1;
  o.eval_clips = 128;
  o.euler_steps = 10;
  const WamTrainResult r = train_wam(o);
  const WamEval& e = r.eval_end;
  ASSERT_GT(e.clips, 0);
  EXPECT_LT(r.loss_tail, r.loss_head);
  // Untrained, the zero-initialized heads sample the noise itself: no better than the mean.
  EXPECT_GT(r.eval_start.action_mse, 0.9 * r.eval_start.mean_predictor_mse);
  EXPECT_LT(e.action_mse, 0.7 * e.mean_predictor_mse)
      << "model " << e.action_mse << ", mean predictor " << e.mean_predictor_mse;
  EXPECT_LT(e.action_mse, 0.8 * e.action_mse_shuffled_context)
      << "model " << e.action_mse << ", C^t shuffled " << e.action_mse_shuffled_context;
  EXPECT_TRUE(std::isfinite(e.lat) && std::isfinite(e.vid) && std::isfinite(e.act));
}

}  // namespace
