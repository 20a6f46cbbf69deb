// strata::train::TrainLoop, the one training loop: a run stopped by a signal
// and resumed ends with the bits of an uninterrupted one; the resume policy
// (a corrupt newest checkpoint is skipped by name, a fresh run refuses a used
// folder, another identity is refused); evaluations, checkpoints and metrics
// at the steps the options say; a non-finite loss stops the run with the
// step; a rank other than 0 trains but writes and prints nothing.
#include <gtest/gtest.h>
#include <unistd.h>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "train_test_helpers.hpp"

using namespace strata;
namespace fs = std::filesystem;

namespace {

fs::path fresh_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("strata-loop-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  return d;
}

using Net = train_test::DropoutNet;

struct Outcome {
  train::LoopResult result;
  std::vector<float> params;  // the model's parameters, then the EMA's
  std::string log;            // what the loop said
  Precision step_precision = Precision::fp32, eval_precision = Precision::fp32;  // what the hooks ran at
};

struct RunSpec {
  fs::path dir;
  std::string resume = "none";
  int64_t steps = 12, checkpoint_every = 0, eval_every = 0;
  int64_t raise_at = -1;  // raise SIGINT after this many steps
  double lr = 1e-2;       // part of the identity
  bool poison = false;    // the step at 5 reports a NaN loss
  std::string curves{};   // the curves' PNG (empty: none)
  train::RunRank rank{};
  Precision precision = Precision::fp32;
};

// A small regression run on the loop: dropout RNG, shuffled prefetched
// batches, AdamW with a schedule, an EMA — every kind of state a resume must
// restore.
Outcome run(const RunSpec& s) {
  Generator init(1), drop(2), data_gen(3);
  Tensor<float> x = randn<float>({64, 4}, data_gen);
  Tensor<float> y = sum(x * x, 1, true) * 0.5f;
  Net net(init);
  optim::AdamW<float> opt(optim::param_groups_no_decay(net.named_parameters(), 0.05), {.lr = s.lr});
  optim::LRScheduler<float> sched(opt, optim::CosineWarmup(3, s.steps));
  optim::EMA<float> ema(net, 0.9);
  train::Sampler sampler(64, {.batch_size = 8, .shuffle = true, .seed = 11});
  train::Prefetcher<std::vector<int64_t>> loader(sampler, [](const std::vector<int64_t>& idx) { return idx; }, 2);
  train::Resumable<float> state{.model = &net, .optimizer = &opt, .scheduler = &sched, .ema = &ema,
                                .generators = {{"dropout", &drop}}};
  std::ostringstream said;
  train::TrainLoop<float> loop({.name = "loop-test",
                                .steps = s.steps,
                                .checkpoint_dir = (s.dir / "checkpoints").string(),
                                .checkpoint_every = s.checkpoint_every,
                                .resume = s.resume,
                                .eval_every = s.eval_every,
                                .metrics = (s.dir / "metrics.jsonl").string(),
                                .curves = s.curves,
                                .progress = false,
                                .project_after = 0,
                                .rank = s.rank,
                                .log = &said,
                                .on_step =
                                    [&](int64_t done) {
                                      if (done == s.raise_at) std::raise(SIGINT);
                                    },
                                .precision = s.precision},
                               state, {{"lr", s.lr}, {"steps", s.steps}});
  train::bind_loader(loop, loader);
  Outcome out;
  out.result = loop.run(
      [&](int64_t step) {
        out.step_precision = autocast_precision();
        const Tensor<int64_t> index = from_vector(loader.next());
        Tensor<float> loss = mse_loss(net.forward(index_select(x, 0, index), drop), index_select(y, 0, index));
        opt.zero_grad();
        loss.backward();
        opt.step();
        sched.step();
        ema.update(net);
        const double l = s.poison && step == 5 ? std::nan("") : static_cast<double>(loss.item());
        return train::StepOutput{.loss = l, .metrics = {{"lr", opt.param_groups()[0].lr}}};
      },
      [&](int64_t) {  // in eval mode, on a generator of its own: an evaluation must not move the run's RNG
        NoGradGuard ng;
        out.eval_precision = autocast_precision();
        Generator none(0);
        net.eval();
        const double l = mse_loss(net.forward(x, none), y).item();
        net.train();
        return train::MetricRow{{"loss", l}};
      });
  for (auto& p : net.parameters())
    for (float v : p.to_vector()) out.params.push_back(v);
  auto swapped = ema.swap_into(net);
  for (auto& p : net.parameters())
    for (float v : p.to_vector()) out.params.push_back(v);
  out.log = said.str();
  return out;
}

std::vector<std::string> lines(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> out;
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

int64_t count_split(const fs::path& metrics, const std::string& split) {
  int64_t n = 0;
  for (const auto& l : lines(metrics)) n += l.find("\"split\":\"" + split + "\"") != std::string::npos;
  return n;
}

template <class Fn>
std::string error_of(Fn&& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(TrainLoop, StoppedAndResumedRunEndsBitwiseEqualToAnUninterruptedOne) {
  const fs::path a = fresh_dir("whole"), b = fresh_dir("parts");
  const Outcome whole = run({.dir = a});
  ASSERT_FALSE(whole.result.stopped);
  EXPECT_EQ(whole.result.steps, 12);

  const Outcome part = run({.dir = b, .checkpoint_every = 4, .raise_at = 7});
  ASSERT_TRUE(part.result.stopped);
  EXPECT_EQ(part.result.signal, SIGINT);
  EXPECT_EQ(part.result.steps, 7);
  EXPECT_NE(part.log.find("stopped at step 7"), std::string::npos) << part.log;
  const Outcome rest = run({.dir = b, .resume = "auto", .checkpoint_every = 4});
  EXPECT_EQ(rest.result.first_step, 7);
  EXPECT_EQ(rest.result.steps, 12);
  EXPECT_NE(rest.log.find("resumed from"), std::string::npos) << rest.log;
  EXPECT_EQ(rest.params, whole.params) << "the resumed run's weights or EMA differ";
  // The metrics of the two invocations add up to one run's: 12 train rows,
  // and an evaluation at each start and end.
  EXPECT_EQ(count_split(b / "metrics.jsonl", "train"), 12);
  EXPECT_EQ(count_split(b / "metrics.jsonl", "eval"), 3);  // start, resumed start, end (the stop is no end)
  fs::remove_all(a);
  fs::remove_all(b);
}

TEST(TrainLoop, EvaluatesAndCheckpointsWhereTheOptionsSay) {
  const fs::path d = fresh_dir("cadence");
  const Outcome o = run({.dir = d, .checkpoint_every = 5, .eval_every = 4});
  // Evaluations at 0, 4, 8 and the end (12); checkpoints at 5, 10 and the end, the last 3 kept.
  EXPECT_EQ(count_split(d / "metrics.jsonl", "eval"), 4);
  EXPECT_EQ(io::CheckpointManager((d / "checkpoints").string()).steps(), (std::vector<int64_t>{5, 10, 12}));
  EXPECT_EQ(o.result.checkpoint, io::CheckpointManager((d / "checkpoints").string()).path_for(12));
  EXPECT_EQ(o.result.losses.size(), 12u);
  EXPECT_EQ(o.result.loss_head(3), train::head_mean(o.result.losses, 3));
  // Resuming the finished run trains nothing and writes no new checkpoint.
  const auto before = fs::last_write_time(o.result.checkpoint);
  const Outcome again = run({.dir = d, .resume = "auto", .checkpoint_every = 5, .eval_every = 4});
  EXPECT_EQ(again.result.steps, 12);
  EXPECT_TRUE(again.result.losses.empty());
  EXPECT_EQ(again.result.checkpoint, o.result.checkpoint);
  EXPECT_EQ(fs::last_write_time(o.result.checkpoint), before);
  EXPECT_EQ(again.params, o.params);
  fs::remove_all(d);
}

TEST(TrainLoop, DrawsItsCurvesAtTheEndWhenAsked) {
  const fs::path d = fresh_dir("curves");
  const std::string png = (d / "curves.png").string();
  const Outcome o = run({.dir = d, .curves = png});
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0) {
    EXPECT_FALSE(fs::exists(png));  // no gnuplot: a note, never a failed run
    EXPECT_NE(o.log.find("no training curves"), std::string::npos) << o.log;
  } else {
    ASSERT_TRUE(fs::exists(png)) << o.log;
    EXPECT_GT(fs::file_size(png), 100u);
  }
  EXPECT_EQ(o.result.steps, 12);
  fs::remove_all(d);
}

// Checkpoints at 4, 8 and 9; `corrupt` damages the newest; resume auto must
// skip it, say why, and end bitwise equal to a run resumed from 8 on purpose.
void expect_fallback_past_a_corrupt_newest(const std::string& name, const std::function<void(const std::string&)>& corrupt,
                                           const std::string& reason) {
  const fs::path d = fresh_dir(name), ref = fresh_dir(name + "-ref");
  run({.dir = d, .steps = 12, .checkpoint_every = 4, .raise_at = 9});
  const io::CheckpointManager m((d / "checkpoints").string());
  ASSERT_EQ(m.steps(), (std::vector<int64_t>{4, 8, 9}));
  fs::create_directories(ref / "checkpoints");
  fs::copy_file(m.path_for(8), ref / "checkpoints" / fs::path(m.path_for(8)).filename());
  const Outcome on_purpose = run({.dir = ref, .resume = m.path_for(8), .checkpoint_every = 4});
  corrupt(m.path_for(9));
  const Outcome fallback = run({.dir = d, .resume = "auto", .checkpoint_every = 4});
  EXPECT_EQ(fallback.result.first_step, 8);
  EXPECT_NE(fallback.log.find("skipping checkpoint '" + m.path_for(9) + "'"), std::string::npos) << fallback.log;
  EXPECT_NE(fallback.log.find(reason), std::string::npos) << fallback.log;
  EXPECT_EQ(fallback.params, on_purpose.params);
  fs::remove_all(d);
  fs::remove_all(ref);
}

void flip_byte(const std::string& path, std::streamoff at, char mask) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  if (at < 0) f.seekg(at, std::ios::end);
  else f.seekg(at);
  const std::streamoff pos = f.tellg();
  char c = 0;
  f.get(c);
  f.seekp(pos);
  f.put(static_cast<char>(c ^ mask));
}

TEST(TrainLoop, ACorruptNewestCheckpointIsSkippedByNameAndTheOlderOneResumesBitwise) {
  // A byte in the middle of the header: it no longer parses.
  expect_fallback_past_a_corrupt_newest("corrupt-header", [](const std::string& p) {
    std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(12);
    f.put('\x01');  // a control character inside a JSON string
  }, "not valid JSON");
  // One bit of the weights: the file parses, and only its checksum can tell.
  expect_fallback_past_a_corrupt_newest("corrupt-data", [](const std::string& p) { flip_byte(p, -3, '\x01'); },
                                        "does not match its checksum");
}

TEST(TrainLoop, RefusesAUsedFolderAnotherIdentityAndANonFiniteLoss) {
  const fs::path d = fresh_dir("refuse");
  run({.dir = d, .steps = 4});
  EXPECT_NE(error_of([&] { run({.dir = d, .steps = 4}); }).find("already holds checkpoints"), std::string::npos);
  const std::string other = error_of([&] { run({.dir = d, .resume = "auto", .steps = 4, .lr = 3e-3}); });
  EXPECT_NE(other.find("other settings"), std::string::npos) << other;
  fs::remove_all(d);
  const std::string nan = error_of([&] { run({.dir = d, .poison = true}); });
  EXPECT_NE(nan.find("not finite at step 5"), std::string::npos) << nan;
  train::Resumable<float> nothing;
  EXPECT_THROW((train::TrainLoop<float>({.steps = 3, .resume = "auto"}, nothing, {})), ValueError);
  fs::remove_all(d);
}

// A folder that cannot hold the next checkpoint fails before the first step, with both sizes in the message.
// A bf16 run's hooks run under bf16 autocast (its linear layers round their
// operands: its numbers differ from fp32's), its checkpoints say so, a
// resume in fp32 is refused naming both precisions, and a stopped bf16 run
// resumed in bf16 ends bitwise equal to an uninterrupted one.
TEST(TrainLoop, ABf16RunResumesOnlyInBf16AndBitwise) {
  const fs::path whole = fresh_dir("bf16-whole"), cut = fresh_dir("bf16-cut"), fp32 = fresh_dir("bf16-fp32");
  const Outcome a = run({.dir = whole, .precision = Precision::bf16});
  EXPECT_EQ(a.step_precision, Precision::bf16);
  EXPECT_EQ(a.eval_precision, Precision::bf16);
  EXPECT_EQ(autocast_precision(), Precision::fp32) << "the loop restores the caller's precision";
  EXPECT_NE(a.params, run({.dir = fp32}).params) << "bf16 changed the numbers";
  const Outcome stopped = run({.dir = cut, .raise_at = 5, .precision = Precision::bf16});
  ASSERT_TRUE(stopped.result.stopped);
  const std::string refused = error_of([&] { run({.dir = cut, .resume = "auto"}); });
  EXPECT_NE(refused.find("was trained in bf16 and this run is fp32"), std::string::npos) << refused;
  EXPECT_NE(refused.find("--precision bf16"), std::string::npos) << refused;
  const Outcome resumed = run({.dir = cut, .resume = "auto", .precision = Precision::bf16});
  EXPECT_FALSE(resumed.result.stopped);
  EXPECT_EQ(resumed.params, a.params);
  const std::string other = error_of([&] { run({.dir = fp32, .resume = "auto", .precision = Precision::bf16}); });
  EXPECT_NE(other.find("was trained in fp32 and this run is bf16"), std::string::npos) << other;
  for (const auto& d : {whole, cut, fp32}) fs::remove_all(d);
}

TEST(TrainLoop, TooLittleDiskSpaceForACheckpointFailsBeforeTraining) {
  EXPECT_NO_THROW(train::check_checkpoint_space("run/checkpoints", 10u << 20, 12u << 20));
  try {
    train::check_checkpoint_space("run/checkpoints", 300u << 20, 40u << 20);
    ADD_FAILURE() << "too little space was accepted";
  } catch (const IoError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("'run/checkpoints' has 40 MiB free"), std::string::npos) << m;
    EXPECT_NE(m.find("about 301 MiB"), std::string::npos) << m;
  }
  const auto free = train::free_space_bytes(std::filesystem::temp_directory_path().string());
  ASSERT_TRUE(free.has_value());
  EXPECT_GT(*free, 0u);
}

TEST(TrainLoop, OnlyRankZeroWritesAndPrints) {
  const fs::path d = fresh_dir("rank");
  const Outcome other = run({.dir = d, .checkpoint_every = 4, .rank = {.rank = 1, .size = 2}});
  EXPECT_EQ(other.result.steps, 12);
  EXPECT_TRUE(other.log.empty()) << other.log;
  EXPECT_FALSE(fs::exists(d / "metrics.jsonl"));
  EXPECT_TRUE(io::CheckpointManager((d / "checkpoints").string()).steps().empty());
  const Outcome main = run({.dir = fresh_dir("rank0"), .checkpoint_every = 4, .rank = {.rank = 0, .size = 2}});
  EXPECT_EQ(main.params, other.params);
  fs::remove_all(d);
  fs::remove_all(fresh_dir("rank0"));
}
