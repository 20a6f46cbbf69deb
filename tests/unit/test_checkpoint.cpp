// Checkpoints: round trip, format version, crash safety under SIGKILL,
// save-on-SIGTERM, keep-last-N, and bitwise-identical resume of a run with
// dropout, shuffling, a warmup schedule, EMA and gradient clipping.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <set>
#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "train_test_helpers.hpp"
#include <thread>

using namespace strata;
namespace fs = std::filesystem;

namespace {
// fn throws E with `phrase` in its message.
template <class E, class Fn>
void expect_throws_with(Fn&& fn, const std::string& phrase) {
  try {
    fn();
    ADD_FAILURE() << "expected an error mentioning '" << phrase << "'";
  } catch (const E& e) {
    EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
  }
}

fs::path fresh_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("strata-ckpt-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

using Net = train_test::DropoutNet;

// A whole training run; trains from wherever `resume` puts it up to `stop`
// steps, checkpointing at `save_at` (if >= 0). Returns the parameters' bytes.
std::vector<float> run(int64_t stop, int64_t save_at, const std::string& dir, bool resume) {
  Generator init(1), drop(2);
  Generator data_gen(3);
  Tensor<float> x = randn<float>({64, 4}, data_gen);
  Tensor<float> y = sum(x * x, 1, true) * 0.5f;
  Net net(init);
  optim::AdamW<float> opt(optim::param_groups_no_decay(net.named_parameters(), 0.05), {.lr = 1e-2});
  optim::LRScheduler<float> sched(opt, optim::CosineWarmup(100, 1000));  // still warming up at the end
  optim::EMA<float> ema(net, 0.99);
  train::Sampler sampler(64, {.batch_size = 8, .shuffle = true, .seed = 11});
  train::Resumable<float> state;
  state.model = &net;
  state.optimizer = &opt;
  state.scheduler = &sched;
  state.ema = &ema;
  state.generators = {{"dropout", &drop}};
  io::CheckpointManager manager(dir, 2);
  int64_t step = 0;
  if (resume) {
    auto path = train::plan_resume(manager, "auto").path;
    EXPECT_TRUE(path.has_value());
    if (!path) return {};
    train::restore(io::CheckpointFile(*path), state);
    step = state.step;
    sampler.set_state(*state.loader);
  }
  for (;; ++step) {
    if (step == save_at) {
      state.step = step;
      state.loader = sampler.state();
      manager.save(step, train::capture(state));
    }
    if (step >= stop) break;
    auto idx = sampler.next();
    Tensor<int64_t> index = from_vector(idx);
    Tensor<float> loss = mse_loss(net.forward(index_select(x, 0, index), drop), index_select(y, 0, index));
    opt.zero_grad();
    loss.backward();
    optim::clip_grad_norm_(net.parameters(), 0.5);
    opt.step();
    sched.step();
    ema.update(net);
  }
  std::vector<float> out;
  for (auto& p : net.parameters())
    for (float v : p.to_vector()) out.push_back(v);
  auto guard = ema.swap_into(net);
  for (auto& p : net.parameters())
    for (float v : p.to_vector()) out.push_back(v);
  return out;
}
}  // namespace

TEST(Checkpoint, RoundTripWithVersionAndSections) {
  auto dir = fresh_dir("roundtrip");
  io::CheckpointData d;
  d.add<float>("model.", {{"w", arange<float>(6).reshape({2, 3})}});
  d.add<int64_t>("extra.", {{"ids", arange<int64_t>(4)}});
  d.meta["step"] = 7;
  d.meta["config"] = {{"lr", 0.1}};
  std::string path = (dir / "a.safetensors").string();
  io::save_checkpoint(path, d);
  io::CheckpointFile f(path);
  EXPECT_EQ(f.version(), io::kCheckpointFormatVersion);
  EXPECT_EQ(f.meta()["step"], 7);
  EXPECT_EQ(f.meta()["config"]["lr"], 0.1);
  auto model = f.section<float>("model.");
  ASSERT_EQ(model.size(), 1u);
  EXPECT_EQ(model[0].first, "w");
  EXPECT_EQ(model[0].second(1, 2), 5.0f);
  EXPECT_EQ(f.section<int64_t>("extra.")[0].second(3), 3);
  EXPECT_THROW(f.section<double>("model."), DtypeError);
  // a checkpoint from a newer format is refused with a reason
  io::Metadata meta{{io::kCheckpointVersionKey, "99"}, {io::kCheckpointMetaKey, "{}"}};
  io::save_safetensors<float>((dir / "new.safetensors").string(), {{"w", zeros<float>({1})}}, meta);
  try {
    io::CheckpointFile g((dir / "new.safetensors").string());
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("newer strata"), std::string::npos) << e.what();
  }
  // a plain safetensors file is not a checkpoint
  io::save_safetensors<float>((dir / "plain.safetensors").string(), {{"w", zeros<float>({1})}});
  EXPECT_THROW(io::CheckpointFile((dir / "plain.safetensors").string()), IoError);
  fs::remove_all(dir);
}

// Weight files that are not checkpoints get the same crash-safe write with
// exactly the metadata given (no checkpoint keys), replacing an older file.
TEST(Checkpoint, AtomicSafetensorsKeepsTheGivenMetadata) {
  auto dir = fresh_dir("atomic");
  const std::string path = (dir / "w.safetensors").string();
  { std::ofstream(path) << "an older, torn file"; }
  io::Metadata meta{{"format", "test"}};
  io::save_safetensors_atomic(path, io::to_entries<float>({{"w", arange<float>(3)}}), meta);
  io::SafetensorsFile f(path);
  EXPECT_EQ(f.metadata(), meta);
  EXPECT_EQ(f.get<float>("w")(2), 2.0f);
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().filename(), "w.safetensors");
  EXPECT_THROW(io::save_safetensors_atomic((dir / "no" / "w.safetensors").string(), {}, meta), IoError);
  fs::remove_all(dir);
}

TEST(Checkpoint, ManagerKeepsLastNAndTheResumePolicyHolds) {
  auto dir = fresh_dir("manager");
  io::CheckpointManager m(dir.string(), 2);
  // An empty folder: auto starts fresh, so does none.
  EXPECT_FALSE(train::plan_resume(m, "auto").path.has_value());
  EXPECT_FALSE(train::plan_resume(m, "none").path.has_value());
  for (int64_t s : {10, 20, 30}) {
    io::CheckpointData d;
    d.add<float>("model.", {{"w", full<float>({2}, static_cast<float>(s))}});
    m.save(s, d);
  }
  EXPECT_EQ(m.steps(), (std::vector<int64_t>{20, 30}));
  EXPECT_EQ(*train::plan_resume(m, "auto").path, m.path_for(30));
  EXPECT_TRUE(train::plan_resume(m, "auto").skipped.empty());
  // A fresh run never writes over a folder that holds checkpoints.
  expect_throws_with<IoError>([&] { train::plan_resume(m, "none"); }, "already holds checkpoints");
  expect_throws_with<IoError>([&] { train::plan_resume(m, (dir / "nope").string()); }, "no checkpoint file");
  EXPECT_EQ(*train::plan_resume(m, m.path_for(20)).path, m.path_for(20));
  // A torn newest file is skipped, by name, in favour of the last good one.
  { std::ofstream(m.path_for(40)) << "garbage"; }
  const train::ResumePlan plan = train::plan_resume(m, "auto");
  EXPECT_EQ(*plan.path, m.path_for(30));
  ASSERT_EQ(plan.skipped.size(), 1u);
  EXPECT_NE(plan.skipped[0].find(m.path_for(40)), std::string::npos) << plan.skipped[0];
  EXPECT_EQ(*m.latest(), m.path_for(30));
  expect_throws_with<IoError>([&] { train::plan_resume(m, m.path_for(40)); }, "cannot be read");
  // When no checkpoint opens, auto refuses instead of starting fresh.
  for (int64_t s : {20, 30}) std::ofstream(m.path_for(s), std::ios::trunc) << "torn";
  expect_throws_with<IoError>([&] { train::plan_resume(m, "auto"); }, "cannot continue");
  fs::remove_all(dir);
}

// A writer process is SIGKILLed at random points while it saves checkpoints
// of growing steps; whatever is on disk afterwards must load, and its
// content must be the step its name says.
TEST(Checkpoint, KilledWriterLeavesTheLastGoodCheckpoint) {
  auto dir = fresh_dir("kill");
  for (int trial = 0; trial < 8; ++trial) {
    pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      io::CheckpointManager m(dir.string(), 3);
      int64_t start = m.steps().empty() ? 0 : m.steps().back() + 1;
      for (int64_t s = start;; ++s) {
        io::CheckpointData d;
        d.add<float>("model.", {{"w", full<float>({256, 1024}, static_cast<float>(s))}});  // 1 MiB
        m.save(s, d);
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20 + 37 * trial % 90));
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    io::CheckpointManager m(dir.string(), 3);
    auto latest = m.latest();
    if (!latest) continue;  // killed before the first save finished
    io::CheckpointFile f(*latest);
    int64_t step = f.meta()["step"].get<int64_t>();
    EXPECT_EQ(*latest, m.path_for(step));
    auto w = f.section<float>("model.")[0].second;
    EXPECT_EQ(min(w).item(), static_cast<float>(step));
    EXPECT_EQ(max(w).item(), static_cast<float>(step));
  }
  // The killed writers' temp files go with the next write, which leaves none of its own.
  io::CheckpointManager m(dir.string(), 3);
  io::CheckpointData d;
  d.add<float>("model.", {{"w", full<float>({4}, 1.0f)}});
  m.save(1000, d);
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
  fs::remove_all(dir);
}

// Only temp files of this host whose writer is gone are removed.
TEST(Checkpoint, StaleTempFilesOfDeadWritersOnThisHostAreRemoved) {
  auto dir = fresh_dir("stale");
  pid_t dead = fork();
  ASSERT_GE(dead, 0);
  if (dead == 0) _exit(0);
  waitpid(dead, nullptr, 0);  // reaped: its pid names no process now
  auto touch = [&](const std::string& name) { io::write_file((dir / name).string(), "x"); };
  const std::string host = io::temp_host_name();
  touch("a.safetensors.tmp-" + host + "-" + std::to_string(dead));                // dead writer here: removed
  touch("b.safetensors.tmp-" + host + "-" + std::to_string(::getppid()));         // alive: kept
  touch("c.safetensors.tmp-another-host-" + std::to_string(dead));                // another machine's: kept
  touch("d.safetensors.tmp-" + host + "-12ab");                                   // not a pid: kept
  touch("keep.safetensors");
  EXPECT_EQ(io::temp_path_for(dir / "w.safetensors").filename().string(),
            "w.safetensors.tmp-" + host + "-" + std::to_string(::getpid()));
  io::save_safetensors_atomic((dir / "w.safetensors").string(), {io::TensorEntry::from("x", full<float>({2}, 1.0f))});
  std::set<std::string> left;
  for (const auto& e : fs::directory_iterator(dir)) left.insert(e.path().filename().string());
  EXPECT_EQ(left, (std::set<std::string>{"b.safetensors.tmp-" + host + "-" + std::to_string(::getppid()),
                                         "c.safetensors.tmp-another-host-" + std::to_string(dead),
                                         "d.safetensors.tmp-" + host + "-12ab", "keep.safetensors", "w.safetensors"}));
  EXPECT_EQ(io::remove_stale_temp_files(dir / "no-such-folder"), 0);
  fs::remove_all(dir);
}

TEST(Checkpoint, SigtermSavesBeforeExit) {
  auto dir = fresh_dir("sigterm");
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(pipefd[0]);
    train::StopSignal stop;
    (void)!write(pipefd[1], "r", 1);  // ready
    int64_t step = 0;
    while (!stop.requested()) {
      ++step;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    io::CheckpointManager m(dir.string(), 1);
    io::CheckpointData d;
    d.meta["signal"] = stop.signal();
    m.save(step, d);
    _exit(0);
  }
  close(pipefd[1]);
  char c;
  ASSERT_EQ(read(pipefd[0], &c, 1), 1);
  std::this_thread::sleep_for(std::chrono::milliseconds(30));
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  io::CheckpointManager m(dir.string(), 1);
  ASSERT_TRUE(m.latest().has_value());
  EXPECT_EQ(io::CheckpointFile(*m.latest()).meta()["signal"], SIGTERM);
  fs::remove_all(dir);
}

// Train 40 steps straight; or train 20, save, and continue in a new process
// from the checkpoint: the parameters (and EMA) must agree to the bit.
TEST(Checkpoint, ResumeIsBitwiseIdentical) {
  auto dir = fresh_dir("resume");
  std::vector<float> straight = run(40, -1, (dir / "a").string(), false);
  (void)run(20, 20, (dir / "b").string(), false);  // stops right after saving at step 20
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {  // the new process: nothing but the checkpoint carries over
    close(fds[0]);
    std::vector<float> resumed = run(40, -1, (dir / "b").string(), true);
    std::size_t n = resumed.size();
    (void)!write(fds[1], &n, sizeof n);
    (void)!write(fds[1], resumed.data(), n * sizeof(float));
    _exit(0);
  }
  close(fds[1]);
  std::size_t n = 0;
  ASSERT_EQ(read(fds[0], &n, sizeof n), static_cast<ssize_t>(sizeof n));
  std::vector<float> resumed(n);
  std::size_t got = 0;
  while (got < n * sizeof(float)) {
    ssize_t r = read(fds[0], reinterpret_cast<char*>(resumed.data()) + got, n * sizeof(float) - got);
    ASSERT_GT(r, 0);
    got += static_cast<std::size_t>(r);
  }
  waitpid(pid, nullptr, 0);
  ASSERT_EQ(resumed.size(), straight.size());
  EXPECT_EQ(std::memcmp(resumed.data(), straight.data(), n * sizeof(float)), 0);
  // and the run really moved: a run of 20 steps differs
  EXPECT_NE(run(20, -1, (dir / "c").string(), false), straight);
  fs::remove_all(dir);
}
