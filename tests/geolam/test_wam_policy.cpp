// Deployment of the world-action model (paper: "At inference, only the current
// observation is encoded") and the closed-loop comparison: the policy from a
// folder holding only the WAM artifact and E_v, one anchor pass per replan,
// the cached and the recomputed anchor agreeing, clear failures for a wrong
// E_v or a missing file, the latency report, the two figures, the comparison's guards and
// table (on hand-made records, no training), and the expert ceiling through
// the comparison's chunk interface (H = 10, execute 5).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <string>
#include <vector>

#include "geolam_test_helpers.hpp"
#include "geolam/common/content_hash.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/perception_ceiling.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_compare.hpp"
#include "geolam/wam/wam_latency.hpp"
#include "geolam/wam/wam_policy.hpp"
#include "geolam/wam/wam_visualize.hpp"

namespace {

using geolam::test::max_abs_diff;

using strata::Tensor;
namespace fs = std::filesystem;

geolam::FrameAutoencoderConfig policy_ev_config() {
  geolam::FrameAutoencoderConfig c;
  c.image_size = 32;  // the harness renders 96x96: box-filtered by 3, as the cache's frames
  c.patch_size = 8;   // 4x4 tokens, as the WAM's grid
  c.width = 16;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.channels = 8;
  return c;
}

geolam::WamConfig wam_config(bool latent = true) {
  geolam::WamConfig c = geolam::wam_preset("tiny");
  c.video_channels = 8;
  c.latent = latent;
  return c;
}

geolam::Standardizer<float> stats(std::vector<float> mean, std::vector<float> std, strata::Shape shape) {
  return geolam::Standardizer<float>::from_tensors(strata::from_vector<float>(mean, shape),
                                                   strata::from_vector<float>(std, shape), "test");
}

// Statistics that are far from the identity, so a missing (inverse) standardization shows.
geolam::WamStandardization wam_stats(const geolam::WamConfig& c) {
  geolam::WamStandardization s;
  s.video = stats(std::vector<float>(8, 0.3f), std::vector<float>(8, 2.0f), {8});
  if (c.latent) {
    const int64_t n = c.latent_tokens * c.latent_dim;
    s.latent = stats(std::vector<float>(n, -0.5f), std::vector<float>(n, 3.0f), {c.latent_tokens, c.latent_dim});
  }
  s.action = stats({0.01f, -0.01f, 0.0f, 0.5f}, {0.02f, 0.02f, 0.01f, 0.4f}, {4});
  s.proprio = stats({0.0f, 0.0f, 0.15f, 0.5f}, {0.2f, 0.2f, 0.1f, 0.4f}, {4});
  return s;
}

// <tmp>/.../<name>/ holding only wam.safetensors and ev.safetensors: a tiny
// randomly initialized WAM (adaLN gates and heads randomized, so its outputs
// depend on its inputs) and a random E_v.
struct Deployment {
  fs::path dir, artifact, ev;
  std::string ev_hash;
};

Deployment make_deployment(const std::string& name, bool latent = true, uint64_t seed = 3) {
  Deployment d;
  d.dir = geolam::test::temp_path("wam-policy", name);
  fs::remove_all(d.dir);
  fs::create_directories(d.dir);
  d.artifact = d.dir / "wam.safetensors";
  d.ev = d.dir / "ev.safetensors";
  strata::Generator gen(seed);
  geolam::FrameAutoencoder<float> ev(policy_ev_config(), gen);
  geolam::save_frame_autoencoder(d.ev.string(), ev);
  d.ev_hash = geolam::module_fingerprint(ev.state_dict());
  const geolam::WamConfig cfg = wam_config(latent);
  geolam::WorldActionModel<float> model(cfg, gen);
  geolam::randomize_zero_init(model, gen, 0.2);
  geolam::save_wam_artifact(d.artifact.string(), model, wam_stats(cfg), geolam::WamClipSpec{}, d.ev_hash,
                            latent ? "geolam" : "", latent ? "e1a0000000000001" : "", "cafe000000000001",
                            {{"row", latent ? "ours" : "fast-wam"}});
  return d;
}

geolam::Observation observation(int index = 0) {
  return geolam::latency_observations(index + 1).back();
}

bool all_finite(const Tensor<float>& t) {
  const Tensor<float> c = t.contiguous();
  for (int64_t i = 0; i < c.numel(); ++i)
    if (!std::isfinite(c.data()[i])) return false;
  return true;
}

// PNG width and height from the IHDR chunk.
std::pair<uint32_t, uint32_t> png_size(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::vector<unsigned char> b((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_GT(b.size(), 24u);
  EXPECT_EQ(std::memcmp(b.data() + 1, "PNG", 3), 0);
  auto be32 = [&](std::size_t o) {
    return (uint32_t{b[o]} << 24) | (uint32_t{b[o + 1]} << 16) | (uint32_t{b[o + 2]} << 8) | uint32_t{b[o + 3]};
  };
  return {be32(16), be32(20)};
}

// ---------------------------------------------------------------- the policy

TEST(WamPolicy, RunsFromAFolderHoldingOnlyTheArtifactAndEv) {
  const Deployment d = make_deployment("only-two");
  std::set<std::string> files;
  for (const auto& e : fs::directory_iterator(d.dir)) files.insert(e.path().filename().string());
  EXPECT_EQ(files, (std::set<std::string>{"wam.safetensors", "ev.safetensors"}));  // no teacher, E_la or GFM file
  auto policy = geolam::load_wam_policy(d.artifact.string(), d.ev.string());
  EXPECT_EQ(policy->name(), "ours");
  const geolam::Observation obs = observation();
  const Tensor<float> chunk = policy->act(obs);
  EXPECT_EQ(chunk.shape(), (strata::Shape{10, 4}));
  EXPECT_TRUE(all_finite(chunk));
  EXPECT_EQ(policy->last_latent().shape(), (strata::Shape{4, 32}));
  EXPECT_TRUE(all_finite(policy->last_latent()));
  EXPECT_GT(policy->last_ms(), 0.0);

  // The chunk is the model's τ = 0 action state, inverse-standardized, from
  // the noise of (seed 0, replan 0) and the standardized E_v tokens and q.
  const geolam::WamArtifact& a = policy->artifact();
  strata::NoGradGuard no_grad;
  const Tensor<float> img = geolam::to_images(geolam::downsample_frames(obs.rgb.unsqueeze(0), 32));
  const Tensor<float> v0 = a.stats.video.transform(policy->encoder().encode(img));
  const Tensor<float> q = a.stats.proprio.transform(obs.proprio.reshape({1, 4}));
  const auto task = strata::from_vector<int64_t>({static_cast<int64_t>(obs.task)}, {1});
  strata::Generator gen(geolam::mix_seed(0, 0));
  const Tensor<float> eps_lat = strata::randn<float>({1, 4, 32}, gen), eps_act = strata::randn<float>({1, 10, 4}, gen);
  const geolam::WamSample<float> s = a.model->sample(v0, task, q, eps_lat, eps_act, 10);
  EXPECT_LT(max_abs_diff(chunk, a.stats.action.inverse_transform(s.actions).select(0, 0)), 1e-6f);
  EXPECT_LT(max_abs_diff(policy->last_latent(), a.stats.latent.inverse_transform(s.latent).select(0, 0)), 1e-5f);
  // Positive control: the standardized state itself is not the chunk.
  EXPECT_GT(max_abs_diff(chunk, s.actions.select(0, 0)), 1e-3f);

  // The next replan draws new noise; after reset() a trial starts over bitwise.
  const Tensor<float> second = policy->act(obs);
  EXPECT_GT(max_abs_diff(chunk, second), 1e-4f);
  policy->reset();
  EXPECT_EQ(max_abs_diff(chunk, policy->act(obs)), 0.0f);
  fs::remove_all(d.dir);
}

TEST(WamPolicy, TheDeployedStateHoldsNoLatentActionEncoder) {
  const Deployment d = make_deployment("no-ela");
  const strata::io::SafetensorsFile file(d.artifact.string());
  int64_t model = 0, stat = 0;
  // Every tensor is the WAM's (its two DiTs) or a statistic: an E_la ("gfm.*",
  // "lam.*" in lam_export.hpp) or E_v ("encoder.*", "decoder.*") tensor is neither.
  const std::set<std::string> streams{"video", "latent", "action", "proprio"};
  for (const std::string& k : file.keys()) {
    const bool m = k.rfind("model.video_dit.", 0) == 0 || k.rfind("model.action_dit.", 0) == 0;
    const bool s = k.rfind("stats.", 0) == 0 && streams.count(k.substr(6, k.rfind('.') - 6)) > 0;
    EXPECT_TRUE(m || s) << "not a WAM tensor: " << k;
    model += m;
    stat += s;
  }
  EXPECT_GT(model, 0);
  EXPECT_EQ(stat, 8);  // mean and std of video, latent, action, proprio
  auto policy = geolam::load_wam_policy(d.artifact.string(), d.ev.string());
  for (const auto& [name, t] : policy->artifact().model->state_dict())
    EXPECT_TRUE(name.rfind("video_dit.", 0) == 0 || name.rfind("action_dit.", 0) == 0) << name;
  fs::remove_all(d.dir);
}

TEST(WamPolicy, OneAnchorPassPerReplanAndRecomputingItGivesTheSameChunk) {
  const Deployment d = make_deployment("anchor");
  geolam::WamPolicyOptions o;
  o.euler_steps = 4;
  auto cached = geolam::load_wam_policy(d.artifact.string(), d.ev.string(), o);
  o.recompute_anchor = true;
  auto recomputed = geolam::load_wam_policy(d.artifact.string(), d.ev.string(), o);
  for (int i = 0; i < 3; ++i) {
    const geolam::Observation obs = observation(i);
    const Tensor<float> a = cached->act(obs), b = recomputed->act(obs);
    EXPECT_LT(max_abs_diff(a, b), 1e-5f) << "replan " << i;
    EXPECT_EQ(cached->anchor_passes(), i + 1);
    EXPECT_EQ(recomputed->anchor_passes(), 4 * (i + 1));  // one per Euler step
  }
  // Positive control: another noise seed does change the chunk.
  o.recompute_anchor = false;
  o.seed = 1;
  auto other = geolam::load_wam_policy(d.artifact.string(), d.ev.string(), o);
  cached->reset();
  EXPECT_GT(max_abs_diff(cached->act(observation()), other->act(observation())), 1e-4f);
  fs::remove_all(d.dir);
}

TEST(WamPolicy, TheBaselineActsWithoutLatentTokens) {
  const Deployment d = make_deployment("baseline", false);
  auto policy = geolam::load_wam_policy(d.artifact.string(), d.ev.string());
  const Tensor<float> chunk = policy->act(observation());
  EXPECT_EQ(chunk.shape(), (strata::Shape{10, 4}));
  EXPECT_TRUE(all_finite(chunk));
  EXPECT_FALSE(policy->last_latent().defined());
  EXPECT_EQ(policy->anchor_passes(), 1);
  fs::remove_all(d.dir);
}

TEST(WamPolicy, AWrongEvOrAMissingFileFailsClearly) {
  const Deployment d = make_deployment("wrong");
  const fs::path other = d.dir / "other-ev.safetensors";
  strata::Generator gen(99);
  geolam::save_frame_autoencoder(other.string(), geolam::FrameAutoencoder<float>(policy_ev_config(), gen));
  try {
    geolam::load_wam_policy(d.artifact.string(), other.string());
    ADD_FAILURE() << "an E_v of another hash was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("hash"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(d.ev_hash), std::string::npos) << e.what();
  }
  try {
    geolam::load_wam_policy((d.dir / "missing.safetensors").string(), d.ev.string());
    ADD_FAILURE() << "a missing artifact was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no WAM artifact"), std::string::npos) << e.what();
  }
  try {
    geolam::load_wam_policy(d.artifact.string(), (d.dir / "missing-ev.safetensors").string());
    ADD_FAILURE() << "a missing E_v was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no E_v"), std::string::npos) << e.what();
  }
  // The E_v file passed as the artifact: a format error, not a crash.
  EXPECT_THROW(geolam::load_wam_policy(d.ev.string(), d.ev.string()), std::runtime_error);
  // An observation without a frame.
  auto policy = geolam::load_wam_policy(d.artifact.string(), d.ev.string());
  geolam::Observation blind = observation();
  blind.rgb = Tensor<uint8_t>();
  EXPECT_THROW(policy->act(blind), std::invalid_argument);
  fs::remove_all(d.dir);
}

// ---------------------------------------------------------------- latency and figures

TEST(WamLatency, ReportsBothVariantsOnTheSameObservations) {
  const Deployment d = make_deployment("latency");
  const geolam::WamArtifact a = geolam::load_wam_artifact(d.artifact.string());
  const auto ev = geolam::load_frame_autoencoder(d.ev.string());
  const geolam::LatencyReport r = geolam::measure_wam_latency(a, ev, geolam::latency_observations(2), 4, 2);
  EXPECT_EQ(r.replans, 4);
  EXPECT_EQ(r.euler_steps, 4);
  EXPECT_GT(r.cached_ms, 0.0);
  EXPECT_GT(r.recomputed_ms, 0.0);
  EXPECT_LT(r.max_chunk_difference, 1e-5);  // the cache changes the cost, not the result
  EXPECT_EQ(r.threads, strata::get_num_threads());
  fs::remove_all(d.dir);
}

TEST(WamVisualize, WritesTheRolloutStripAndTheOneStepEstimates) {
  const Deployment d = make_deployment("figures");
  auto policy = geolam::load_wam_policy(d.artifact.string(), d.ev.string(), {.euler_steps = 2});
  geolam::RolloutStripOptions o;
  o.frame_size = 48;
  o.max_frames = 3;
  o.max_steps = 20;  // 4 replans of 5 steps
  const fs::path strip = d.dir / "rollout.png";
  const geolam::TrialResult t =
      geolam::save_rollout_strip(strip.string(), *policy, geolam::evaluation_scenes(geolam::Domain::InDomain, 1)[0], o);
  EXPECT_EQ(t.replans, 4);
  EXPECT_EQ(png_size(strip), (std::pair<uint32_t, uint32_t>{4 * 50 + 2, 50 + 2}));  // 3 replans + the final state

  const geolam::WamArtifact& a = policy->artifact();
  strata::Generator gen(5);
  const Tensor<float> v0 = strata::randn<float>({2, 16, 8}, gen), vp = strata::randn<float>({2, 2, 16, 8}, gen);
  const auto task = strata::from_vector<int64_t>({0, 1}, {2});
  const fs::path est = d.dir / "one_step.png";
  const geolam::OneStepEstimates e =
      geolam::save_one_step_estimates(est.string(), *a.model, a.stats.video, policy->encoder(), v0, vp, task, 0.5);
  ASSERT_EQ(e.token_mse.size(), 2u);
  for (double m : e.token_mse) EXPECT_TRUE(std::isfinite(m));
  for (double m : e.noisy_mse) EXPECT_GT(m, 0.0);
  EXPECT_EQ(png_size(est), (std::pair<uint32_t, uint32_t>{5 * 34 + 2, 2 * 34 + 2}));  // anchor + 2 x (truth, x̂)
  EXPECT_THROW(geolam::save_one_step_estimates(est.string(), *a.model, a.stats.video, policy->encoder(), v0, vp, task, 0.0),
               std::invalid_argument);
  fs::remove_all(d.dir);
}

// ---------------------------------------------------------------- the comparison (no training)

geolam::CompareRecord record(const std::string& row, uint64_t seed, int64_t id_ok, int64_t ood_ok) {
  geolam::CompareRecord r;
  r.row = row;
  r.seed = seed;
  r.trained = geolam::compare_row(row).kind == geolam::CompareRowKind::Wam;
  if (r.trained) {
    r.cache_hash = "cache-a";
    r.steps = 400;
    r.lam = geolam::compare_row(row).lam;
    r.lam_hash = row == "ours" ? "ela-full" : row == "ours-pixel-lam" ? "ela-pixel" : "";
    r.action_mse = 0.25 + 0.01 * static_cast<double>(seed);
    r.mean_predictor_mse = 1.0;
  }
  // Graded signals: one grasp more than successes, closest approach (metres) growing with the seed.
  const auto s = static_cast<double>(seed);
  r.id = {20, id_ok, id_ok / 20.0, geolam::wilson_interval(id_ok, 20), id_ok > 0 ? 5.0 : NAN,
          std::min<int64_t>(20, id_ok + 1), 0.010 + 0.002 * s};
  r.ood = {20, ood_ok, ood_ok / 20.0, geolam::wilson_interval(ood_ok, 20), ood_ok > 0 ? 6.0 : NAN,
           std::min<int64_t>(20, ood_ok + 1), 0.020 + 0.002 * s};
  // Failure phases: every failed trial filed under "place".
  r.id.failures = {0, 0, 0, 20 - id_ok};
  r.ood.failures = {0, 0, 0, 20 - ood_ok};
  r.id.failures_known = r.ood.failures_known = true;
  return r;
}

std::vector<geolam::CompareRecord> good_records() {
  return {record("ours", 0, 19, 18), record("ours", 1, 18, 17), record("fast-wam", 0, 19, 13),
          record("ours-pixel-lam", 0, 17, 12), record("expert", 0, 20, 20), record("zero", 0, 0, 0)};
}

std::string guard_error(const std::vector<geolam::CompareRecord>& rs) {
  try {
    geolam::check_compare_guards(rs);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "";
}

TEST(WamCompare, GuardsRequireOneCacheOneStepCountOnePrecisionTheSameScenesAndAnotherLamForRow3) {
  std::vector<geolam::CompareRecord> rs = good_records();
  EXPECT_EQ(guard_error(rs), "");
  rs[4].cache_hash = "whatever";  // the untrained rows are not checked
  EXPECT_EQ(guard_error(rs), "");

  auto other_cache = good_records();
  other_cache[2].cache_hash = "cache-b";
  EXPECT_NE(guard_error(other_cache).find("feature cache"), std::string::npos) << guard_error(other_cache);

  auto other_steps = good_records();
  other_steps[3].steps = 399;
  EXPECT_NE(guard_error(other_steps).find("step count"), std::string::npos) << guard_error(other_steps);

  auto other_precision = good_records();
  other_precision[1].precision = "bf16";  // ours seed 1 resumed into a bf16 comparison's folder
  EXPECT_NE(guard_error(other_precision).find("trained in bf16 but"), std::string::npos)
      << guard_error(other_precision);

  auto other_trials = good_records();
  other_trials[5].ood.trials = 50;  // a reference row of another --trials: other scenes
  EXPECT_NE(guard_error(other_trials).find("same scenes"), std::string::npos) << guard_error(other_trials);

  auto same_lam = good_records();
  same_lam[3].lam_hash = "ela-full";
  EXPECT_NE(guard_error(same_lam).find("same E_la"), std::string::npos) << guard_error(same_lam);

  // The cache-level guard, before any training.
  geolam::FeatureCacheInfo info;
  info.lam_hash = {{"geolam", "x"}, {"pixel", "y"}};
  const std::vector<std::string> all = geolam::CompareOptions{}.resolved_rows();
  EXPECT_NO_THROW(geolam::check_compare_cache(info, all));
  info.lam_hash["pixel"] = "x";
  EXPECT_THROW(geolam::check_compare_cache(info, all), std::runtime_error);
  EXPECT_NO_THROW(geolam::check_compare_cache(info, {"ours", "fast-wam"}));  // no row 3, nothing to compare
  info.lam_hash.erase("pixel");
  EXPECT_THROW(geolam::check_compare_cache(info, all), std::runtime_error);
  EXPECT_THROW(geolam::compare_row("nonsense"), std::invalid_argument);
}

TEST(WamCompare, TheTableRendersEveryRowPooledOverSeeds) {
  const std::vector<geolam::CompareSummary> s = geolam::summarize_compare(good_records());
  ASSERT_EQ(s.size(), 5u);
  EXPECT_EQ(s[0].row, "ours");
  EXPECT_EQ(s[0].seeds, 2);
  EXPECT_EQ(s[0].id.successes, 37);
  EXPECT_EQ(s[0].id.trials, 40);
  const geolam::Interval w = geolam::wilson_interval(37, 40);
  EXPECT_DOUBLE_EQ(s[0].id.ci95.lo, w.lo);
  EXPECT_NEAR(s[0].action_mse, 0.255, 1e-12);
  EXPECT_TRUE(std::isnan(s[4].id.mean_time));  // the zero row never succeeds
  EXPECT_EQ(s[0].id.grasps, 20 + 19);  // summed over seeds
  EXPECT_EQ(s[0].ood.grasps, 19 + 18);
  EXPECT_NEAR(s[0].id.mean_closest_approach, 0.011, 1e-12);
  EXPECT_NEAR(s[0].ood.mean_closest_approach, 0.021, 1e-12);
  EXPECT_EQ(s[4].id.grasps, 1);
  const std::string md = geolam::compare_markdown(s);
  for (const geolam::CompareRowSpec& r : geolam::compare_rows()) {  // the default rows (the others: test_state_model.cpp)
    if (r.in_default) {
      EXPECT_NE(md.find("| " + r.name + " |"), std::string::npos) << r.name << "\n" << md;
    }
  }
  EXPECT_NE(md.find("(37/40)"), std::string::npos) << md;
  EXPECT_NE(md.find("(13/20)"), std::string::npos) << md;
  EXPECT_NE(md.find("0.2550 ± 0.0071"), std::string::npos) << md;
  EXPECT_NE(md.find("Closest approach ID / OOD (cm)"), std::string::npos) << md;
  EXPECT_NE(md.find("| 39 / 37 | 1.1 / 2.1 | 0 / 0 / 0 / 3 |"), std::string::npos) << md;  // failures summed over seeds
  // The closest approach pools as the mean over all trials: units weighted by their trials.
  geolam::CompareRecord fewer = record("expert", 1, 10, 20);
  fewer.id.trials = 10;
  fewer.id.mean_closest_approach = 0.040;
  const std::vector<geolam::CompareSummary> weighted = geolam::summarize_compare({record("expert", 0, 20, 20), fewer});
  ASSERT_EQ(weighted.size(), 1u);
  EXPECT_EQ(weighted[0].id.trials, 30);
  EXPECT_EQ(weighted[0].id.grasps, 20 + 11);
  EXPECT_NEAR(weighted[0].id.mean_closest_approach, (20 * 0.010 + 10 * 0.040) / 30, 1e-12);
  EXPECT_NEAR(weighted[0].ood.mean_closest_approach, 0.021, 1e-12);
  // Rows absent from the records are absent from the table.
  const std::vector<geolam::CompareSummary> two = geolam::summarize_compare({record("expert", 0, 20, 20)});
  ASSERT_EQ(two.size(), 1u);
  EXPECT_EQ(geolam::compare_markdown(two).find("Ours"), std::string::npos);
}

TEST(WamCompare, ARecordRoundTripsThroughItsResultFile) {
  const geolam::CompareRecord r = record("ours-pixel-lam", 1, 17, 0);
  const geolam::CompareRecord back = geolam::compare_record_from_json(nlohmann::json::parse(geolam::to_json(r).dump()));
  EXPECT_EQ(geolam::to_json(back), geolam::to_json(r));
  EXPECT_TRUE(std::isnan(back.ood.mean_time));  // NaN is stored as null and read back as NaN
  EXPECT_EQ(back.lam_hash, "ela-pixel");
  EXPECT_EQ(back.id.grasps, 18);
  EXPECT_EQ(back.ood.grasps, 1);
  EXPECT_DOUBLE_EQ(back.id.mean_closest_approach, 0.012);
  EXPECT_DOUBLE_EQ(back.ood.mean_closest_approach, 0.022);
  EXPECT_TRUE(back.id.failures_known);
  EXPECT_EQ(back.id.failures, r.id.failures);
  geolam::CompareRecord bf16 = r;
  bf16.precision = "bf16";
  EXPECT_EQ(geolam::compare_record_from_json(geolam::to_json(bf16)).precision, "bf16");
  nlohmann::json before_bf16 = geolam::to_json(r);
  before_bf16.erase("precision");  // a unit written before --precision trained in fp32
  EXPECT_EQ(geolam::compare_record_from_json(before_bf16).precision, "fp32");

  // A result.json from before the graded signals still loads, with them unknown,
  // and a row pooling it shows "—" for them rather than an undercount.
  nlohmann::json old = geolam::to_json(r);
  for (const char* d : {"id", "ood"}) {
    old[d].erase("grasps");
    old[d].erase("mean_closest_approach");
    old[d].erase("failures");
  }
  const geolam::CompareRecord legacy = geolam::compare_record_from_json(old);
  EXPECT_EQ(legacy.id.successes, 17);
  EXPECT_EQ(legacy.id.grasps, 0);
  EXPECT_TRUE(std::isnan(legacy.id.mean_closest_approach));
  EXPECT_FALSE(legacy.id.failures_known);
  const std::vector<geolam::CompareSummary> mixed =
      geolam::summarize_compare({legacy, record("ours-pixel-lam", 2, 17, 0)});
  ASSERT_EQ(mixed.size(), 1u);
  EXPECT_TRUE(std::isnan(mixed[0].id.mean_closest_approach));
  EXPECT_NE(geolam::compare_markdown(mixed).find("| — / — | — / — |"), std::string::npos)
      << geolam::compare_markdown(mixed);
}

// The runner on the two reference rows (no training): a unit with a
// result.json is skipped and its record kept, the others run, the tables are
// written, and a kept record of other scenes (another --trials) is refused.
TEST(WamCompare, TheRunnerSkipsFinishedUnitsAndWritesTheTables) {
  const fs::path out = geolam::test::temp_path("wam-policy", "runner");
  fs::remove_all(out);
  fs::create_directories(out / "expert-seed0");
  geolam::CompareRecord kept = record("expert", 0, 1, 2);  // not what the expert would score: proves the skip
  kept.id.trials = kept.ood.trials = 2;
  geolam::write_text_atomic((out / "expert-seed0" / "result.json").string(), geolam::to_json(kept).dump());
  geolam::CompareOptions o;
  o.out = out.string();
  o.rows = {"expert", "zero"};
  o.trials = 2;
  o.max_steps = 10;
  std::vector<std::string> lines;
  o.log = [&](const std::string& l) { lines.push_back(l); };
  const geolam::CompareResult r = geolam::run_compare(o);
  ASSERT_EQ(r.records.size(), 2u);
  EXPECT_EQ(geolam::to_json(r.records[0]), geolam::to_json(kept));
  EXPECT_EQ(r.records[1].row, "zero");
  EXPECT_EQ(r.records[1].id.trials, 2);
  EXPECT_EQ(r.records[1].id.successes, 0);
  EXPECT_EQ(r.records[1].replans, 2 * 2 * 2);  // 2 domains x 2 trials x 10 steps / 5 executed
  EXPECT_TRUE(fs::exists(out / "zero-seed0" / "result.json"));
  EXPECT_EQ(geolam::read_text((out / "compare.md").string()), r.markdown);
  EXPECT_NE(r.markdown.find("(1/2)"), std::string::npos) << r.markdown;
  EXPECT_TRUE(nlohmann::json::parse(geolam::read_text((out / "compare.json").string())).contains("records"));

  auto error = [&]() -> std::string {
    try {
      geolam::run_compare(o);
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  };
  // Rerun with other scenes: the kept records no longer match.
  o.trials = 3;
  fs::remove(out / "zero-seed0" / "result.json");
  EXPECT_NE(error().find("same scenes"), std::string::npos);
  // A result file of another unit is refused, not silently used.
  geolam::write_text_atomic((out / "expert-seed0" / "result.json").string(), geolam::to_json(record("zero", 0, 0, 0)).dump());
  EXPECT_NE(error().find("not this unit's result record"), std::string::npos);
  // Without a cache the WAM rows cannot run: a clear options error.
  o.rows = {"ours"};
  EXPECT_THROW(geolam::run_compare(o), std::invalid_argument);
  fs::remove_all(out);
}

// The ceiling row runs the expert through the comparison's interface: chunks
// of H = 10, 5 executed, on the comparison's scenes (test_robot.cpp checks H = 16).
TEST(WamCompare, TheExpertCeilingSucceedsThroughTheComparisonsChunkInterface) {
  const geolam::WamClipSpec spec;
  for (geolam::Domain d : {geolam::Domain::InDomain, geolam::Domain::OutOfDomain}) {
    geolam::ExpertChunkPolicy expert(spec.horizon);
    const geolam::EvalResult r = geolam::evaluate(expert, geolam::evaluation_scenes(d, 20), spec.execute, 200);
    EXPECT_GE(r.success_rate, 0.95) << geolam::to_string(d);
  }
}

// The perception ceiling's probe is a regression that can fit its own
// layouts (so its error on new ones measures E_v, not the fit), and the
// ceiling plans exactly as the expert would with the probe's estimate.
TEST(PerceptionCeiling, ProbeFitsItsLayoutsAndTheCeilingPlansWithItsEstimate) {
  strata::Generator gen(5);
  auto ev = std::make_shared<geolam::FrameAutoencoder<float>>(policy_ev_config(), gen);
  geolam::BowlProbeOptions o;
  o.layouts = 24;
  o.frames_per_layout = 2;  // the start frame and one halfway to the grasp
  o.ridge = 1e-4;
  const geolam::BowlProbe probe = geolam::BowlProbe::fit(ev, o);
  geolam::RobotSceneConfig c;
  const geolam::RobotSim sim(c, geolam::BowlProbe::layout_seed(o, 0));
  const geolam::Vec3 estimate = probe.predict(geolam::render(sim.state(), 32, 32).rgb);
  EXPECT_LT((estimate - sim.bowl_position()).norm(), 0.01);
  EXPECT_EQ(estimate.z(), 0.0);

  geolam::PerceptionCeilingPolicy ceiling(probe);
  geolam::Observation obs;
  obs.rgb = geolam::render(sim.state(), 32, 32).rgb;
  obs.privileged = &sim;
  const Tensor<float> chunk = ceiling.act(obs);
  geolam::Vec3 error = estimate - sim.bowl_position();
  error.z() = 0.0;
  const Tensor<float> expected = geolam::ExpertChunkPolicy(16).plan(sim, error);
  ASSERT_EQ(chunk.shape(), expected.shape());
  EXPECT_EQ(std::memcmp(chunk.data(), expected.data(), sizeof(float) * static_cast<std::size_t>(chunk.numel())), 0);

  // The kernel probe, nearly unregularized, interpolates its fitting frames too.
  geolam::BowlProbeOptions k = o;
  k.kind = geolam::BowlProbeKind::Kernel;
  k.ridge = 1e-9;
  const geolam::BowlProbe kernel = geolam::BowlProbe::fit(ev, k);
  EXPECT_EQ(kernel.kind(), geolam::BowlProbeKind::Kernel);
  const geolam::Vec3 kernel_estimate = kernel.predict(geolam::render(sim.state(), 32, 32).rgb);
  EXPECT_LT((kernel_estimate - sim.bowl_position()).norm(), 0.01);
  EXPECT_EQ(kernel_estimate.z(), 0.0);
  EXPECT_EQ(geolam::bowl_probe_kind_from_string("kernel"), geolam::BowlProbeKind::Kernel);
  EXPECT_EQ(geolam::bowl_probe_kind_from_string("mlp"), geolam::BowlProbeKind::Mlp);
  EXPECT_THROW(geolam::bowl_probe_kind_from_string("cnn"), std::invalid_argument);

  o.layouts = 1;
  EXPECT_THROW(geolam::BowlProbe::fit(ev, o), std::invalid_argument);
  k.width_scale = 0;
  EXPECT_THROW(geolam::BowlProbe::fit(ev, k), std::invalid_argument);
}

// The mlp probe learns its fitting layouts better than the mean does and
// refits identically. It keeps the weights of its best held-out epoch, and
// which epoch that is depends on the last bits of the arithmetic (g++ and
// clang differ), so the margin over the mean predictor is a wide one.
TEST(PerceptionCeiling, MlpProbeLearnsItsLayoutsAndRefitsIdentically) {
  strata::Generator gen(5);
  auto ev = std::make_shared<geolam::FrameAutoencoder<float>>(policy_ev_config(), gen);
  geolam::BowlProbeOptions o;
  o.kind = geolam::BowlProbeKind::Mlp;
  o.layouts = 40;  // 36 fitted, 4 held out for early stopping
  o.frames_per_layout = 2;
  o.hidden = 64;
  o.epochs = 200;
  o.patience = 200;  // every epoch runs
  o.lr = 3e-3;
  o.ridge = 1e-6;
  const geolam::BowlProbe a = geolam::BowlProbe::fit(ev, o), b = geolam::BowlProbe::fit(ev, o);
  EXPECT_EQ(a.kind(), geolam::BowlProbeKind::Mlp);
  double err = 0, spread = 0;
  std::vector<geolam::Vec3> truth;
  geolam::Vec3 mean = geolam::Vec3::Zero();
  for (int i = 0; i < 36; ++i) {
    geolam::RobotSceneConfig c;
    c.task = i % geolam::kRobotTasks;
    const geolam::RobotSim sim(c, geolam::BowlProbe::layout_seed(o, i));
    const auto rgb = geolam::render(sim.state(), 32, 32).rgb;
    const geolam::Vec3 pa = a.predict(rgb), pb = b.predict(rgb);
    EXPECT_EQ(pa, pb) << "layout " << i;
    EXPECT_EQ(pa.z(), 0.0);
    geolam::Vec3 e = pa - sim.bowl_position();
    e.z() = 0;
    err += e.squaredNorm();
    truth.push_back(sim.bowl_position());
    mean += sim.bowl_position() / 36.0;
  }
  for (const geolam::Vec3& t : truth) spread += geolam::Vec3(t.x() - mean.x(), t.y() - mean.y(), 0).squaredNorm();
  EXPECT_LT(err, 0.8 * spread);  // under the mean predictor's squared error (g++: about a tenth of it)

  o.layouts = 9;  // a tenth of 9 layouts is none: nothing to stop on
  EXPECT_THROW(geolam::BowlProbe::fit(ev, o), std::invalid_argument);
  o.layouts = 40;
  o.hidden = 0;
  EXPECT_THROW(geolam::BowlProbe::fit(ev, o), std::invalid_argument);
}

// Training and probe layouts are checked against every evaluation scene.
TEST(PerceptionCeiling, EvaluationScenesAreDisjointFromFittingLayouts) {
  for (geolam::Domain d : {geolam::Domain::InDomain, geolam::Domain::OutOfDomain}) {
    const auto scenes = geolam::evaluation_scenes(d, geolam::kMaxEvaluationScenes);
    EXPECT_THROW(geolam::check_not_evaluation_scene(scenes[3].seed, "test"), std::runtime_error);
    EXPECT_THROW(geolam::check_not_evaluation_scene(scenes.back().seed, "test"), std::runtime_error);
  }
  EXPECT_NO_THROW(geolam::check_not_evaluation_scene(geolam::BowlProbe::layout_seed({}, 0), "test"));
  EXPECT_THROW(geolam::evaluation_scenes(geolam::Domain::InDomain, geolam::kMaxEvaluationScenes + 1),
               std::runtime_error);
}

}  // namespace
