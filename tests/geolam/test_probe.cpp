// The small LARYBench of GeoLAM (examples/geolam/probe/): labels, the probe
// dataset, the regression / attentive / linear probes, the mean floor and the
// results table.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <set>
#include <string>
#include <unistd.h>
#include <vector>

#include "geolam/data/dataset.hpp"
#include "geolam/data/manifest.hpp"
#include "geolam/probe/attentive_probe.hpp"
#include "geolam/probe/linear_probe.hpp"
#include "geolam/probe/mean_predictor.hpp"
#include "geolam/probe/probe_data.hpp"
#include "geolam/probe/probe_labels.hpp"
#include "geolam/probe/probe_results.hpp"
#include "geolam/probe/probe_suite.hpp"
#include "geolam/probe/regression_probe.hpp"
#include "geolam/data/standardizer.hpp"
#include "geolam/probe/probe_metrics.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/robot.hpp"
#include "geolam_test_helpers.hpp"

namespace {

using geolam::test::TempDir;

namespace fs = std::filesystem;
using strata::Shape;
using strata::Tensor;

const geolam::RobotEpisode& robot_run() {
  static const geolam::RobotEpisode ep = [] {
    geolam::RobotEpisodeConfig c;
    c.max_steps = 40;
    return geolam::run_expert_episode(c, 5);
  }();
  return ep;
}

const geolam::HumanClip& human_run() {
  static const geolam::HumanClip clip = [] {
    geolam::HumanClipConfig c;
    c.frames = 30;
    c.p_camera_pan = 1.0;  // a moving camera, so camera and world frames differ
    return geolam::make_human_clip(c, 11);
  }();
  return clip;
}

// ---------------------------------------------------------------- labels

TEST(ProbeLabels, RobotDisplacementGripperAndPhaseByHand) {
  const geolam::RobotEpisode& run = robot_run();
  const geolam::Episode e = geolam::to_episode(run, 8, 8);
  const int64_t t = 3, k = 10;
  const geolam::ProbeLabel l = geolam::robot_probe_label(e, t, k);
  ASSERT_EQ(l.target.size(), 4u);
  // The displacement is the sum of the applied end-effector deltas.
  geolam::Vec3 sum = geolam::Vec3::Zero();
  for (int64_t s = t; s < t + k; ++s) sum += run.applied[static_cast<std::size_t>(s)];
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(l.target[static_cast<std::size_t>(i)], sum[i], 1e-5);
  EXPECT_NEAR(l.target[3], run.proprio[t + k][3] - run.proprio[t][3], 1e-6);
  // Majority phase, ties to the earliest.
  std::vector<int> count(geolam::kRobotPhases, 0);
  for (int64_t s = t; s < t + k; ++s) ++count[static_cast<int>(run.phases[static_cast<std::size_t>(s)])];
  int best = static_cast<int>(run.phases[t]);
  for (int64_t s = t; s < t + k; ++s) {
    const int p = static_cast<int>(run.phases[static_cast<std::size_t>(s)]);
    if (count[p] > count[best]) best = p;
  }
  EXPECT_EQ(l.motion, best);
  EXPECT_GT(std::abs(sum.norm()), 1e-3);  // the interval really moves
}

TEST(ProbeLabels, HumanCameraFrameDisplacementAndRotationByHand) {
  const geolam::HumanClip& clip = human_run();
  const geolam::HumanRecord& r = clip.record;
  const int64_t t = 4, k = 15;
  const geolam::ProbeLabel l = geolam::human_probe_label(r, t, k);
  ASSERT_EQ(l.target.size(), 6u);
  const geolam::Mat3 Rc = r.camera_rotation[t];
  const geolam::Vec3 d = Rc.transpose() * (r.hand_position[t + k] - r.hand_position[t]);
  const Eigen::AngleAxisd aa(r.hand_rotation[t + k] * r.hand_rotation[t].transpose());
  const geolam::Vec3 rot = Rc.transpose() * (aa.angle() * aa.axis());
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(l.target[static_cast<std::size_t>(i)], d[i], 1e-9);
    EXPECT_NEAR(l.target[static_cast<std::size_t>(3 + i)], rot[i], 1e-9);
  }
  EXPECT_EQ(l.motion, static_cast<int64_t>(geolam::interval_label(r, t, k).motion));

  // From the episode file's float arrays: the same label to float precision.
  const geolam::Episode e = geolam::to_episode(clip, 8, 8);
  const geolam::ProbeLabel lf = geolam::human_probe_label(e, t, k);
  for (std::size_t i = 0; i < 6; ++i) EXPECT_NEAR(lf.target[i], l.target[i], 1e-5);
  EXPECT_EQ(lf.motion, l.motion);
  EXPECT_THROW(geolam::human_probe_label(geolam::to_episode(robot_run(), 8, 8), 0, 5), geolam::EpisodeError);
}

// ---------------------------------------------------------------- probe dataset

TEST(ProbeData, BuildsCodesAndLabelsFromADatasetFolder) {
  TempDir dir("probe");
  geolam::Manifest m;
  m.width = m.height = 8;
  std::vector<geolam::Episode> eps = {geolam::to_episode(robot_run(), 8, 8), geolam::to_episode(human_run(), 8, 8)};
  for (std::size_t i = 0; i < eps.size(); ++i) {
    const std::string f = geolam::episode_file_name(static_cast<int64_t>(i));
    geolam::save_episode((fs::path(dir.str()) / f).string(), eps[i]);
    m.episodes.push_back(geolam::manifest_entry(eps[i], f));
  }
  geolam::write_manifest(dir.str(), m);
  const geolam::Dataset ds(dir.str());
  // A stand-in encoder: code token j holds the mean of channel (j % 3) of I^{t+k} − I^t.
  int calls = 0;
  const geolam::CodeEncoder enc = [&](const Tensor<float>& a, const Tensor<float>& b) {
    ++calls;
    EXPECT_EQ(a.shape(), (Shape{a.size(0), 3, 8, 8}));
    const Tensor<float> d = strata::mean(b - a, strata::Axes{2, 3});  // [B, 3]
    Tensor<float> code({a.size(0), 4, 32});
    for (int64_t i = 0; i < a.size(0); ++i)
      for (int64_t j = 0; j < 4; ++j)
        for (int64_t c = 0; c < 32; ++c) code.data()[(i * 4 + j) * 32 + c] = d.data()[i * 3 + j % 3];
    return code;
  };
  geolam::ProbeDataOptions o;
  o.clips_per_episode = 9;
  o.batch = 4;
  const geolam::ProbeData data = geolam::build_probe_data(ds, enc, o);
  EXPECT_EQ(calls, 6);  // 3 batches per episode
  ASSERT_EQ(data.robot.size(), 9);
  ASSERT_EQ(data.human.size(), 9);
  EXPECT_EQ(data.robot.codes.shape(), (Shape{9, 4, 32}));
  EXPECT_EQ(data.robot.targets.shape(), (Shape{9, 4}));
  EXPECT_EQ(data.human.targets.shape(), (Shape{9, 6}));
  for (int64_t i = 0; i < 9; ++i) {
    const geolam::Clip& c = data.robot.clips[static_cast<std::size_t>(i)];
    EXPECT_EQ(c.episode, 0);
    const geolam::ProbeLabel l = geolam::robot_probe_label(eps[0], c.t, c.k);
    for (int64_t j = 0; j < 4; ++j) EXPECT_FLOAT_EQ(data.robot.targets.at({i, j}), static_cast<float>(l.target[j]));
    EXPECT_EQ(data.robot.classes.data()[i], l.motion);
    const Tensor<float> a = geolam::to_images(eps[0].frames.select(0, c.t));
    const Tensor<float> b = geolam::to_images(eps[0].frames.select(0, c.t + c.k));
    EXPECT_NEAR(data.robot.codes.at({i, 1, 5}), strata::mean(b.select(1, 1) - a.select(1, 1)).item(), 1e-6);
  }
  // Same seed, same clips.
  const geolam::ProbeData again = geolam::build_probe_data(ds, enc, o);
  EXPECT_EQ(again.human.codes.to_vector(), data.human.codes.to_vector());
}

// n_episodes × per clips with standard-normal codes [N, 4, 32].
geolam::ProbeSamples noise_samples(int64_t n_episodes, int64_t per, uint64_t seed) {
  geolam::ProbeSamples s;
  strata::Generator gen(seed);
  const int64_t n = n_episodes * per;
  s.codes = strata::randn<float>({n, 4, 32}, gen);
  s.targets = strata::zeros<float>({n, 1});
  s.classes = strata::zeros<int64_t>({n});
  for (int64_t i = 0; i < n; ++i) s.clips.push_back({i % 7, 5, i / per});
  return s;
}

TEST(ProbeData, SplitByEpisodeKeepsEpisodesWhole) {
  const geolam::ProbeSamples s = noise_samples(8, 5, 1);
  const auto [train, val] = geolam::split_by_episode(s, 0.25, 3);
  EXPECT_EQ(train.size() + val.size(), s.size());
  EXPECT_EQ(val.size(), 10);  // 2 of 8 episodes
  std::set<int64_t> te, ve;
  for (const auto& c : train.clips) te.insert(c.episode);
  for (const auto& c : val.clips) ve.insert(c.episode);
  for (int64_t e : ve) EXPECT_EQ(te.count(e), 0u);
  // Rows travel with their clips.
  EXPECT_EQ(val.codes.at({0, 2, 3}), s.codes.at({val.clips[0].episode * 5, 2, 3}));
  EXPECT_THROW(geolam::split_by_episode(noise_samples(1, 5, 1), 0.25, 3), std::invalid_argument);
}

// ---------------------------------------------------------------- standardization and the floor

TEST(Standardizer, UsesTrainingStatisticsOnly) {
  const Tensor<float> train = strata::from_vector<float>({1, 10, 3, 10, 5, 10}, Shape{3, 2});  // column 2 constant
  const geolam::Standardizer<float> s = geolam::Standardizer<float>::fit(train);
  EXPECT_FLOAT_EQ(s.mean().data()[0], 3.0f);
  EXPECT_NEAR(s.std().data()[0], std::sqrt(8.0 / 3.0), 1e-6);
  EXPECT_FLOAT_EQ(s.std().data()[1], 1.0f);
  const Tensor<float> val = strata::from_vector<float>({7, 12}, Shape{1, 2});
  const Tensor<float> z = s.transform(val);
  EXPECT_NEAR(z.at({0, 0}), 4.0 / std::sqrt(8.0 / 3.0), 1e-6);  // not 0, as the val split's own mean would give
  EXPECT_FLOAT_EQ(z.at({0, 1}), 2.0f);
  EXPECT_THROW(s.transform(strata::zeros<float>({2, 3})), std::invalid_argument);
}

TEST(MeanPredictor, GivesExactlyTheVarianceRatio) {
  strata::Generator gen(4);
  const Tensor<float> train = strata::randn<float>({200, 3}, gen);
  const Tensor<float> val = strata::randn<float>({50, 3}, gen) * 2.0f + 0.5f;
  const geolam::Standardizer<float> st = geolam::Standardizer<float>::fit(train), sv = geolam::Standardizer<float>::fit(val);
  double expect = 0;
  for (int j = 0; j < 3; ++j) {
    const double shift = sv.mean().data()[j] - st.mean().data()[j];
    expect += (sv.std().data()[j] * sv.std().data()[j] + shift * shift) / (st.std().data()[j] * st.std().data()[j]) / 3.0;
  }
  EXPECT_NEAR(geolam::mean_predictor_mse(train, val), expect, 1e-5 * expect);
  // On the training split itself: exactly 1.
  EXPECT_NEAR(geolam::mean_predictor_mse(train, train), 1.0, 1e-5);

  const Tensor<int64_t> tc = strata::from_vector<int64_t>({2, 2, 1, 0, 2}, Shape{5});
  const Tensor<int64_t> vc = strata::from_vector<int64_t>({2, 1, 2, 2}, Shape{4});
  EXPECT_EQ(geolam::majority_class(tc, 3), 2);
  EXPECT_DOUBLE_EQ(geolam::majority_accuracy(tc, vc, 3), 0.75);
}

// ---------------------------------------------------------------- regression probe

struct Planted {
  Tensor<float> codes, targets;  // [N, 4, 32], [N, 3]
};

// Targets = a random linear map of 6 code entries + a saturating term of 3 others (no noise).
Planted planted(int64_t n, uint64_t seed, bool independent) {
  strata::Generator gen(seed), wgen(99);
  Planted p;
  p.codes = strata::randn<float>({n, 4, 32}, gen);
  const Tensor<float> w = strata::randn<float>({6, 3}, wgen);
  const Tensor<float> src = independent ? strata::randn<float>({n, 4, 32}, gen) : p.codes;
  p.targets = Tensor<float>({n, 3});
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < 3; ++j) {
      const float* z = src.data() + i * 128;
      double y = 0;
      for (int64_t k = 0; k < 6; ++k) y += w.at({k, j}) * z[k * 20];
      y += 1.5 * std::tanh(2.0 * z[41 + j]);
      p.targets.data()[i * 3 + j] = static_cast<float>(10.0 * y + 3.0);  // unstandardized on purpose
    }
  return p;
}

geolam::RegressionProbeOptions fast_regression() {
  geolam::RegressionProbeOptions o;
  o.hidden = 32;
  o.fit.steps = 400;
  o.fit.batch = 64;
  o.fit.lr = 3e-2;
  return o;
}

TEST(RegressionProbe, RecoversAPlantedLinearPlusNonlinearMap) {
  const Planted tr = planted(1200, 1, false), va = planted(300, 2, false);
  const geolam::RegressionProbeResult r = geolam::fit_regression_probe(tr.codes, tr.targets, va.codes, va.targets,
                                                                       fast_regression());
  EXPECT_LT(r.val_mse, 0.2) << "train " << r.train_mse;
  ASSERT_EQ(r.val_mse_per_dim.size(), 3u);
}

TEST(RegressionProbe, GivesAboutOneOnCodesIndependentOfTheTargets) {
  const Planted tr = planted(1200, 1, true), va = planted(300, 2, true);
  const geolam::RegressionProbeResult r = geolam::fit_regression_probe(tr.codes, tr.targets, va.codes, va.targets,
                                                                       fast_regression());
  // Early stopping keeps it at the floor instead of fitting the training split's noise.
  EXPECT_GT(r.val_mse, 0.9);
  EXPECT_LT(r.val_mse, 1.15);
  EXPECT_NEAR(r.val_mse, geolam::mean_predictor_mse(tr.targets, va.targets), 0.1);
}

// ---------------------------------------------------------------- classification probe

// Standard-normal codes; class c adds 1.5 to entries [4c, 4c + 4) of every token, unless noise_only.
void classed(int64_t n, uint64_t seed, bool noise_only, Tensor<float>* codes, Tensor<int64_t>* classes) {
  strata::Generator gen(seed);
  *codes = strata::randn<float>({n, 4, 32}, gen);
  *classes = Tensor<int64_t>({n});
  for (int64_t i = 0; i < n; ++i) {
    const auto c = static_cast<int64_t>(gen.uniform_at(1000, static_cast<uint64_t>(i)) * 5) % 5;
    classes->data()[i] = c;
    if (noise_only) continue;
    for (int64_t m = 0; m < 4; ++m)
      for (int64_t e = 0; e < 4; ++e) codes->data()[(i * 4 + m) * 32 + 4 * c + e] += 1.5f;
  }
}

geolam::AttentiveProbeOptions fast_classifier() {
  geolam::AttentiveProbeOptions o;
  o.hidden = 16;
  o.fit.steps = 100;
  o.fit.batch = 64;
  o.fit.lr = 1e-2;
  return o;
}

TEST(AttentiveProbe, HighAccuracyOnSeparableCodesChanceOnNoise) {
  Tensor<float> xt, xv;
  Tensor<int64_t> ct, cv;
  classed(800, 1, false, &xt, &ct);
  classed(300, 2, false, &xv, &cv);
  const geolam::ClassificationResult good = geolam::fit_attentive_probe(xt, ct, xv, cv, 5, fast_classifier());
  EXPECT_GT(good.val_accuracy, 0.9);
  classed(800, 1, true, &xt, &ct);
  classed(300, 2, true, &xv, &cv);
  const geolam::ClassificationResult chance = geolam::fit_attentive_probe(xt, ct, xv, cv, 5, fast_classifier());
  EXPECT_LT(chance.val_accuracy, 0.2 + 0.12);
  EXPECT_GT(chance.val_accuracy, 0.2 - 0.12);
}

TEST(AttentiveProbe, Top1CountsFirstMaximum) {
  const Tensor<float> logits = strata::from_vector<float>({1, 3, 3, 0, 0, -1}, Shape{2, 3});
  EXPECT_DOUBLE_EQ(geolam::top1_accuracy(logits, strata::from_vector<int64_t>({1, 0}, Shape{2})), 1.0);
  EXPECT_DOUBLE_EQ(geolam::top1_accuracy(logits, strata::from_vector<int64_t>({2, 1}, Shape{2})), 0.0);
}

// ---------------------------------------------------------------- linear probe

TEST(LinearProbe, LbfgsMatchesTheClosedFormLeastSquares) {
  strata::Generator gen(8);
  const int64_t n = 150;
  const Tensor<float> codes = strata::randn<float>({n, 2, 5}, gen);
  const Tensor<float> w = strata::randn<float>({10, 3}, gen);
  const Tensor<float> y = strata::matmul(codes.reshape({n, 10}), w) + strata::randn<float>({n, 3}, gen) * 0.3f + 1.0f;
  geolam::LinearProbeOptions o;
  o.ridge = 1e-3;
  const geolam::LinearProbeResult r = geolam::fit_linear_probe(codes, y, codes, y, o);
  // Closed form on the same standardized data: (XᵀX + ridge·N·D·I) W = XᵀY, b = 0 (both centred).
  const auto xs = geolam::Standardizer<float>::fit(codes.reshape({n, 10})).transform(codes.reshape({n, 10})).to<double>();
  const auto ys = geolam::Standardizer<float>::fit(y).transform(y).to<double>();
  const Eigen::MatrixXd X = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(xs.data(), n, 10);
  const Eigen::MatrixXd Y = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(ys.data(), n, 3);
  const Eigen::MatrixXd A = X.transpose() * X + o.ridge * static_cast<double>(n * 3) * Eigen::MatrixXd::Identity(10, 10);
  const Eigen::MatrixXd W = A.ldlt().solve(X.transpose() * Y);
  for (int64_t i = 0; i < 10; ++i)
    for (int64_t j = 0; j < 3; ++j) EXPECT_NEAR(r.weight.at({i, j}), W(i, j), 1e-5) << r.reason;
  for (int64_t j = 0; j < 3; ++j) EXPECT_NEAR(r.bias.data()[j], 0.0, 1e-6);
  const double mse = (X * W - Y).squaredNorm() / static_cast<double>(n * 3);
  EXPECT_NEAR(r.val_mse, mse, 1e-7);
  EXPECT_LT(r.val_mse, 0.1);
}

// ---------------------------------------------------------------- suite and table

TEST(ProbeSuite, MeanPredictorRowMatchesTheFloorOnTheSameSplit) {
  geolam::ProbeData data;
  data.robot = noise_samples(6, 20, 2);
  strata::Generator gen(3);
  data.robot.targets = strata::randn<float>({120, 4}, gen);
  data.robot.classes = strata::randint<int64_t>(0, 3, {120}, gen);
  data.robot.num_classes = 3;
  geolam::ProbeSuiteOptions o;
  const geolam::ProbeResults r = geolam::run_mean_predictor(data, o, 7);
  const auto [tr, va] = geolam::split_by_episode(data.robot, o.val_fraction, 7);
  EXPECT_DOUBLE_EQ(r.robot_mse, geolam::mean_predictor_mse(tr.targets, va.targets));
  EXPECT_DOUBLE_EQ(r.robot_linear_mse, r.robot_mse);  // the floor of the linear probe too
  EXPECT_EQ(r.robot_train, tr.size());
  o.linear_probe = false;
  EXPECT_TRUE(std::isnan(geolam::run_mean_predictor(data, o, 7).robot_linear_mse));
  EXPECT_TRUE(std::isnan(r.human_mse));  // no human clips
  EXPECT_TRUE(std::isnan(r.avg_accuracy));
}

TEST(ProbeResults, MarkdownTableShowsMeanAndSpreadPerRow) {
  geolam::ProbeResults a, b;
  a.robot_mse = 0.25;
  b.robot_mse = 0.35;
  a.human_accuracy = 0.5;
  b.human_accuracy = 0.7;
  const std::vector<geolam::ResultRow> rows = {{"full GeoLAM", {a, b}}, {"mean predictor", {a}}};
  const std::string md = geolam::markdown_table(rows);
  const std::string expect =
      "| Variant | Robot MSE ↓ | Human MSE ↓ | Robot linear MSE ↓ | Human linear MSE ↓ | Human acc. % ↑ | Robot acc. % ↑ | "
      "Avg acc. % ↑ | Seeds |\n"
      "|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
      "| full GeoLAM | 0.300 ± 0.071 | – | – | – | 60.0 ± 14.1 | – | – | 2 |\n"
      "| mean predictor | 0.250 | – | – | – | 50.0 | – | – | 1 |\n";
  EXPECT_EQ(md, expect);
  // JSON round trip keeps numbers and NaN-as-null.
  const geolam::ProbeResults back = geolam::probe_results_from_json(geolam::to_json(b));
  EXPECT_DOUBLE_EQ(back.robot_mse, 0.35);
  EXPECT_TRUE(std::isnan(back.human_mse));
}

}  // namespace
