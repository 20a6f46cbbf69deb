// The state-conditioned rows' trainer (examples/geolam/wam/state_trainer.hpp)
// on a small generated dataset of expert demonstrations and a cache of it
// (state_test_data.hpp: E_v tokens zero, the state rows never read them):
//   - both heads learn: the held-out open-loop action MSE falls below the
//     mean predictor's (0 after standardization), and the training loss falls;
//   - resume: a run stopped by SIGINT and resumed ends with the bitwise
//     checkpoint (weights, AdamW, EMA) and artifact of an uninterrupted one;
//   - the artifact holds the EMA weights and the fitted statistics, and loads;
//   - a dataset other than the cache's is refused before anything is written.
#include <gtest/gtest.h>

#include <csignal>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "geolam_test_helpers.hpp"
#include "state_test_data.hpp"
#include "geolam/wam/state_artifact.hpp"
#include "geolam/wam/state_trainer.hpp"

namespace {

namespace fs = std::filesystem;

class StateTrainTest : public ::testing::Test {
 protected:
  static fs::path root;

  static void SetUpTestSuite() {
    root = geolam::test::temp_path("statetrain", "suite");
    fs::remove_all(root);
    geolam::test::state_test_dataset(root, 10).save((root / "cache.safetensors").string());
  }
  static void TearDownTestSuite() { fs::remove_all(root); }

  static geolam::StateTrainOptions options(const std::string& run, const std::string& head = "flow") {
    geolam::StateTrainOptions o;
    o.head = head;
    o.mlp_width = 32;
    o.mlp_blocks = 1;
    o.train.cache = (root / "cache.safetensors").string();
    o.train.out = (root / run).string();
    o.train.steps = 8;
    o.train.batch = 8;
    o.train.seed = 3;
    o.train.holdout_fraction = 0.2;
    o.train.eval_clips = 32;
    o.train.euler_steps = 4;
    o.train.progress = false;
    o.train.threads = 1;  // a tiny model: a second thread only waits (and the results do not depend on it)
    return o;
  }
};
fs::path StateTrainTest::root;

TEST_F(StateTrainTest, BothHeadsBeatTheMeanPredictorOnHeldOutDemos) {
  for (const char* head : {"flow", "mse"}) {
    geolam::StateTrainOptions o = options(std::string("learn-") + head, head);
    o.train.steps = 300;
    o.train.batch = 16;
    const geolam::StateTrainResult r = geolam::train_state_policy(o);
    ASSERT_FALSE(r.stopped);
    ASSERT_GT(r.eval_end.clips, 0);
    EXPECT_LT(r.loss_tail, 0.7 * r.loss_head) << head;
    EXPECT_LT(r.eval_end.action_mse, 0.6 * r.eval_end.mean_predictor_mse) << head;
    EXPECT_LT(r.eval_end.action_mse, r.eval_start.action_mse) << head;
  }
}

TEST_F(StateTrainTest, ResumedRunEndsBitwiseEqualToAnUninterruptedOne) {
  geolam::StateTrainOptions f = options("full");
  f.train.eval_every = 4;
  const geolam::StateTrainResult full = geolam::train_state_policy(f);
  ASSERT_FALSE(full.stopped);
  EXPECT_EQ(full.steps, 8);

  geolam::StateTrainOptions o = options("resumed");
  o.train.eval_every = 4;
  o.train.checkpoint_every = 2;
  o.train.on_step = [](int64_t done) {
    if (done == 5) std::raise(SIGINT);  // a checkpoint at step 5, the loop's stop signal
  };
  const geolam::StateTrainResult part = geolam::train_state_policy(o);
  ASSERT_TRUE(part.stopped);
  EXPECT_EQ(part.steps, 5);
  EXPECT_FALSE(fs::exists(fs::path(o.train.out) / geolam::kStateRunArtifact));
  o.train.on_step = nullptr;
  o.train.resume = "auto";
  const geolam::StateTrainResult rest = geolam::train_state_policy(o);
  ASSERT_FALSE(rest.stopped);
  EXPECT_EQ(rest.steps, 8);
  for (const char* prefix : {"model.", "ema.", "optim."}) {
    const auto a = geolam::test::checkpoint_section(full.checkpoint, prefix);
    const auto b = geolam::test::checkpoint_section(rest.checkpoint, prefix);
    ASSERT_FALSE(a.empty()) << prefix;
    ASSERT_EQ(a.size(), b.size()) << prefix;
    for (const auto& [name, v] : a) ASSERT_EQ(v, b.at(name)) << prefix << name;
  }
  EXPECT_EQ(geolam::test::read_bytes(full.artifact), geolam::test::read_bytes(rest.artifact));
  EXPECT_EQ(full.eval_end.action_mse, rest.eval_end.action_mse);

  // The artifact holds the EMA weights (not the raw ones) and the statistics.
  const geolam::StateArtifact a = geolam::load_state_artifact(full.artifact);
  const auto ema = geolam::test::checkpoint_section(full.checkpoint, "ema.shadow.");
  const auto raw = geolam::test::checkpoint_section(full.checkpoint, "model.");
  int64_t differ = 0;
  for (const auto& [name, p] : a.model->named_parameters()) {
    ASSERT_TRUE(ema.count(name)) << name;
    EXPECT_EQ(p.to_vector(), ema.at(name)) << name;
    differ += p.to_vector() != raw.at(name);
  }
  EXPECT_GT(differ, 0);
  EXPECT_EQ(a.stats.state.mean().numel(), geolam::kStateDim);
  EXPECT_EQ(a.model->config().head, "flow");
}

TEST_F(StateTrainTest, ADatasetOtherThanTheCachesIsRefusedAndNothingIsWritten) {
  const fs::path other = root / "other";
  geolam::test::state_test_dataset(other, 3);
  geolam::StateTrainOptions o = options("refused");
  o.data = (other / "data").string();
  EXPECT_NE(geolam::test::error_of([&] { geolam::train_state_policy(o); }).find("is not the one"), std::string::npos);
  EXPECT_FALSE(fs::exists(o.train.out));
  o.data.clear();  // the cache's record of its dataset
  o.head = "gaussian";
  EXPECT_THROW(geolam::train_state_policy(o), std::invalid_argument);
}

}  // namespace
