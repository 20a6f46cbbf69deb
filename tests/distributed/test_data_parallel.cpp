// strata::distributed under mpirun -np 2: the communicator's collectives, and
// DistributedDataParallel against one process that sees the whole batch
// (double: within 1e-12 relative; an MLP and a transformer block), bucket
// sizes and no_sync, frozen and unused parameters, the overlap mechanism, and modules that differ across
// ranks (an error on every rank, not a hang). Every test runs on every rank;
// main() makes a failure on any rank fail the run on all.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <sstream>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <strata/distributed.hpp>
#include <strata/strata.hpp>
#include <strata/train.hpp>

namespace {

namespace sd = strata::distributed;
using strata::Tensor;
using TD = Tensor<double>;

sd::Communicator* g_world = nullptr;
const sd::Communicator& world() { return *g_world; }

TEST(Communicator, RankSizeAndCollectives) {
  ASSERT_EQ(world().size(), 2) << "run under mpirun -np 2";
  const int r = world().rank();
  std::vector<double> d{1.5 * (r + 1), -1.0};
  world().all_reduce(std::span<double>(d));
  EXPECT_EQ(d, (std::vector<double>{4.5, -2.0}));
  std::vector<float> f{static_cast<float>(r)};
  world().all_reduce(std::span<float>(f), sd::ReduceOp::max);
  EXPECT_EQ(f[0], 1.0f);
  std::vector<int64_t> i{int64_t{1} << 40, r};
  world().all_reduce(std::span<int64_t>(i));
  EXPECT_EQ(i, (std::vector<int64_t>{int64_t{1} << 41, 1}));
  std::vector<int64_t> b{r == 0 ? 7 : -1, r == 0 ? 8 : -1};
  world().broadcast(std::span<int64_t>(b), 0);
  EXPECT_EQ(b, (std::vector<int64_t>{7, 8}));
  std::string s = r == 1 ? "from rank one" : "";
  world().broadcast(s, 1);
  EXPECT_EQ(s, "from rank one");
  const std::vector<int32_t> mine{r, 10 * r};
  EXPECT_EQ(world().all_gather(std::span<const int32_t>(mine)), (std::vector<int32_t>{0, 0, 1, 10}));
  EXPECT_FALSE(world().all_agree(r == 0));
  EXPECT_TRUE(world().all_agree(true));
  std::vector<double> n{static_cast<double>(r)};
  sd::Request req = world().iall_reduce(std::span<double>(n));
  req.wait();
  EXPECT_EQ(n[0], 1.0);
  EXPECT_FALSE(req.active());
}

// A two-layer MLP with an optional frozen sub-module and an unused parameter.
struct Net : strata::nn::Module<double> {
  std::shared_ptr<strata::nn::Linear<double>> fc1, fc2, frozen;
  TD unused, rank_one_only;
  bool extras;
  explicit Net(uint64_t seed, int64_t hidden = 16, bool with_extras = true) : extras(with_extras) {
    strata::Generator g(seed);
    fc1 = register_module("fc1", std::make_shared<strata::nn::Linear<double>>(5, hidden, g));
    frozen = register_module("frozen", std::make_shared<strata::nn::Linear<double>>(hidden, hidden, g));
    frozen->freeze();
    fc2 = register_module("fc2", std::make_shared<strata::nn::Linear<double>>(hidden, 3, g));
    if (!extras) return;
    unused = register_parameter("unused", strata::randn<double>({4}, g));
    rank_one_only = register_parameter("rank_one_only", strata::randn<double>({2}, g));
  }
  TD forward(const TD& x) const { return fc2->forward(strata::tanh(frozen->forward(strata::tanh(fc1->forward(x))))); }
};

// The loss of rows [begin, end) of the batch, a mean over them.
TD loss_of(const Net& net, const TD& x, const TD& y, int64_t begin, int64_t end) {
  const TD d = net.forward(x.slice(0, begin, end)) - y.slice(0, begin, end);
  return strata::mean(d * d);
}

struct Batch {
  TD x, y;
};
std::vector<Batch> batches(int n, int64_t rows) {
  strata::Generator g(99);
  std::vector<Batch> out;
  for (int i = 0; i < n; ++i) out.push_back({strata::randn<double>({rows, 5}, g), strata::randn<double>({rows, 3}, g)});
  return out;
}

double max_relative_difference(const strata::nn::Module<double>& a, const strata::nn::Module<double>& b) {
  double worst = 0;
  const auto pa = a.named_parameters(), pb = b.named_parameters();
  for (std::size_t i = 0; i < pa.size(); ++i) {
    const std::vector<double> u = pa[i].second.contiguous().to_vector(), v = pb[i].second.contiguous().to_vector();
    for (std::size_t k = 0; k < u.size(); ++k)
      worst = std::max(worst, std::abs(u[k] - v[k]) / std::max(1e-300, std::max(std::abs(u[k]), std::abs(v[k]))));
  }
  return worst;
}

bool bitwise_equal(const Net& a, const Net& b) {
  const auto pa = a.named_parameters(), pb = b.named_parameters();
  for (std::size_t i = 0; i < pa.size(); ++i)
    if (pa[i].second.contiguous().to_vector() != pb[i].second.contiguous().to_vector()) return false;
  return true;
}

// k AdamW steps of DDP on 2 ranks, rank r on rows [r b, (r + 1) b) of each
// batch of 2b, with rank 1 alone using `rank_one_only`, in its first
// micro-batch only; micro > 1 splits each rank's share into that many
// no_sync micro-batches (so the synchronized pass must average a gradient
// that only an earlier, unsynchronized one produced).
std::unique_ptr<Net> train_ddp(int64_t bucket_bytes, int micro = 1, sd::SyncStats* last = nullptr, bool extras = true) {
  const int r = world().rank();
  auto net = std::make_unique<Net>(/*seed=*/1 + static_cast<uint64_t>(r), 16, extras);  // rank 1 starts elsewhere: broadcast fixes it
  sd::DistributedDataParallel<double> ddp(*net, world(), {.bucket_bytes = bucket_bytes});
  strata::optim::AdamW<double> opt(net->parameters(), 1e-2);
  const int64_t b = 4;
  for (const Batch& batch : batches(3, 2 * b)) {
    opt.zero_grad();
    const int64_t m = b / micro;
    for (int k = 0; k < micro; ++k) {
      TD loss = loss_of(*net, batch.x, batch.y, r * b + k * m, r * b + (k + 1) * m) / static_cast<double>(micro);
      if (extras && r == 1 && k == 0) loss = loss + strata::sum(net->rank_one_only * net->rank_one_only);
      if (k + 1 < micro) {
        auto guard = ddp.no_sync();
        loss.backward();
      } else {
        ddp.backward(loss);
      }
    }
    opt.step();
  }
  if (last) *last = ddp.last_sync();
  return net;
}

// The same on one process: each step's loss is the mean of the two ranks' losses.
std::unique_ptr<Net> train_one_process() {
  auto net = std::make_unique<Net>(1);
  strata::optim::AdamW<double> opt(net->parameters(), 1e-2);
  const int64_t b = 4;
  for (const Batch& batch : batches(3, 2 * b)) {
    opt.zero_grad();
    const TD loss = (loss_of(*net, batch.x, batch.y, 0, b) + loss_of(*net, batch.x, batch.y, b, 2 * b) +
                     strata::sum(net->rank_one_only * net->rank_one_only)) /
                    2.0;
    loss.backward();
    opt.step();
  }
  return net;
}

TEST(DataParallel, TwoRanksMatchOneProcessOnTheWholeBatch) {
  const auto ddp = train_ddp(int64_t{25} << 20);
  const auto one = train_one_process();
  EXPECT_LT(max_relative_difference(*ddp, *one), 1e-12);
  // No rank used `unused`: it took no gradient and AdamW left it alone; the frozen layer took none either.
  EXPECT_FALSE(ddp->unused.grad().defined());
  EXPECT_EQ(ddp->unused.to_vector(), Net(1).unused.to_vector());
  EXPECT_FALSE(ddp->frozen->weight.grad().defined());
  EXPECT_EQ(ddp->frozen->weight.contiguous().to_vector(), Net(1).frozen->weight.contiguous().to_vector());
  // rank_one_only moved on rank 0 too: its gradient is the average (0 + 2u) / 2.
  EXPECT_NE(ddp->rank_one_only.to_vector(), Net(1).rank_one_only.to_vector());
  // Every rank ends with the same bits.
  std::vector<double> mine = ddp->fc1->weight.contiguous().to_vector(), root = mine;
  world().broadcast(std::span<double>(root), 0);
  EXPECT_EQ(mine, root);
}

TEST(DataParallel, BucketSizesGiveTheSameBits) {
  const auto one_bucket = train_ddp(int64_t{25} << 20);
  const auto tiny = train_ddp(1024);
  const auto per_parameter = train_ddp(1);
  EXPECT_TRUE(bitwise_equal(*one_bucket, *tiny));
  EXPECT_TRUE(bitwise_equal(*one_bucket, *per_parameter));
}

TEST(DataParallel, NoSyncAccumulationEqualsOneBigBatch) {
  const auto micro = train_ddp(1024, /*micro=*/2);
  const auto one = train_one_process();
  EXPECT_LT(max_relative_difference(*micro, *one), 1e-12);
}

TEST(DataParallel, SmallBucketsStartWhileBackwardRuns) {
  // Without the unused parameters, 1 KiB buckets: [fc2.bias, fc2.weight, fc1.bias] and [fc1.weight]; each
  // starts from the hook of its last gradient, inside backward.
  sd::SyncStats small{}, held{};
  (void)train_ddp(1024, 1, &small, /*extras=*/false);
  EXPECT_EQ(small.buckets, 2);
  EXPECT_EQ(small.started_in_backward, 2);
  // With them (a module's own parameters come before its children's, so they are last in reverse order):
  // [fc2.bias, fc2.weight, fc1.bias] starts inside backward, [fc1.weight, rank_one_only, unused] waits for
  // finish_gradient_sync(), since no hook fills `unused`.
  (void)train_ddp(1024, 1, &held);
  EXPECT_EQ(held.buckets, 2);
  EXPECT_EQ(held.started_in_backward, 1);
}

// A transformer block (attention, norms, MLP) before a frozen projection, and a parameter no rank uses.
struct Block : strata::nn::Module<double> {
  std::shared_ptr<strata::nn::TransformerBlock<double>> block;
  std::shared_ptr<strata::nn::Linear<double>> head;
  TD unused;
  explicit Block(uint64_t seed) {
    strata::Generator g(seed);
    block = register_module("block", std::make_shared<strata::nn::TransformerBlock<double>>(
                                         strata::nn::TransformerConfig{.dim = 8, .num_heads = 2}, g));
    head = register_module("head", std::make_shared<strata::nn::Linear<double>>(8, 2, g));
    head->freeze();
    unused = register_parameter("unused", strata::randn<double>({3}, g));
  }
  // x: [B, N, 8] -> the mean square of the frozen head's output
  TD loss(const TD& x) const {
    const TD y = head->forward(block->forward(x));
    return strata::mean(y * y);
  }
};

TEST(DataParallel, ATransformerBlockOnTwoRanksMatchesOneProcess) {
  strata::Generator g(5);
  std::vector<TD> xs;
  for (int i = 0; i < 3; ++i) xs.push_back(strata::randn<double>({4, 6, 8}, g));  // 2 sequences per rank
  const int r = world().rank();
  Block ddp_net(1 + static_cast<uint64_t>(r)), one(1);
  sd::DistributedDataParallel<double> ddp(ddp_net, world(), {.bucket_bytes = 2048});
  strata::optim::AdamW<double> opt_ddp(ddp_net.parameters(), 1e-2), opt_one(one.parameters(), 1e-2);
  for (const TD& x : xs) {
    opt_ddp.zero_grad();
    ddp.backward(ddp_net.loss(x.slice(0, 2 * r, 2 * r + 2)));
    opt_ddp.step();
    opt_one.zero_grad();
    ((one.loss(x.slice(0, 0, 2)) + one.loss(x.slice(0, 2, 4))) / 2.0).backward();
    opt_one.step();
  }
  EXPECT_LT(max_relative_difference(ddp_net, one), 1e-12);
  EXPECT_GT(ddp.last_sync().buckets, 1);
  EXPECT_FALSE(ddp_net.unused.grad().defined());
  EXPECT_FALSE(ddp_net.head->weight.grad().defined());
}

// A 2-rank TrainLoop whose ranks draw their own noise from their own
// generators: run to `steps`, checkpointing every 2, resumed with "auto".
struct LoopRun {
  std::vector<double> weights;
  uint64_t seed = 0, offset = 0;
  int64_t first_step = 0;
};
LoopRun loop_run(const std::string& dir, int64_t steps, const std::string& resume) {
  const int r = world().rank();
  Net net(1, 16, /*with_extras=*/false);
  sd::MpiParallel<double> parallel(world());
  parallel.replicate(net);
  strata::optim::AdamW<double> opt(net.parameters(), 1e-2);
  strata::Generator noise(100 + static_cast<uint64_t>(r));  // each rank its own stream
  strata::train::Resumable<double> state{.model = &net, .optimizer = &opt, .generators = {{"noise", &noise}}};
  strata::train::LoopOptions lo{.name = "ranks", .steps = steps, .checkpoint_dir = dir, .checkpoint_every = 2,
                                .resume = resume, .progress = false};
  std::ostringstream quiet;
  lo.log = &quiet;
  strata::train::use_ranks(lo, &parallel);
  strata::train::TrainLoop<double> loop(lo, state, {{"world_size", world().size()}});
  const Batch batch = batches(1, 8)[0];
  const strata::train::LoopResult res = loop.run([&](int64_t) {
    const TD x = batch.x.slice(0, 4 * r, 4 * r + 4) + strata::randn<double>({4, 5}, noise) * 0.1;
    const TD d = net.forward(x) - batch.y.slice(0, 4 * r, 4 * r + 4);
    const TD loss = strata::mean(d * d);
    opt.zero_grad();
    parallel.backward(loss);
    opt.step();
    return strata::train::StepOutput{.loss = parallel.mean(loss.item())};
  });
  LoopRun out;
  for (const auto& p : net.parameters())
    for (double v : p.contiguous().to_vector()) out.weights.push_back(v);
  out.seed = noise.seed();
  out.offset = noise.offset();
  out.first_step = res.first_step;
  return out;
}

TEST(DataParallel, EachRankResumesItsOwnGenerators) {
  // Rank 0 names the folders; every rank uses them.
  std::string root = (std::filesystem::temp_directory_path() / ("strata-ddp-loop-" + std::to_string(::getpid()))).string();
  world().broadcast(root, 0);
  const LoopRun whole = loop_run(root + "/whole", 6, "none");
  (void)loop_run(root + "/parts", 3, "none");  // checkpoints at steps 2 and 3
  const LoopRun rest = loop_run(root + "/parts", 6, "auto");
  world().barrier();
  if (world().is_main()) std::filesystem::remove_all(root);
  EXPECT_EQ(rest.first_step, 3);
  // Rank 1 holds its own stream (seed 101), not rank 0's, and the run ends where the uninterrupted one does.
  EXPECT_EQ(rest.seed, 100u + static_cast<uint64_t>(world().rank()));
  EXPECT_EQ(rest.offset, whole.offset);
  EXPECT_EQ(rest.weights, whole.weights);
}

TEST(DataParallel, BucketsFollowReverseRegistrationOrder) {
  Net net(1);
  sd::DistributedDataParallel<double> ddp(net, world(), {.bucket_bytes = 1});
  const auto names = ddp.bucket_names();
  ASSERT_EQ(names.size(), 6u);  // frozen.* are in no bucket
  EXPECT_EQ(names.front(), std::vector<std::string>{"fc2.bias"});
  EXPECT_EQ(names[3], std::vector<std::string>{"fc1.weight"});
  EXPECT_EQ(names.back(), std::vector<std::string>{"unused"});
}

TEST(DataParallel, ModulesThatDifferAcrossRanksFailOnEveryRank) {
  Net net(1, world().rank() == 1 ? 8 : 16);
  std::string what;
  try {
    sd::DistributedDataParallel<double> ddp(net, world());
  } catch (const sd::DistributedError& e) {
    what = e.what();
  }
  ASSERT_FALSE(what.empty()) << "no error on rank " << world().rank();
  EXPECT_NE(what.find("the ranks' modules differ"), std::string::npos) << what;
  if (world().rank() == 1) {
    EXPECT_NE(what.find("rank 1 has parameter 'fc1.weight' [8,5] trainable where rank 0 has parameter 'fc1.weight' [16,5] trainable"), std::string::npos) << what;
  }
  world().barrier();  // both ranks got here: nothing hangs
}

TEST(DataParallel, AGradientArrivingTwiceBeforeItsAverageIsAnError) {
  Net net(1);
  sd::DistributedDataParallel<double> ddp(net, world());
  const Batch batch = batches(1, 8)[0];
  loss_of(net, batch.x, batch.y, 0, 4).backward();
  std::string what;
  try {
    loss_of(net, batch.x, batch.y, 0, 4).backward();
  } catch (const strata::Error& e) {
    what = e.what();
  }
  EXPECT_NE(what.find("finish_gradient_sync"), std::string::npos) << what;
  ddp.finish_gradient_sync();  // both ranks still agree on the order of collectives
}

// The other ranks' report: only their failures, each naming the rank.
class FailuresOfRank : public ::testing::EmptyTestEventListener {
 public:
  explicit FailuresOfRank(int rank) : rank_(rank) {}
  void OnTestPartResult(const ::testing::TestPartResult& r) override {
    if (r.failed())
      std::fprintf(stderr, "rank %d: %s:%d: failure\n%s\n", rank_, r.file_name() ? r.file_name() : "?",
                   r.line_number(), r.summary());
  }

 private:
  int rank_;
};

}  // namespace

// Each rank runs every test; the run fails on every rank if it failed on one.
// Rank 0 prints the per-test report, the others only their failures.
int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  sd::Environment env(&argc, &argv);
  int failed = 0;
  {
    sd::Communicator w = sd::Communicator::world();
    g_world = &w;
    if (!w.is_main()) {
      auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
      delete listeners.Release(listeners.default_result_printer());
      listeners.Append(new FailuresOfRank(w.rank()));
    }
    failed = RUN_ALL_TESTS() != 0 ? 1 : 0;
    w.all_reduce(std::span<int>(&failed, 1), sd::ReduceOp::max);
    if (w.is_main() && failed) std::fprintf(stderr, "test_data_parallel: a test failed on some rank\n");
    g_world = nullptr;
  }
  return failed;
}
