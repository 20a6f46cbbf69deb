// The state-conditioned rows of the comparison (examples/geolam/wam/
// privileged_state.hpp, state_action_model.hpp, state_data.hpp,
// state_policy.hpp, and their rows in compare_records.hpp):
//   - the flow and MSE models' gradients match central differences in double;
//   - every state quantity reaches the flow head's action velocity (the
//     Action DiT reads all seven tokens of the state context);
//   - the state built from a RobotSim during a rollout equals the training
//     data's state for the same frame of a demonstration, raw and standardized;
//     a file the generator does not reproduce is refused;
//   - the policy runs closed loop on a couple of scenes, deterministically;
//   - the new rows appear in the table and are not default rows; records of
//     them round-trip and a record from before them still loads.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "geolam_test_helpers.hpp"
#include "state_test_data.hpp"
#include "geolam/wam/compare_records.hpp"
#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/state_action_model.hpp"
#include "geolam/wam/state_artifact.hpp"
#include "geolam/wam/state_data.hpp"
#include "geolam/wam/state_policy.hpp"
#include "geolam/wam/wam_compare.hpp"
#include "geolam/wam/world_action_model.hpp"

namespace {

using namespace geolam;
using strata::Tensor;
namespace fs = std::filesystem;

// An Action DiT narrow enough for finite differences.
StateModelConfig micro_state_config(const std::string& head) {
  StateModelConfig c;
  c.head = head;
  c.action = wam_preset("tiny");
  c.action.action_width = 8;
  c.action.action_depth = 2;
  c.action.action_heads = 2;
  c.action.action_head_dim = 4;
  c.action.horizon = 3;
  c.action.mlp_ratio = 1;
  c.action.freq_dim = 8;
  c.mlp_width = 6;
  c.mlp_blocks = 1;
  return c;
}

template <class T>
StateBatch<T> random_batch(const StateModelConfig& c, int64_t B, strata::Generator& gen) {
  StateBatch<T> b;
  const int64_t H = c.action.horizon;
  b.state = strata::randn<T>({B, kStateDim}, gen);
  b.task = strata::from_vector<int64_t>({0, 1}, {B});
  b.q = strata::randn<T>({B, 4}, gen);
  b.x_act = strata::randn<T>({B, H, 4}, gen);
  b.action_mask = strata::ones<T>({B, H});
  b.tau = strata::rand<T>({B}, gen);
  b.x_tau = strata::randn<T>({B, H, 4}, gen);
  b.u_act = strata::randn<T>({B, H, 4}, gen);
  return b;
}

TEST(StateActionModel, GradientsOfBothHeadsMatchFiniteDifferencesInDouble) {
  for (const char* head : {"flow", "mse"}) {
    const StateModelConfig c = micro_state_config(head);
    strata::Generator gen(21);
    StateActionModel<double> m(c, gen);
    randomize_zero_init(m, gen, 0.3);  // adaLN-Zero heads output 0: the check would pass vacuously
    const StateBatch<double> b = random_batch<double>(c, 2, gen);
    // d loss / d (state, x_tau): through the state context, every Action-DiT layer and the head.
    auto r = strata::gradcheck(
        [&](const std::vector<Tensor<double>>& in) {
          StateBatch<double> x = b;
          x.state = in[0];
          x.x_tau = in[1];
          return m.loss(x);
        },
        {b.state, b.x_tau});
    EXPECT_TRUE(r) << head << ": " << r;
    // ... and the parameters get gradients (the MLP ignores x_tau, the flow head reads both).
    m.zero_grad();
    m.loss(b).backward();
    int64_t with_grad = 0, total = 0;
    for (const auto& [name, p] : m.named_parameters()) {
      ++total;
      with_grad += p.grad().defined();
    }
    EXPECT_GT(with_grad, total / 2) << head;
  }
}

TEST(StateActionModel, EveryStateQuantityReachesTheActionVelocity) {
  const StateModelConfig c = micro_state_config("flow");
  strata::Generator gen(4);
  StateActionModel<float> m(c, gen);
  randomize_zero_init(m, gen, 0.3);
  const StateBatch<float> b = random_batch<float>(c, 2, gen);
  const Tensor<float> eps = strata::randn<float>({2, c.action.horizon, 4}, gen);
  const Tensor<float> base = m.sample(b.state, b.task, b.q, eps, 3);
  for (const StateQuantity& q : kStateQuantities) {
    Tensor<float> s = b.state.clone();
    s.data()[q.offset] += 1.0f;
    EXPECT_GT(geolam::test::max_abs_diff(m.sample(s, b.task, b.q, eps, 3), base), 1e-4) << q.name;
  }
  // Sampling is a function of its inputs (one context pass per call, N Euler steps).
  EXPECT_TRUE(geolam::test::bitwise_equal(m.sample(b.state, b.task, b.q, eps, 3), base));
  EXPECT_GT(geolam::test::max_abs_diff(m.sample(b.state, b.task, b.q, eps, 1), base), 1e-6);
}

// ---------------------------------------------------------------- the state

class PrivilegedStateTest : public ::testing::Test {
 protected:
  static fs::path root;
  static std::optional<FeatureCache> cache;
  static void SetUpTestSuite() {
    root = geolam::test::temp_path("state-model", "suite");
    fs::remove_all(root);
    cache.emplace(geolam::test::state_test_dataset(root, 3, 80));
  }
  static void TearDownTestSuite() {
    cache.reset();
    fs::remove_all(root);
  }
  static std::string data() { return (root / "data").string(); }
};
fs::path PrivilegedStateTest::root;
std::optional<FeatureCache> PrivilegedStateTest::cache;

// The state the policy builds from the simulator in a rollout is the state
// the trainer read for that frame: replaying demo 1's recorded (float)
// actions through the harness's RobotSim reaches the same states.
TEST_F(PrivilegedStateTest, TheRolloutsStateEqualsTheTrainingDatasForTheSameFrame) {
  const std::vector<Tensor<float>> states = privileged_states(*cache, data());
  ASSERT_EQ(states.size(), 3u);
  const Episode ep = Dataset(data()).load(1);
  RobotEpisodeConfig cfg;
  from_json(ep.config, cfg);
  RobotSim sim(cfg.scene, *ep.seed);
  const int64_t T = ep.num_frames();
  ASSERT_EQ(states[1].size(0), T);
  bool held = false;
  for (int64_t t = 0; t < T; ++t) {
    const Tensor<float> s = privileged_state(sim);
    for (int64_t i = 0; i < kStateDim; ++i) ASSERT_NEAR(s.data()[i], states[1].data()[t * kStateDim + i], 1e-5) << t << " " << i;
    held = held || s.data()[14] > 0.5f;
    sim.step(action_from_row(ep.actions.contiguous().data() + 4 * t));
  }
  EXPECT_TRUE(held);  // 80 steps reach the grasp: the holding flag is exercised
  // The plate and the goal are the layout's, the task its own.
  const float* s0 = states[1].data();
  EXPECT_FLOAT_EQ(s0[7], static_cast<float>(sim.layout().plate_position.x()));
  EXPECT_FLOAT_EQ(s0[10], static_cast<float>(sim.goal().x()));
  EXPECT_FLOAT_EQ(s0[13], 1.0f);

  // Standardized, through the policy's inputs and the data source's batch.
  const StateClipSource source(*cache, states, WamClipSpec{}, 0.0, 0);
  StateArtifact art;
  strata::Generator gen(1);
  art.model = std::make_shared<StateActionModel<float>>(micro_state_config("flow"), gen);
  art.stats = source.standardization();
  StatePolicy policy(art);
  sim.reset(cfg.scene, *ep.seed);
  std::vector<int64_t> clip_of;  // the source's clip of (episode 1, t)
  for (int64_t i = 0; i < static_cast<int64_t>(source.train().size()); ++i)
    if (source.train()[static_cast<std::size_t>(i)].episode == 1) clip_of.push_back(i);
  ASSERT_EQ(static_cast<int64_t>(clip_of.size()), T);
  for (int64_t t = 0; t < T; t += 7) {
    for (int64_t k = (t == 0 ? 0 : t - 7); k < t; ++k)
      sim.step(action_from_row(ep.actions.contiguous().data() + 4 * k));
    Observation obs;
    obs.proprio = strata::Tensor<float>(strata::Shape{4});
    for (int i = 0; i < 4; ++i) obs.proprio.data()[i] = static_cast<float>(sim.proprio()[i]);
    obs.task = sim.task();
    obs.privileged = &sim;
    const StatePolicy::Inputs in = policy.inputs(obs);
    const StateBatch<float> b = source.batch(source.train(), {clip_of[static_cast<std::size_t>(t)]}, 0, 0);
    EXPECT_LT(geolam::test::max_abs_diff(in.state, b.state), 1e-4) << t;
    EXPECT_LT(geolam::test::max_abs_diff(in.q, b.q), 1e-4) << t;
    EXPECT_EQ(in.task.data()[0], b.task.data()[0]);
  }
}

TEST_F(PrivilegedStateTest, AFileItsGeneratorDoesNotReproduceIsRefused) {
  Episode ep = Dataset(data()).load(0);
  ep.proprio.data()[4 * 5 + 1] += 0.01f;
  EXPECT_NE(geolam::test::error_of([&] { privileged_states(ep, "ep0"); }).find("differs from the file at frame 5"),
            std::string::npos);
  Episode no_seed = Dataset(data()).load(0);
  no_seed.seed.reset();
  EXPECT_NE(geolam::test::error_of([&] { privileged_states(no_seed, "ep0"); }).find("no generator seed"),
            std::string::npos);
  // A cache of other demonstrations (another dataset hash) is refused.
  FeatureCacheInfo info = cache->info();
  info.dataset_hash = "0000000000000000";
  std::vector<CachedEpisode> eps = cache->episodes();
  const FeatureCache other = FeatureCache::from_parts(info, eps);
  EXPECT_NE(geolam::test::error_of([&] { privileged_states(other, data()); }).find("is not the one"),
            std::string::npos);
}

TEST_F(PrivilegedStateTest, ThePolicyRunsClosedLoopDeterministically) {
  const std::vector<Tensor<float>> states = privileged_states(*cache, data());
  const StateClipSource source(*cache, states, WamClipSpec{}, 0.0, 0);
  for (const char* head : {"flow", "mse"}) {
    StateArtifact art;
    strata::Generator gen(2);
    StateModelConfig c = micro_state_config(head);
    c.action.horizon = 10;
    art.model = std::make_shared<StateActionModel<float>>(c, gen);
    randomize_zero_init(*art.model, gen, 0.3);
    art.stats = source.standardization();
    art.spec = WamClipSpec{};
    const fs::path file = root / (std::string(head) + ".safetensors");
    save_state_artifact(file.string(), *art.model, art.stats, art.spec, cache->hash(), {{"row", "state-flow"}});
    std::unique_ptr<StatePolicy> p = load_state_policy(file.string(), {.euler_steps = 4, .seed = 9});
    EXPECT_EQ(p->name(), "state-flow");
    EXPECT_FALSE(p->wants_frames());
    const std::vector<RobotScene> scenes = evaluation_scenes(Domain::InDomain, 2);
    const EvalResult a = evaluate(*p, scenes, 5, 30), b = evaluate(*p, scenes, 5, 30);
    ASSERT_EQ(a.trials.size(), 2u);
    for (std::size_t i = 0; i < 2; ++i) {
      EXPECT_EQ(a.trials[i].replans, 6) << head;
      EXPECT_EQ(a.trials[i].closest_approach, b.trials[i].closest_approach) << head;
    }
    // The loaded artifact is the saved model, and a missing file fails with a sentence.
    c.action = c.action_config();
    EXPECT_EQ(p->artifact().model->config(), c);
    EXPECT_THROW(load_state_policy((root / "none.safetensors").string()), std::runtime_error);
  }
}

// ---------------------------------------------------------------- the rows

TEST(StateCompareRows, TheNewRowsAppearInTheTableButNotInTheDefaultSet) {
  CompareOptions o;
  o.out = "unused";
  EXPECT_EQ(o.resolved_rows(), (std::vector<std::string>{"ours", "fast-wam", "ours-pixel-lam", "expert", "zero"}));
  EXPECT_EQ(compare_row("state-flow").kind, CompareRowKind::State);
  EXPECT_EQ(compare_row("state-mse").head, "mse");
  EXPECT_EQ(compare_row("ceiling").kind, CompareRowKind::Ceiling);
  EXPECT_EQ(o.probe.kind, BowlProbeKind::Mlp);  // the calibration's probe
  EXPECT_EQ(o.probe.layouts, 2000);
  EXPECT_EQ(o.probe.frames_per_layout, 16);

  auto rec = [](const std::string& row, int64_t id) {
    CompareRecord r;
    r.row = row;
    r.trained = row.rfind("state", 0) == 0;
    r.steps = 10;
    r.id.trials = r.ood.trials = 50;
    r.id.successes = id;
    r.id.failures_known = r.ood.failures_known = true;
    r.id.mean_closest_approach = r.ood.mean_closest_approach = 0.01;
    r.action_mse = 0.1;
    return r;
  };
  const std::vector<CompareRecord> records{rec("state-flow", 49), rec("state-mse", 40), rec("ceiling", 30),
                                           rec("expert", 50)};
  check_compare_guards(records);
  const std::string md = compare_markdown(summarize_compare(records));
  for (const char* name : {"Privileged state, flow head (imitation ceiling)", "Privileged state, MSE MLP (diagnostic)",
                           "Perception ceiling (E_v probe, expert control)", "Scripted expert (ceiling)"})
    EXPECT_NE(md.find(name), std::string::npos) << name << "\n" << md;
  EXPECT_NE(md.find("98.0 % ["), std::string::npos) << md;
  // Table order: the state rows above the ceiling, the ceiling above the expert.
  EXPECT_LT(md.find("Privileged state, flow"), md.find("Perception ceiling"));
  EXPECT_LT(md.find("Perception ceiling"), md.find("Scripted expert"));

  // A state row's record round-trips; a record written before the state rows existed still loads.
  const CompareRecord back = compare_record_from_json(nlohmann::json::parse(to_json(records[0]).dump()));
  EXPECT_EQ(to_json(back), to_json(records[0]));
  const nlohmann::json old = nlohmann::json::parse(R"({"row": "ours", "seed": 0, "trained": true,
      "cache_hash": "c", "lam": "geolam", "lam_hash": "h", "artifact": "a", "steps": 10,
      "id": {"trials": 50, "successes": 1, "success_rate": 0.02, "ci95_lo": 0.0, "ci95_hi": 0.1, "mean_time": 5.0},
      "ood": {"trials": 50, "successes": 0, "success_rate": 0.0, "ci95_lo": 0.0, "ci95_hi": 0.07, "mean_time": null},
      "action_mse": 0.3, "action_mse_shuffled_context": 0.9, "mean_predictor_mse": 0.97, "eval_clips": 256,
      "replans": 4000, "train_seconds": 10.0, "eval_seconds": 5.0})");
  const CompareRecord legacy = compare_record_from_json(old);
  EXPECT_EQ(legacy.row, "ours");
  EXPECT_EQ(legacy.id.successes, 1);
  EXPECT_FALSE(legacy.id.failures_known);
  // A state row without a cache cannot run: a clear options error.
  o.rows = {"state-flow"};
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o.rows = {"ceiling"};
  EXPECT_THROW(o.validate(), std::invalid_argument);  // the ceiling needs E_v
}

}  // namespace
