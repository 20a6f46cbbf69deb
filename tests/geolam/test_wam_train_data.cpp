// The world-action model's training data, read from a feature cache of
// synthetic parts (FeatureCache::from_parts): the episode split, the
// standardization (known statistics, padded steps left out, the checkpoint
// round trip), batches (a pure function of (clips, seed, step), the
// flow-matching identities, the clean targets, the no-latent baseline), the
// cache/config checks, and the video prior (L_vid falls, the task embedder
// stays, the file round trip and its checks).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/video_prior.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam_test_helpers.hpp"

namespace {

using geolam::test::bitwise_equal;
using geolam::test::error_of;
using geolam::test::max_abs_diff;

using geolam::CachedEpisode;
using geolam::FeatureCache;
using geolam::FeatureCacheInfo;
using strata::Tensor;

constexpr int64_t kGrid = 2, kCv = 3, kL = 2, kD = 3, kK = 3;

// Per-channel / per-dimension / per-element statistics of the synthetic data.
float video_mean(int64_t c) { return 10.0f * static_cast<float>(c) - 5.0f; }
float video_std(int64_t c) { return 1.0f + static_cast<float>(c); }
float action_mean(int64_t j) { return 5.0f + static_cast<float>(j); }  // far from the hold padding's 0
float action_std(int64_t j) { return 0.5f + 0.25f * static_cast<float>(j); }
float proprio_mean(int64_t j) { return -2.0f + static_cast<float>(j); }
float proprio_std(int64_t j) { return 0.1f + 0.1f * static_cast<float>(j); }
float latent_mean(int64_t e) { return 0.5f * static_cast<float>(e) - 1.0f; }  // e: element of [L, D]
float latent_std(int64_t e) { return 0.2f + 0.1f * static_cast<float>(e); }

FeatureCacheInfo tiny_info(const std::string& ev_hash = "ev-a") {
  FeatureCacheInfo info;
  info.dataset = "synthetic";
  info.dataset_hash = "data-a";
  info.ev_hash = ev_hash;
  info.lam_hash = {{"geolam", "lam-a"}};
  info.k = kK;
  info.grid_h = info.grid_w = kGrid;
  info.channels = kCv;
  info.latent_tokens = kL;
  info.latent_dim = kD;
  return info;
}

// x[i] = mean(i % period) + std(i % period)·N(0, 1)
template <class Mean, class Std>
Tensor<float> gaussian(const strata::Shape& shape, int64_t period, strata::Generator& gen, Mean mean, Std sd) {
  Tensor<float> x = strata::randn<float>(shape, gen);
  for (int64_t i = 0; i < x.numel(); ++i) x.data()[i] = mean(i % period) + sd(i % period) * x.data()[i];
  return x;
}

CachedEpisode robot_episode(int64_t index, int64_t frames, strata::Generator& gen) {
  CachedEpisode e;
  e.index = index;
  e.kind = geolam::EpisodeKind::Robot;
  e.task = static_cast<int>(index % 2);
  e.domain = "id";
  e.video = gaussian({frames, kGrid * kGrid, kCv}, kCv, gen, video_mean, video_std);
  e.actions = gaussian({frames, 4}, 4, gen, action_mean, action_std);
  e.proprio = gaussian({frames, 4}, 4, gen, proprio_mean, proprio_std);
  e.latents["geolam"] = gaussian({frames, kL, kD}, kL * kD, gen, latent_mean, latent_std);
  return e;
}

CachedEpisode human_episode(int64_t index, int64_t frames, strata::Generator& gen) {
  CachedEpisode e;
  e.index = index;
  e.kind = geolam::EpisodeKind::Human;
  e.video = gaussian({frames, kGrid * kGrid, kCv}, kCv, gen, video_mean, video_std);
  return e;
}

// `robot` demos (episodes 0..robot-1) then `human` clips, `frames` frames each.
FeatureCache tiny_cache(int64_t robot, int64_t human, int64_t frames, uint64_t seed = 1,
                        const std::string& ev_hash = "ev-a") {
  strata::Generator gen(seed);
  std::vector<CachedEpisode> eps;
  for (int64_t i = 0; i < robot; ++i) eps.push_back(robot_episode(i, frames, gen));
  for (int64_t i = 0; i < human; ++i) eps.push_back(human_episode(robot + i, frames, gen));
  return FeatureCache::from_parts(tiny_info(ev_hash), std::move(eps));
}

geolam::WamClipSpec tiny_spec() {
  geolam::WamClipSpec s;
  s.k = kK;
  s.horizon = 4;
  s.future_offsets = {1, kK};
  s.execute = 2;
  return s;
}

geolam::WamConfig tiny_config(bool latent = true) {
  geolam::WamConfig c;
  c.video_channels = kCv;
  c.grid_h = c.grid_w = kGrid;
  c.future_frames = 2;
  c.video_width = 16;
  c.action_width = 16;
  c.video_depth = c.action_depth = 1;
  c.video_heads = c.action_heads = 2;
  c.video_head_dim = c.action_head_dim = 8;
  c.latent = latent;
  c.latent_tokens = kL;
  c.latent_dim = kD;
  c.horizon = 4;
  c.mlp_ratio = 2;
  c.freq_dim = 16;
  return c;
}

geolam::WamDataOptions tiny_options(const std::string& lam = "geolam") {
  geolam::WamDataOptions o;
  o.spec = tiny_spec();
  o.lam = lam;
  o.holdout_fraction = 0.25;
  o.split_seed = 3;
  return o;
}

// ---------------------------------------------------------------- split

TEST(WamSplit, ByEpisodeDeterministicWithoutOverlap) {
  const FeatureCache cache = tiny_cache(12, 3, 5);
  const geolam::WamSplit s = geolam::wam_split(cache, 0.25, 3);
  EXPECT_EQ(s.held_out.size(), 3u);
  EXPECT_EQ(s.train.size(), 9u);
  std::set<int64_t> train(s.train.begin(), s.train.end()), held(s.held_out.begin(), s.held_out.end());
  for (int64_t e : s.held_out) EXPECT_FALSE(train.count(e)) << "episode " << e << " on both sides";
  std::set<int64_t> robot = train;
  robot.insert(held.begin(), held.end());
  EXPECT_EQ(robot, (std::set<int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}));
  // The prior: the human clips and the training demos' frames, never a held-out demo.
  std::set<int64_t> want_prior = train;
  for (int64_t e : {12, 13, 14}) want_prior.insert(e);
  EXPECT_EQ(std::set<int64_t>(s.prior.begin(), s.prior.end()), want_prior);
  // Deterministic; another split_seed moves it (the check can fail).
  const geolam::WamSplit again = geolam::wam_split(cache, 0.25, 3);
  EXPECT_EQ(again.train, s.train);
  EXPECT_EQ(again.held_out, s.held_out);
  EXPECT_NE(geolam::wam_split(cache, 0.25, 4).held_out, s.held_out);
  EXPECT_THROW(geolam::wam_split(cache, 1.0, 0), std::invalid_argument);

  // The clip source's clips follow the split: one per frame, none straddling it.
  const geolam::WamClipSource src(cache, tiny_config(), tiny_options());
  EXPECT_EQ(src.split().held_out, s.held_out);
  EXPECT_EQ(src.train().size(), 9u * 5u);
  EXPECT_EQ(src.held_out().size(), 3u * 5u);
  for (const auto& c : src.train()) EXPECT_TRUE(train.count(c.episode));
  for (const auto& c : src.held_out()) EXPECT_TRUE(held.count(c.episode));
}

TEST(WamClips, FrameCountAndTensorOverloadsMatchTheEpisodeOnes) {
  geolam::Episode e;
  e.kind = geolam::EpisodeKind::Robot;
  e.frames = strata::zeros<uint8_t>({7, 2, 2, 3});
  strata::Generator gen(2);
  e.actions = strata::randn<float>({7, 4}, gen);
  e.proprio = strata::zeros<float>({7, 4});
  e.task = strata::tensor<int64_t>({0}, {1});
  const geolam::WamClipSpec spec = tiny_spec();
  for (int64_t t = 0; t < 7; ++t) {
    const geolam::WamClipIndex a = geolam::wam_clip_index(e, 2, t, spec), b = geolam::wam_clip_index(7, 2, t, spec);
    EXPECT_EQ(a.future, b.future);
    EXPECT_EQ(a.latent_end, b.latent_end);
    EXPECT_TRUE(bitwise_equal(geolam::wam_chunk(e, t, spec).actions, geolam::wam_chunk(e.actions, t, spec).actions));
  }
  EXPECT_EQ(geolam::wam_clips(7, 0, spec).size(), 7u);
  EXPECT_THROW(geolam::wam_chunk(strata::zeros<float>({7, 3}), 0, spec), std::invalid_argument);
  EXPECT_THROW(geolam::wam_chunk(e.actions, 7, spec), std::out_of_range);
  // The spec's JSON round trip (video prior options, artifacts).
  geolam::WamClipSpec back;
  nlohmann::json(spec).get_to(back);
  EXPECT_EQ(back, spec);
  EXPECT_THROW(nlohmann::json({{"horizon", 0}}).get<geolam::WamClipSpec>(), std::invalid_argument);
}

// ---------------------------------------------------------------- standardization

TEST(WamStandardization, RecoversKnownStatisticsAndRoundTrips) {
  const FeatureCache cache = tiny_cache(8, 4, 150, 5);
  const geolam::WamClipSource src(cache, tiny_config(), tiny_options());
  const geolam::WamStandardization& st = src.standardization();
  ASSERT_EQ(st.video.mean().shape(), strata::Shape({kCv}));
  ASSERT_EQ(st.latent.mean().shape(), strata::Shape({kL, kD}));
  ASSERT_EQ(st.action.mean().shape(), strata::Shape({4}));
  ASSERT_EQ(st.proprio.mean().shape(), strata::Shape({4}));
  for (int64_t c = 0; c < kCv; ++c) {
    EXPECT_NEAR(st.video.mean().data()[c], video_mean(c), 0.05 * video_std(c));
    EXPECT_NEAR(st.video.std().data()[c], video_std(c), 0.05 * video_std(c));
  }
  for (int64_t j = 0; j < 4; ++j) {
    EXPECT_NEAR(st.action.mean().data()[j], action_mean(j), 0.1 * action_std(j));
    EXPECT_NEAR(st.action.std().data()[j], action_std(j), 0.1 * action_std(j));
    EXPECT_NEAR(st.proprio.mean().data()[j], proprio_mean(j), 0.1 * proprio_std(j));
    EXPECT_NEAR(st.proprio.std().data()[j], proprio_std(j), 0.1 * proprio_std(j));
  }
  for (int64_t e = 0; e < kL * kD; ++e) {
    EXPECT_NEAR(st.latent.mean().data()[e], latent_mean(e), 0.1 * latent_std(e));
    EXPECT_NEAR(st.latent.std().data()[e], latent_std(e), 0.1 * latent_std(e));
  }
  // Standardized data has zero mean and unit spread, and inverts exactly.
  const Tensor<float>& a = cache.episodes()[0].actions;
  const Tensor<float> back = st.action.inverse_transform(st.action.transform(a));
  EXPECT_LT(max_abs_diff(back, a), 1e-5f);
  const Tensor<float>& z = cache.episodes()[1].latents.at("geolam");
  EXPECT_LT(max_abs_diff(st.latent.inverse_transform(st.latent.transform(z)), z), 1e-5f);

  // The checkpoint form: named tensors -> from_tensors is the same map.
  std::map<std::string, Tensor<float>> saved;
  for (const auto& [name, t] : st.named_tensors()) saved[name] = t;
  EXPECT_EQ(saved.size(), 8u);
  const geolam::WamStandardization loaded = geolam::WamStandardization::from_tensors(saved, true, "test");
  EXPECT_TRUE(bitwise_equal(loaded.video.transform(cache.episodes()[0].video), st.video.transform(cache.episodes()[0].video)));
  EXPECT_TRUE(bitwise_equal(loaded.latent.mean(), st.latent.mean()));
  EXPECT_TRUE(bitwise_equal(loaded.action.std(), st.action.std()));
  EXPECT_TRUE(bitwise_equal(loaded.proprio.mean(), st.proprio.mean()));
  // Missing or malformed streams are errors that name them.
  for (const char* key : {"video.mean", "latent.std", "action.std", "proprio.mean"}) {
    std::map<std::string, Tensor<float>> m = saved;
    m.erase(key);
    EXPECT_NE(error_of([&] { geolam::WamStandardization::from_tensors(m, true, "ckpt"); }).find(key), std::string::npos)
        << key;
  }
  std::map<std::string, Tensor<float>> bad = saved;
  bad["action.std"] = strata::zeros<float>({4});
  EXPECT_THROW(geolam::WamStandardization::from_tensors(bad, true, "ckpt"), std::runtime_error);
  bad = saved;
  bad["video.mean"] = strata::zeros<float>({1, kCv});
  EXPECT_THROW(geolam::WamStandardization::from_tensors(bad, true, "ckpt"), std::runtime_error);
  // Latent statistics for a model without latent tokens are refused, as their absence for one with them.
  EXPECT_NE(error_of([&] { geolam::WamStandardization::from_tensors(saved, false, "ckpt"); }).find("latent"),
            std::string::npos);
}

TEST(WamStandardization, PaddedActionStepsAreLeftOutOfTheFit) {
  // Short demos: many clips run past the end and carry hold padding (0 motion).
  const FeatureCache cache = tiny_cache(4, 0, 6, 9);
  geolam::WamDataOptions o = tiny_options();
  o.holdout_fraction = 0;
  const geolam::WamClipSource src(cache, tiny_config(), o);
  const int64_t H = o.spec.horizon;
  // Row r of a T-row demo is in the chunks of anchors max(0, r−H+1) .. r: min(r+1, H) clips.
  double num[4] = {0, 0, 0, 0}, den = 0, pad_num[4] = {0, 0, 0, 0}, pad_den = 0;
  for (const CachedEpisode& e : cache.episodes()) {
    const int64_t T = e.num_frames();
    for (int64_t r = 0; r < T; ++r) {
      const double w = static_cast<double>(std::min<int64_t>(r + 1, H));
      den += w;
      for (int64_t j = 0; j < 4; ++j) num[j] += w * e.actions.data()[r * 4 + j];
    }
    // With the padding counted, each anchor t adds max(0, t+H−T) hold rows (gripper as last commanded).
    for (int64_t t = 0; t < T; ++t) {
      const double pads = static_cast<double>(std::max<int64_t>(0, t + H - T));
      pad_den += pads;
      pad_num[3] += pads * e.actions.data()[(T - 1) * 4 + 3];
    }
  }
  const Tensor<float>& mean = src.standardization().action.mean();
  for (int64_t j = 0; j < 4; ++j) EXPECT_NEAR(mean.data()[j], num[j] / den, 1e-4) << "dimension " << j;
  // Positive control on the motion dimensions (their padding is 0, far from the data's mean).
  for (int64_t j = 0; j < 3; ++j) {
    const double with_padding = (num[j] + pad_num[j]) / (den + pad_den);
    EXPECT_GT(std::abs(mean.data()[j] - with_padding), 0.5) << "the padding would have moved dimension " << j;
  }
}

// ---------------------------------------------------------------- batches

TEST(WamBatch, IsAPureFunctionOfClipsSeedAndStep) {
  const FeatureCache cache = tiny_cache(6, 1, 8);
  const geolam::WamClipSource a(cache, tiny_config(), tiny_options()), b(cache, tiny_config(), tiny_options());
  const std::vector<int64_t> idx{0, 5, 11, 3, 20};
  const geolam::WamBatch x = a.batch(a.train(), idx, 7, 3), y = b.batch(b.train(), idx, 7, 3);
  auto same = [](const geolam::WamBatch& p, const geolam::WamBatch& q) {
    return bitwise_equal(p.inputs.v0, q.inputs.v0) && bitwise_equal(p.inputs.v_plus_s, q.inputs.v_plus_s) &&
           bitwise_equal(p.inputs.s, q.inputs.s) && bitwise_equal(p.inputs.x_lat, q.inputs.x_lat) &&
           bitwise_equal(p.inputs.x_act, q.inputs.x_act) && bitwise_equal(p.inputs.tau, q.inputs.tau) &&
           bitwise_equal(p.inputs.q, q.inputs.q) && bitwise_equal(p.targets.u_vid, q.targets.u_vid) &&
           bitwise_equal(p.targets.u_lat, q.targets.u_lat) && bitwise_equal(p.targets.u_act, q.targets.u_act) &&
           bitwise_equal(p.targets.action_mask, q.targets.action_mask) && bitwise_equal(p.v_plus, q.v_plus) &&
           bitwise_equal(p.targets.x_act, q.targets.x_act) && bitwise_equal(p.targets.x_lat, q.targets.x_lat);
  };
  EXPECT_TRUE(same(x, y));
  EXPECT_TRUE(same(x, a.batch(a.train(), idx, 7, 3)));  // and a second call of the same source
  // Another step or seed is another draw (same clean data).
  const geolam::WamBatch z = a.batch(a.train(), idx, 7, 4), w = a.batch(a.train(), idx, 8, 3);
  EXPECT_FALSE(same(x, z));
  EXPECT_FALSE(same(x, w));
  EXPECT_GT(max_abs_diff(x.inputs.tau, z.inputs.tau), 1e-3f);
  EXPECT_GT(max_abs_diff(x.targets.u_act, z.targets.u_act), 1e-3f);
  EXPECT_TRUE(bitwise_equal(x.v_plus, z.v_plus));
  EXPECT_TRUE(bitwise_equal(x.inputs.v0, z.inputs.v0));
  EXPECT_TRUE(bitwise_equal(x.targets.x_act, z.targets.x_act));
  EXPECT_TRUE(bitwise_equal(x.targets.x_lat, w.targets.x_lat));
  EXPECT_THROW(a.batch(a.train(), {static_cast<int64_t>(a.train().size())}, 7, 3), std::out_of_range);
  EXPECT_THROW(a.batch(a.train(), {}, 7, 3), std::invalid_argument);
}

TEST(WamBatch, InputsAndTargetsFollowTheFlowMatchingPaths) {
  const FeatureCache cache = tiny_cache(5, 0, 7);
  const geolam::WamClipSource src(cache, tiny_config(), tiny_options());
  const geolam::WamStandardization& st = src.standardization();
  const geolam::WamClipSpec spec = tiny_spec();
  const std::vector<int64_t> idx{0, 4, 6, 9, 13, 2};  // includes late anchors (padding, clamped futures)
  const geolam::WamBatch b = src.batch(src.train(), idx, 11, 2);
  const auto B = static_cast<int64_t>(idx.size());
  const int64_t Nv = kGrid * kGrid, T = 2, H = spec.horizon;
  ASSERT_EQ(b.inputs.v0.shape(), strata::Shape({B, Nv, kCv}));
  ASSERT_EQ(b.inputs.v_plus_s.shape(), strata::Shape({B, T, Nv, kCv}));
  ASSERT_EQ(b.inputs.x_lat.shape(), strata::Shape({B, kL, kD}));
  ASSERT_EQ(b.inputs.x_act.shape(), strata::Shape({B, H, 4}));
  ASSERT_EQ(b.targets.action_mask.shape(), strata::Shape({B, H}));
  float s_vs_tau = 0;
  int64_t padded = 0;
  for (int64_t n = 0; n < B; ++n) {
    const geolam::WamClipIndex& c = src.train()[static_cast<std::size_t>(idx[static_cast<std::size_t>(n)])];
    const CachedEpisode& e = cache.episodes()[static_cast<std::size_t>(c.episode)];
    const float s = b.inputs.s.data()[n], tau = b.inputs.tau.data()[n];
    ASSERT_TRUE(s >= 0 && s < 1 && tau >= 0 && tau < 1);
    s_vs_tau = std::max(s_vs_tau, std::abs(s - tau));
    EXPECT_EQ(b.inputs.task.data()[n], e.task);
    // The clean parts, standardized independently here.
    const Tensor<float> v0 = st.video.transform(e.video.slice(0, c.t, c.t + 1)).reshape({Nv, kCv});
    EXPECT_LT(max_abs_diff(b.inputs.v0.slice(0, n, n + 1).reshape({Nv, kCv}), v0), 1e-6f);
    const Tensor<float> q = st.proprio.transform(e.proprio.slice(0, c.t, c.t + 1)).reshape({4});
    EXPECT_LT(max_abs_diff(b.inputs.q.slice(0, n, n + 1).reshape({4}), q), 1e-6f);
    const geolam::WamChunk chunk = geolam::wam_chunk(e.actions, c.t, spec);
    EXPECT_TRUE(bitwise_equal(b.targets.action_mask.slice(0, n, n + 1).reshape({H}), chunk.mask));
    for (int64_t h = 0; h < H; ++h) padded += chunk.mask.data()[h] == 0;
    const Tensor<float> x_act = st.action.transform(chunk.actions);
    const Tensor<float> z = st.latent.transform(e.latents.at("geolam").slice(0, c.t, c.t + 1)).reshape({kL, kD});
    // x_τ = (1 − τ)·x + τ·ε with ε = u + x (u = ε − x): x_τ = x + τ·u, per modality, one τ.
    const Tensor<float> u_act = b.targets.u_act.slice(0, n, n + 1).reshape({H, 4});
    const Tensor<float> u_lat = b.targets.u_lat.slice(0, n, n + 1).reshape({kL, kD});
    EXPECT_LT(max_abs_diff(b.inputs.x_act.slice(0, n, n + 1).reshape({H, 4}), x_act + tau * u_act), 1e-5f);
    EXPECT_LT(max_abs_diff(b.inputs.x_lat.slice(0, n, n + 1).reshape({kL, kD}), z + tau * u_lat), 1e-5f);
    // The video's own time s: V_{+,s} = V_+ + s·u_vid, V_+ the standardized future frames.
    for (int64_t f = 0; f < T; ++f) {
      const int64_t fr = c.future[static_cast<std::size_t>(f)];
      const Tensor<float> vp = st.video.transform(e.video.slice(0, fr, fr + 1)).reshape({Nv, kCv});
      const Tensor<float> got = b.v_plus.slice(0, n, n + 1).slice(1, f, f + 1).reshape({Nv, kCv});
      EXPECT_LT(max_abs_diff(got, vp), 1e-6f);
      const Tensor<float> u = b.targets.u_vid.slice(0, n, n + 1).slice(1, f, f + 1).reshape({Nv, kCv});
      const Tensor<float> xs = b.inputs.v_plus_s.slice(0, n, n + 1).slice(1, f, f + 1).reshape({Nv, kCv});
      EXPECT_LT(max_abs_diff(xs, vp + s * u), 1e-5f);
    }
    // Positive control: the action path at the video's time does not hold.
    if (std::abs(s - tau) > 0.05f) {
      EXPECT_GT(max_abs_diff(b.inputs.x_act.slice(0, n, n + 1).reshape({H, 4}), x_act + s * u_act), 1e-3f);
    }
  }
  EXPECT_GT(s_vs_tau, 0.05f) << "s and tau must be drawn independently";
  EXPECT_GT(padded, 0) << "the batch should include padded steps";
  // The noise is standard normal: ε = u + x over the batch has about zero mean and unit spread.
  const Tensor<float> eps = b.targets.u_vid + b.v_plus;
  double m = 0, v = 0;
  for (int64_t i = 0; i < eps.numel(); ++i) m += eps.data()[i];
  m /= static_cast<double>(eps.numel());
  for (int64_t i = 0; i < eps.numel(); ++i) v += (eps.data()[i] - m) * (eps.data()[i] - m);
  v /= static_cast<double>(eps.numel());
  EXPECT_NEAR(m, 0.0, 0.25);
  EXPECT_NEAR(v, 1.0, 0.3);
}

TEST(WamBatch, CarriesTheCleanStandardizedTargetsItWasNoisedFrom) {
  const FeatureCache cache = tiny_cache(5, 0, 7, 13);
  const geolam::WamClipSource src(cache, tiny_config(), tiny_options());
  const geolam::WamStandardization& st = src.standardization();
  const geolam::WamClipSpec spec = tiny_spec();
  const std::vector<int64_t> idx{3, 0, 12, 6, 1, 9};  // late anchors too: padded rows are part of x^act
  const geolam::WamBatch b = src.batch(src.train(), idx, 5, 17);
  const auto B = static_cast<int64_t>(idx.size());
  const int64_t H = spec.horizon;
  ASSERT_EQ(b.targets.x_act.shape(), strata::Shape({B, H, 4}));
  ASSERT_EQ(b.targets.x_lat.shape(), strata::Shape({B, kL, kD}));
  double noised = 0;
  for (int64_t n = 0; n < B; ++n) {
    const geolam::WamClipIndex& c = src.train()[static_cast<std::size_t>(idx[static_cast<std::size_t>(n)])];
    const CachedEpisode& e = cache.episodes()[static_cast<std::size_t>(c.episode)];
    const float tau = b.inputs.tau.data()[n];
    // x^act: the clip's chunk of cached actions (hold padding included), x^lat: the cache's Z* row t,
    // each standardized here with the source's statistics.
    const Tensor<float> want_act = st.action.transform(geolam::wam_chunk(e.actions, c.t, spec).actions);  // [H, 4]
    const Tensor<float> want_lat =
        st.latent.transform(e.latents.at("geolam").slice(0, c.t, c.t + 1)).reshape({kL, kD});  // [L, D]
    const Tensor<float> x_act = b.targets.x_act.slice(0, n, n + 1).reshape({H, 4});
    const Tensor<float> x_lat = b.targets.x_lat.slice(0, n, n + 1).reshape({kL, kD});
    EXPECT_LT(max_abs_diff(x_act, want_act), 1e-6f) << "clip " << n;
    EXPECT_LT(max_abs_diff(x_lat, want_lat), 1e-6f) << "clip " << n;
    // The coupled flow with them: x_τ = (1 − τ)·x + τ·ε, ε = u + x the drawn noise.
    const Tensor<float> eps_act = b.targets.u_act.slice(0, n, n + 1).reshape({H, 4}) + x_act;
    const Tensor<float> eps_lat = b.targets.u_lat.slice(0, n, n + 1).reshape({kL, kD}) + x_lat;
    const Tensor<float> xt_act = b.inputs.x_act.slice(0, n, n + 1).reshape({H, 4});
    const Tensor<float> xt_lat = b.inputs.x_lat.slice(0, n, n + 1).reshape({kL, kD});
    EXPECT_LT(max_abs_diff(xt_act, (1.0f - tau) * x_act + tau * eps_act), 1e-5f) << "clip " << n;
    EXPECT_LT(max_abs_diff(xt_lat, (1.0f - tau) * x_lat + tau * eps_lat), 1e-5f) << "clip " << n;
    noised = std::max({noised, max_abs_diff(xt_act, x_act), max_abs_diff(xt_lat, x_lat)});
  }
  // Positive control: the noised inputs are not the clean targets.
  EXPECT_GT(noised, 1e-2f);
  // Another clip's Z* is not this clip's target (the comparison above can fail).
  const geolam::WamClipIndex& c0 = src.train()[static_cast<std::size_t>(idx[0])];
  const geolam::WamClipIndex& c1 = src.train()[static_cast<std::size_t>(idx[1])];
  const Tensor<float> other = st.latent.transform(
      cache.episodes()[static_cast<std::size_t>(c1.episode)].latents.at("geolam").slice(0, c1.t, c1.t + 1));
  ASSERT_FALSE(c0.episode == c1.episode && c0.t == c1.t);
  EXPECT_GT(max_abs_diff(b.targets.x_lat.slice(0, 0, 1).reshape({kL, kD}), other.reshape({kL, kD})), 1e-3f);
}

TEST(WamBatch, TheBaselineHasNoLatentPartsAndSharesTheOtherDraws) {
  const FeatureCache cache = tiny_cache(5, 0, 7);
  const geolam::WamClipSource ours(cache, tiny_config(true), tiny_options("geolam"));
  const geolam::WamClipSource base(cache, tiny_config(false), tiny_options(""));
  EXPECT_FALSE(base.standardization().latent.fitted());
  for (const auto& [name, t] : base.standardization().named_tensors())
    EXPECT_EQ(name.rfind("latent.", 0), std::string::npos) << name;
  EXPECT_EQ(base.standardization().named_tensors().size(), 6u);
  const std::vector<int64_t> idx{1, 2, 8};
  const geolam::WamBatch b = base.batch(base.train(), idx, 4, 9), o = ours.batch(ours.train(), idx, 4, 9);
  EXPECT_FALSE(b.inputs.x_lat.defined());
  EXPECT_FALSE(b.targets.u_lat.defined());
  EXPECT_FALSE(b.targets.x_lat.defined());
  EXPECT_TRUE(o.inputs.x_lat.defined());
  EXPECT_TRUE(o.targets.x_lat.defined());
  // Paired rows: the same clips, times and action/video noise with or without latent tokens.
  EXPECT_TRUE(bitwise_equal(b.inputs.s, o.inputs.s));
  EXPECT_TRUE(bitwise_equal(b.inputs.tau, o.inputs.tau));
  EXPECT_TRUE(bitwise_equal(b.inputs.x_act, o.inputs.x_act));
  EXPECT_TRUE(bitwise_equal(b.targets.x_act, o.targets.x_act));
  EXPECT_TRUE(bitwise_equal(b.targets.u_vid, o.targets.u_vid));
  // The batch drives the model and its loss.
  strata::Generator gen(1);
  geolam::WorldActionModel<float> model(tiny_config(false), gen);
  const geolam::WamPrediction<float> p = model.forward(b.inputs);
  const geolam::WamLosses<float> l = geolam::wam_loss(model.config(), p.u_vid, p.u_lat, p.u_act, b.targets);
  EXPECT_TRUE(std::isfinite(l.total.item()));
  EXPECT_FALSE(l.lat.defined());
}

// ---------------------------------------------------------------- checks

TEST(WamClipSource, RejectsACacheThatDoesNotFitTheModel) {
  const FeatureCache cache = tiny_cache(3, 1, 6);
  auto expect_error = [&](const geolam::WamConfig& cfg, const geolam::WamDataOptions& o, const std::string& says) {
    const std::string msg = error_of([&] { (void)geolam::WamClipSource(cache, cfg, o); });
    EXPECT_NE(msg.find(says), std::string::npos) << "expected '" << says << "' in: " << msg;
  };
  EXPECT_EQ(error_of([&] { (void)geolam::WamClipSource(cache, tiny_config(), tiny_options()); }), "");
  geolam::WamConfig c = tiny_config();
  c.grid_h = 1;
  expect_error(c, tiny_options(), "grid");
  c = tiny_config();
  c.video_channels = 4;
  expect_error(c, tiny_options(), "video_channels");
  c = tiny_config();
  c.latent_tokens = 3;
  expect_error(c, tiny_options(), "latent_tokens");
  c = tiny_config();
  c.latent_dim = 2;
  expect_error(c, tiny_options(), "latent_dim");
  c = tiny_config();
  c.horizon = 5;
  expect_error(c, tiny_options(), "horizon");
  c = tiny_config();
  c.future_frames = 3;
  expect_error(c, tiny_options(), "future_frames");
  c = tiny_config();
  c.num_tasks = 1;  // the cache's demos have tasks 0 and 1
  expect_error(c, tiny_options(), "num_tasks");
  geolam::WamDataOptions o = tiny_options();
  o.spec.k = kK + 1;
  expect_error(tiny_config(), o, "k = 3");
  // The LAM: named but absent (the message lists what the cache holds), or inconsistent with config.latent.
  expect_error(tiny_config(), tiny_options("pixel"), "'geolam'");
  expect_error(tiny_config(), tiny_options(""), "no LAM was named");
  expect_error(tiny_config(false), tiny_options("geolam"), "latent = false");
  // No robot demonstrations at all.
  const FeatureCache humans = tiny_cache(0, 3, 6);
  const std::string msg = error_of([&] { (void)geolam::WamClipSource(humans, tiny_config(), tiny_options()); });
  EXPECT_NE(msg.find("no robot demonstrations"), std::string::npos) << msg;
}

// ---------------------------------------------------------------- video prior

// Smooth per-token trajectories (the future is predictable from the anchor
// and the noisy future), so a few hundred steps of a tiny DiT learn something.
FeatureCache moving_cache(const std::string& ev_hash = "ev-a") {
  strata::Generator gen(21);
  std::vector<CachedEpisode> eps;
  const int64_t frames = 12, Nv = kGrid * kGrid;
  for (int64_t i = 0; i < 6; ++i) {
    CachedEpisode e = i < 3 ? robot_episode(i, frames, gen) : human_episode(i, frames, gen);
    const Tensor<float> phase = strata::rand<float>({Nv, kCv}, gen);
    for (int64_t t = 0; t < frames; ++t)
      for (int64_t j = 0; j < Nv * kCv; ++j)
        e.video.data()[(t * Nv * kCv) + j] = std::sin(0.4f * static_cast<float>(t) + 6.28f * phase.data()[j]);
    eps.push_back(std::move(e));
  }
  return FeatureCache::from_parts(tiny_info(ev_hash), std::move(eps));
}

geolam::VideoPriorOptions prior_options() {
  geolam::VideoPriorOptions o;
  o.steps = 300;  // about a second; L_vid on fixed batches then falls to about half
  o.batch = 16;
  o.lr = 1e-2;
  o.warmup = 10;
  o.seed = 2;
  o.holdout_fraction = 0.34;
  o.spec = tiny_spec();
  return o;
}

double mean_loss(const geolam::VideoDiT<float>& video, const geolam::VideoPriorData& data, int64_t batches) {
  strata::NoGradGuard no_grad;
  double s = 0;
  for (int64_t k = 0; k < batches; ++k) s += geolam::video_prior_loss(video, data.batch(k)).item();
  return s / static_cast<double>(batches);
}

TEST(VideoPrior, TrainingLowersLvidAndLeavesTheTaskEmbedder) {
  const FeatureCache cache = moving_cache();
  const geolam::WamConfig cfg = tiny_config();
  const geolam::VideoPriorOptions o = prior_options();
  const auto path = geolam::test::temp_path("wam-train-data", "prior.safetensors");
  int64_t calls = 0;
  const geolam::VideoPriorResult r =
      geolam::train_video_prior(cache, cfg, o, path.string(), [&](int64_t, double) { ++calls; });
  EXPECT_EQ(calls, o.steps);
  EXPECT_EQ(r.steps, o.steps);
  EXPECT_LT(r.loss_tail, r.loss_head);

  // The prior's data: every frame of the prior episodes, none of a held-out demo.
  const geolam::VideoPriorData data(cache, cfg, o);
  EXPECT_EQ(data.split().held_out.size(), 1u);
  EXPECT_EQ(data.clips().size(), 5u * 12u);
  for (const auto& c : data.clips()) EXPECT_NE(c.episode, data.split().held_out[0]);

  // On the same batches, the trained weights beat the initialization clearly.
  const auto init = geolam::video_prior_init(cfg, o.seed);
  strata::Generator gen(99);
  geolam::VideoDiT<float> trained(cfg, gen);
  const strata::io::Metadata meta = geolam::load_video_prior(path.string(), trained, cache);
  EXPECT_EQ(meta.at("ev_hash"), "ev-a");
  EXPECT_EQ(meta.at("cache_hash"), cache.hash());
  const double before = mean_loss(*init, data, 8), after = mean_loss(trained, data, 8);
  EXPECT_LT(after, 0.8 * before) << "L_vid " << before << " -> " << after;

  // ℓ is not updated by the prior; everything else is (the positive control).
  EXPECT_TRUE(bitwise_equal(trained.task_embedder->weight, init->task_embedder->weight));
  EXPECT_GT(max_abs_diff(trained.patch_embed->weight, init->patch_embed->weight), 1e-4f);
  std::filesystem::remove(path);
}

TEST(VideoPrior, FileRoundTripAndStrictChecks) {
  const FeatureCache cache = moving_cache();
  const geolam::WamConfig cfg = tiny_config();
  const geolam::VideoPriorOptions o = prior_options();
  const geolam::VideoPriorData data(cache, cfg, o);
  strata::Generator gen(5);
  geolam::VideoDiT<float> src(cfg, gen);
  geolam::randomize_zero_init(src, gen, 0.2);
  const auto path = geolam::test::temp_path("wam-train-data", "roundtrip.safetensors");
  geolam::save_video_prior(path.string(), src, data.video(), cache.info().ev_hash, cache.hash(), o);

  // Loaded weights equal the saved ones, bit for bit; statistics and options come back.
  strata::Generator other(6);
  geolam::VideoDiT<float> dst(cfg, other);
  const geolam::VideoPriorFile f = geolam::load_video_prior_file(path.string(), dst, cache);
  const auto a = src.state_dict(), b = dst.state_dict();
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(bitwise_equal(a[i].second, b[i].second)) << a[i].first;
  EXPECT_TRUE(bitwise_equal(f.video.mean(), data.video().mean()));
  EXPECT_TRUE(bitwise_equal(f.video.std(), data.video().std()));
  EXPECT_EQ(f.options.spec, o.spec);
  EXPECT_EQ(f.config, cfg);

  // Only the Video DiT's fields must agree: another action width loads...
  geolam::WamConfig act = cfg;
  act.action_width = 24;
  geolam::VideoDiT<float> ok(act, other);
  EXPECT_NO_THROW(geolam::load_video_prior(path.string(), ok, cache));
  // ...another video width or grid does not, and says which field.
  for (auto edit : {+[](geolam::WamConfig& c) { c.video_width = 24; },
                    +[](geolam::WamConfig& c) { c.num_tasks = 3; }}) {
    geolam::WamConfig bad = cfg;
    edit(bad);
    geolam::VideoDiT<float> m(bad, other);
    const std::string msg = error_of([&] { geolam::load_video_prior(path.string(), m, cache); });
    EXPECT_NE(msg.find(bad.video_width != cfg.video_width ? "video_width" : "num_tasks"), std::string::npos) << msg;
  }
  // A cache of another E_v: its tokens mean something else.
  const FeatureCache other_ev = moving_cache("ev-b");
  const std::string msg = error_of([&] { geolam::load_video_prior(path.string(), dst, other_ev); });
  EXPECT_NE(msg.find("E_v"), std::string::npos) << msg;
  EXPECT_NE(msg.find("ev-b"), std::string::npos) << msg;
  // Another kind of file.
  geolam::module_file::save(path.string(), src.state_dict(), {}, {{"format", "geolam-wam"}, {"format_version", "1"}});
  EXPECT_NE(error_of([&] { geolam::load_video_prior(path.string(), dst, cache); }).find("geolam-video-prior"),
            std::string::npos);
  std::filesystem::remove(path);
}

}  // namespace

TEST(VideoPrior, PresetStepCounts) {
  EXPECT_EQ(geolam::video_prior_preset_steps("tiny"), geolam::VideoPriorOptions{}.steps);
  EXPECT_EQ(geolam::video_prior_preset_steps("small"), 1000);
  EXPECT_THROW(geolam::video_prior_preset_steps("large"), std::invalid_argument);
}
