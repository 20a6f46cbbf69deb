// Reverse-mode autograd behaviour, following PyTorch's semantics: leaves and
// their .grad, seeds, accumulation, retain_graph, detach, grad mode, frozen
// leaves, in-place safety (version counters), anomaly mode, custom functions
// and graph lifetime.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "autograd_helpers.hpp"

using strata::Tensor;

namespace {

using strata_test::error_of;

using TD = Tensor<double>;

TD vec(std::initializer_list<double> v) { return strata::tensor<double>(v); }

void expect_values(const TD& t, const std::vector<double>& want) {
  ASSERT_TRUE(t.defined());
  std::vector<double> got = t.to_vector();
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) EXPECT_DOUBLE_EQ(got[i], want[i]) << "element " << i;
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

using strata_test::cube;

}  // namespace

TEST(Autograd, ScalarBackwardGivesGradient) {
  TD x = vec({1, 2, 3}).requires_grad_();
  EXPECT_TRUE(x.requires_grad());
  EXPECT_TRUE(x.is_leaf());
  EXPECT_FALSE(x.grad().defined());
  TD y = strata::sum(x * x);
  EXPECT_TRUE(y.requires_grad());
  EXPECT_FALSE(y.is_leaf());
  ASSERT_TRUE(y.grad_fn());
  EXPECT_EQ(y.grad_fn()->name(), "sum");
  EXPECT_DOUBLE_EQ(y.item(), 14.0);
  y.backward();
  expect_values(x.grad(), {2, 4, 6});
  // The stored gradient is a plain tensor, not part of any graph.
  EXPECT_FALSE(x.grad().requires_grad());
}

TEST(Autograd, SeedGradientForNonScalarOutput) {
  TD x = vec({1, 2, 3}).requires_grad_();
  TD y = x * x;
  EXPECT_THROW(y.backward(), strata::ShapeError);  // no implicit seed for 3 elements
  y.backward(vec({1, 10, 100}));
  expect_values(x.grad(), {2, 40, 600});
  TD x2 = vec({1, 2}).requires_grad_();
  EXPECT_THROW((x2 * 2.0).backward(vec({1, 2, 3})), strata::ShapeError);  // seed of the wrong shape
}

TEST(Autograd, GradientsAccumulateAcrossBackwardCalls) {
  TD x = vec({1, -2, 0.5}).requires_grad_();
  strata::sum(x * x).backward();
  expect_values(x.grad(), {2, -4, 1});
  strata::sum(x * 3.0).backward();
  expect_values(x.grad(), {5, -1, 4});
}

TEST(Autograd, SecondBackwardNeedsRetainGraph) {
  TD x = vec({1, 2}).requires_grad_();
  TD y = strata::sum(x * x * x);
  y.backward();
  expect_values(x.grad(), {3, 12});
  std::string msg = error_of([&] { y.backward(); });
  EXPECT_TRUE(contains(msg, "retain_graph")) << msg;
  expect_values(x.grad(), {3, 12});  // the failed pass added nothing

  TD w = vec({1, 2}).requires_grad_();
  TD z = strata::sum(w * w * w);
  z.backward({.retain_graph = true});
  expect_values(w.grad(), {3, 12});
  z.backward();
  expect_values(w.grad(), {6, 24});
}

TEST(Autograd, ZeroGradClearsTheGradient) {
  TD x = vec({1, 2}).requires_grad_();
  strata::sum(x * x).backward();
  expect_values(x.grad(), {2, 4});
  x.zero_grad();
  EXPECT_FALSE(x.grad().defined());
  strata::sum(x * 5.0).backward();
  expect_values(x.grad(), {5, 5});
}

TEST(Autograd, DetachSharesStorageAndStopsGradient) {
  TD x = vec({1, 2, 3}).requires_grad_();
  TD d = x.detach();
  EXPECT_EQ(d.data(), x.data());
  EXPECT_EQ(d.storage(), x.storage());
  EXPECT_FALSE(d.requires_grad());
  EXPECT_TRUE(d.is_leaf());
  // x * x would give 2x; with one factor detached only one path carries gradient.
  strata::sum(d * x).backward();
  expect_values(x.grad(), {1, 2, 3});
  EXPECT_FALSE(d.grad().defined());
  // Writes through the detached handle are visible through x (same storage).
  d.fill_(7.0);
  expect_values(x, {7, 7, 7});
  // Detaching a non-leaf cuts the graph there.
  TD y = (x * 2.0).detach();
  EXPECT_FALSE(y.requires_grad());
  EXPECT_FALSE(y.grad_fn());
  expect_values(y, {14, 14, 14});
}

TEST(Autograd, NoGradGuardRecordsNothing) {
  TD x = vec({1, 2}).requires_grad_();
  EXPECT_TRUE(strata::is_grad_enabled());
  TD z;
  {
    strata::NoGradGuard ng;
    EXPECT_FALSE(strata::is_grad_enabled());
    z = strata::exp(x * x);
    {
      strata::NoGradGuard nested;
    }
    EXPECT_FALSE(strata::is_grad_enabled());  // a nested guard restores "off", not "on"
  }
  EXPECT_TRUE(strata::is_grad_enabled());
  EXPECT_FALSE(z.requires_grad());
  EXPECT_FALSE(z.grad_fn());
  EXPECT_DOUBLE_EQ(z(1), std::exp(4.0));
  EXPECT_THROW(strata::sum(z).backward(), strata::Error);
  // Recording resumes after the guard.
  TD w = x * x;
  EXPECT_TRUE(w.requires_grad());
  EXPECT_TRUE(w.grad_fn());
}

TEST(Autograd, FrozenLeafTakesNoGradientButPassesItOn) {
  TD x = vec({1, 2, 3}).requires_grad_();
  TD w = vec({4, 5, 6});  // frozen: requires_grad false
  TD y = x * w;
  EXPECT_TRUE(y.requires_grad());
  strata::sum(y).backward();
  expect_values(x.grad(), {4, 5, 6});
  EXPECT_FALSE(w.grad().defined());

  // Frozen parameters in the middle of a chain: gradient still reaches the input.
  TD x2 = vec({1, -1}).requires_grad_();
  TD w1 = vec({2, 3});
  TD w2 = vec({-1, 0.5});
  TD h = (x2 * w1 + 1.0) * w2;  // dh/dx2 = w1 * w2
  strata::sum(h).backward();
  expect_values(x2.grad(), {-2, 1.5});
  EXPECT_FALSE(w1.grad().defined());
  EXPECT_FALSE(w2.grad().defined());

  // A graph whose only leaf is frozen has nothing to differentiate.
  TD only_frozen = w1 * w2;
  EXPECT_FALSE(only_frozen.requires_grad());
}

TEST(Autograd, DiamondGraphSumsBothPaths) {
  TD x = vec({1, 2, 3}).requires_grad_();
  TD a = x * 2.0;
  TD b = x * x;
  TD y = strata::sum(a * b);  // 2 x^3
  y.backward();
  expect_values(x.grad(), {6, 24, 54});

  // The same intermediate used twice.
  TD x2 = vec({1, 2}).requires_grad_();
  TD t = x2 * 3.0;
  strata::sum(t * t + t).backward();  // 9x^2 + 3x -> 18x + 3
  expect_values(x2.grad(), {21, 39});
}

TEST(Autograd, BackwardOnTensorWithoutGradThrows) {
  TD x = vec({1, 2});
  TD y = strata::sum(x * x);
  std::string msg = error_of([&] { y.backward(); });
  EXPECT_TRUE(contains(msg, "does not require grad")) << msg;
}

TEST(Autograd, InPlaceOpsComputeValues) {
  TD a = vec({1, 2, 3});
  a.add_(vec({10, 20, 30}));
  expect_values(a, {11, 22, 33});
  a.sub_(vec({1, 2, 3}));
  expect_values(a, {10, 20, 30});
  a.mul_(vec({2, 0.5, -1}));
  expect_values(a, {20, 10, -30});
  a.div_(vec({4, 5, 10}));
  expect_values(a, {5, 2, -3});
  a.add_(1.5);
  expect_values(a, {6.5, 3.5, -1.5});
  a.mul_(2.0);
  expect_values(a, {13, 7, -3});
  a.copy_(vec({9, 8, 7}));
  expect_values(a, {9, 8, 7});
  a.fill_(4.25);
  expect_values(a, {4.25, 4.25, 4.25});
  a.zero_();
  expect_values(a, {0, 0, 0});

  // Broadcasting the right-hand side, and writing through a non-contiguous view.
  TD m = strata::tensor<double>({1, 2, 3, 4, 5, 6}, {2, 3});
  m.add_(vec({10, 20, 30}));
  expect_values(m, {11, 22, 33, 14, 25, 36});
  TD mt = m.t();
  ASSERT_FALSE(mt.is_contiguous());
  mt.sub_(vec({1, 4}));  // [3,2] minus a row [1,4]: row 0 of m loses 1, row 1 loses 4
  expect_values(m, {10, 21, 32, 10, 21, 32});
  m.slice(1, 1, 2).fill_(0.0);
  expect_values(m, {10, 0, 32, 10, 0, 32});
  m.copy_(strata::scalar<double>(-1.0));
  expect_values(m, {-1, -1, -1, -1, -1, -1});
  // The right-hand side must broadcast to the target, not the other way round.
  TD row = vec({1, 2, 3});
  EXPECT_THROW(row.add_(strata::zeros<double>({2, 3})), strata::Error);
  // Every in-place write bumps the version.
  uint64_t v0 = row.version();
  row.mul_(2.0);
  EXPECT_EQ(row.version(), v0 + 1);
}

TEST(Autograd, InPlaceOnTensorRequiringGradThrows) {
  TD x = vec({1, 2}).requires_grad_();
  std::string msg = error_of([&] { x.add_(1.0); });
  EXPECT_TRUE(contains(msg, "add_")) << msg;
  EXPECT_TRUE(contains(msg, "requires grad")) << msg;
  EXPECT_THROW(x.zero_(), strata::Error);
  EXPECT_THROW(x.fill_(1.0), strata::Error);
  EXPECT_THROW(x.copy_(vec({3, 4})), strata::Error);
  expect_values(x, {1, 2});  // nothing was written
  {
    strata::NoGradGuard ng;  // as an optimizer step does
    x.sub_(vec({0.5, 0.5}));
  }
  expect_values(x, {0.5, 1.5});
  // A non-leaf requiring grad is refused too.
  TD y = x * 2.0;
  EXPECT_THROW(y.mul_(3.0), strata::Error);
}

TEST(Autograd, VersionCounterCatchesModifiedSavedTensor) {
  strata::Generator gen(7);
  TD x = strata::randn<double>({3}, gen).requires_grad_();
  TD w = strata::randn<double>({3}, gen);
  TD y = x * w;
  { w.add_(1.0); }
  std::string msg = error_of([&] { strata::sum(y).backward(); });
  EXPECT_TRUE(contains(msg, "modified in place")) << msg;
  EXPECT_TRUE(contains(msg, "mul")) << msg;
  EXPECT_FALSE(x.grad().defined());

  // The same write to a tensor the graph does not save is harmless.
  TD x2 = strata::randn<double>({3}, gen).requires_grad_();
  TD b = strata::randn<double>({3}, gen);
  TD y2 = x2 + b;  // add saves no tensors
  b.add_(1.0);
  strata::sum(y2).backward();
  expect_values(x2.grad(), {1, 1, 1});
}

TEST(Autograd, VersionCounterSeesWritesThroughViews) {
  strata::Generator gen(8);
  TD x = strata::randn<double>({4, 3}, gen).requires_grad_();
  TD w = strata::randn<double>({4, 3}, gen);
  TD y = x * w;
  w.slice(0, 1, 2).fill_(0.0);  // a view shares storage, hence the version
  std::string msg = error_of([&] { strata::sum(y).backward(); });
  EXPECT_TRUE(contains(msg, "modified in place")) << msg;

  // Saving a view and writing the base is caught as well.
  TD base = strata::randn<double>({4, 3}, gen);
  TD x2 = strata::randn<double>({3, 4}, gen).requires_grad_();
  TD y2 = x2 * base.t();
  base.mul_(2.0);
  EXPECT_TRUE(contains(error_of([&] { strata::sum(y2).backward(); }), "modified in place"));

  // An optimizer-style update of a saved leaf (under NoGradGuard) is caught too.
  TD p = strata::randn<double>({3}, gen).requires_grad_();
  TD loss = strata::sum(p * p);
  {
    strata::NoGradGuard ng;
    p.sub_(strata::scalar<double>(0.1));
  }
  EXPECT_TRUE(contains(error_of([&] { loss.backward(); }), "modified in place"));
}

TEST(Autograd, AnomalyModeNamesForwardOp) {
  TD x = vec({1, -1});
  {
    strata::DetectAnomalyGuard anomaly;
    EXPECT_TRUE(strata::is_anomaly_enabled());
    std::string msg = error_of([&] { (void)strata::log(x); });
    EXPECT_TRUE(contains(msg, "log")) << msg;
    EXPECT_TRUE(contains(msg, "forward")) << msg;
    // Finite results pass.
    TD ok = strata::log(vec({1, std::exp(1.0)}));
    expect_values(ok, {0, 1});
  }
  EXPECT_FALSE(strata::is_anomaly_enabled());
  // Without anomaly mode the NaN is simply returned.
  TD y = strata::log(x);
  EXPECT_DOUBLE_EQ(y(0), 0.0);
  EXPECT_TRUE(std::isnan(y(1)));
}

TEST(Autograd, AnomalyModeNamesBackwardOp) {
  // sqrt is finite at 0 but its derivative is not.
  {
    strata::DetectAnomalyGuard anomaly;
    TD x = vec({0, 4}).requires_grad_();
    TD y = strata::sum(strata::sqrt(x));
    EXPECT_DOUBLE_EQ(y.item(), 2.0);
    std::string msg = error_of([&] { y.backward(); });
    EXPECT_TRUE(contains(msg, "backward of sqrt")) << msg;
  }
  // An inf inside a backward that ends finite is not an anomaly: only what a backward returns is checked.
  {
    strata::DetectAnomalyGuard anomaly;
    TD x = vec({0, 4}).requires_grad_();
    TD y = strata::autograd::custom_function<double>(
        "safe_sqrt", {x}, [](const auto& in) { return strata::sqrt(in[0]); },
        [](const auto& in, const auto&, const auto& g) {
          TD inner = g * strata::rsqrt(in[0]) * 0.5;  // inf at 0
          return strata::autograd::Grads<double>{
              strata::where(strata::eq(in[0], 0.0), strata::scalar<double>(0.0), inner)};
        });
    strata::sum(y).backward();
    expect_values(x.grad(), {0, 0.25});
  }
  // Without anomaly mode backward runs and yields inf.
  TD x = vec({0, 4}).requires_grad_();
  strata::sum(strata::sqrt(x)).backward();
  EXPECT_TRUE(std::isinf(x.grad()(0)));
  EXPECT_DOUBLE_EQ(x.grad()(1), 0.25);
}

TEST(Autograd, CustomFunctionValueAndGradient) {
  TD x = vec({1, -2, 0.5}).requires_grad_();
  TD y = cube(x);
  expect_values(y, {1, -8, 0.125});
  ASSERT_TRUE(y.grad_fn());
  EXPECT_EQ(y.grad_fn()->name(), "cube");
  strata::sum(y).backward();
  expect_values(x.grad(), {3, 12, 0.75});

  strata::Generator gen(3);
  TD a = strata::randn<double>({4, 3}, gen).t();
  ASSERT_FALSE(a.is_contiguous());
  auto r = strata::gradcheck([](const std::vector<TD>& in) { return cube(in[0] * in[1]); },
                             {a, strata::randn<double>({3}, gen).reshape({3, 1})});
  EXPECT_TRUE(r) << r;
  // Without any input requiring grad, the forward is all there is.
  TD plain = cube(vec({2}));
  EXPECT_FALSE(plain.requires_grad());
  EXPECT_DOUBLE_EQ(plain.item(), 8.0);
}

TEST(Autograd, CustomFunctionWithWrongGradientCountThrows) {
  TD x = vec({1, 2}).requires_grad_();
  TD y = vec({3, 4}).requires_grad_();
  TD z = strata::autograd::custom_function<double>(
      "bad_count", {x, y}, [](const auto& in) { return in[0] * in[1]; },
      [](const auto& in, const auto&, const auto& g) { return strata::autograd::Grads<double>{g * in[1]}; });
  expect_values(z, {3, 8});
  std::string msg = error_of([&] { strata::sum(z).backward(); });
  EXPECT_TRUE(contains(msg, "bad_count")) << msg;
  EXPECT_TRUE(contains(msg, "1 gradients for 2 inputs")) << msg;
}

TEST(Autograd, CustomFunctionNotDoubleDifferentiableRefusesCreateGraph) {
  TD x = vec({1, 2}).requires_grad_();
  // A plain backward is fine.
  strata::sum(cube(x, false)).backward();
  expect_values(x.grad(), {3, 12});
  x.zero_grad();
  std::string msg = error_of([&] { strata::sum(cube(x, false)).backward({.create_graph = true}); });
  EXPECT_TRUE(contains(msg, "cube")) << msg;
  EXPECT_TRUE(contains(msg, "create_graph")) << msg;
}

TEST(Autograd, GraphIsFreedAfterBackward) {
  TD x = vec({1, 2, 3}).requires_grad_();
  std::weak_ptr<strata::autograd::Node<double>> root, inner;
  {
    TD h = strata::exp(x * x);
    TD y = strata::sum(h * x);
    root = y.grad_fn();
    inner = h.grad_fn();
    y.backward();
    EXPECT_TRUE(root.lock()->released());
    EXPECT_TRUE(inner.lock()->released());
  }
  EXPECT_TRUE(root.expired());
  EXPECT_TRUE(inner.expired());
  EXPECT_NEAR(x.grad()(0), std::exp(1.0) * 3.0, 1e-12);  // d/dx x e^{x^2} = e^{x^2}(1 + 2x^2)
}

TEST(Autograd, GraphIsFreedWithoutBackwardAndWithRetainGraph) {
  TD x = vec({1, 2}).requires_grad_();
  std::weak_ptr<strata::autograd::Node<double>> never_run, retained;
  {
    TD y = strata::sum(strata::tanh(x) * x);
    never_run = y.grad_fn();
  }
  EXPECT_TRUE(never_run.expired());
  {
    TD y = strata::sum(strata::tanh(x) * x);
    retained = y.grad_fn();
    y.backward({.retain_graph = true});
    EXPECT_FALSE(retained.lock()->released());
  }
  EXPECT_TRUE(retained.expired());
}

TEST(Autograd, CreateGraphGradientKeepsGraphUntilDropped) {
  TD x = vec({1, 2}).requires_grad_();
  std::weak_ptr<strata::autograd::Node<double>> square;
  {
    TD sq = x * x;
    square = sq.grad_fn();
    TD y = strata::sum(sq * x);
    y.backward({.create_graph = true});
  }
  // The gradient's own graph goes through x*x, so that node lives on with it.
  EXPECT_FALSE(square.expired());
  ASSERT_TRUE(x.grad().requires_grad());
  expect_values(x.grad(), {3, 12});
  TD g = x.grad();
  x.zero_grad();
  strata::sum(g).backward();  // d/dx sum(3x^2) = 6x
  expect_values(x.grad(), {6, 12});
  g = TD();
  x.zero_grad();
  EXPECT_TRUE(square.expired());
}

TEST(Autograd, ProfilerTimesForwardAndBackward) {
  TD x = vec({1, 2}).requires_grad_();
  std::vector<strata::profiler::Entry> entries;
  {
    strata::profiler::Session session;
    strata::sum(strata::tanh(x)).backward();
    entries = strata::profiler::entries();
  }
  auto calls = [&](const std::string& name, strata::profiler::Phase phase) {
    for (const auto& e : entries)
      if (e.name == name && e.phase == phase) return e.calls;
    return int64_t{0};
  };
  EXPECT_EQ(calls("tanh", strata::profiler::Phase::forward), 2);  // once forward, once inside its backward
  EXPECT_EQ(calls("tanh backward", strata::profiler::Phase::backward), 1);
  EXPECT_EQ(calls("sum backward", strata::profiler::Phase::backward), 1);
  EXPECT_FALSE(strata::profiler::enabled());
}

TEST(Autograd, IntegerTensorsWorkWithoutAutograd) {
  Tensor<int64_t> a = strata::tensor<int64_t>({1, 2, 3});
  Tensor<int64_t> b = strata::tensor<int64_t>({10, 20, 30});
  Tensor<int64_t> c = a + b;
  EXPECT_EQ(c.to_vector(), (std::vector<int64_t>{11, 22, 33}));
  EXPECT_EQ((a * b).to_vector(), (std::vector<int64_t>{10, 40, 90}));
  EXPECT_EQ((b - a).to_vector(), (std::vector<int64_t>{9, 18, 27}));
  EXPECT_EQ((b / a).to_vector(), (std::vector<int64_t>{10, 10, 10}));
  EXPECT_EQ(strata::sum(c).item(), 66);
  EXPECT_FALSE(c.requires_grad());
  EXPECT_FALSE(c.grad_fn());
  c.add_(a);
  EXPECT_EQ(c.to_vector(), (std::vector<int64_t>{12, 24, 36}));
  Tensor<int64_t> m = strata::tensor<int64_t>({1, 2, 3, 4, 5, 6}, {2, 3});
  EXPECT_EQ((m + a).to_vector(), (std::vector<int64_t>{2, 4, 6, 5, 7, 9}));
  EXPECT_EQ(strata::sum(m, 0).to_vector(), (std::vector<int64_t>{5, 7, 9}));
}

// ---------------------------------------------------------------- retain_grad
TEST(Autograd, RetainGradKeepsANonLeafsGradientAndOtherNonLeavesSayToAskForIt) {
  TD x = vec({1.0, 2.0, 3.0}).requires_grad_();
  TD y = x * x;   // a non-leaf, used twice below: its gradient sums both paths
  TD z = y * 3.0;
  TD loss = strata::sum(z + y);
  y.retain_grad();
  EXPECT_TRUE(y.retains_grad());
  loss.backward();
  expect_values(y.grad(), {4.0, 4.0, 4.0});     // d loss / d y = 3 + 1
  expect_values(x.grad(), {8.0, 16.0, 24.0});   // 4 · 2x
  EXPECT_NE(error_of([&] { (void)z.grad(); }).find("retain_grad()"), std::string::npos);
  // The retained gradient is its own copy, not a tensor the graph passed on.
  y.grad().add_(1.0);
  expect_values(x.grad(), {8.0, 16.0, 24.0});
  // A leaf keeps its gradient anyway; a tensor without grad cannot retain one.
  TD leaf = vec({1.0}).requires_grad_();
  EXPECT_TRUE(leaf.retain_grad().is_leaf());
  EXPECT_NE(error_of([] { vec({1.0}).retain_grad(); }).find("does not require grad"), std::string::npos);
}

TEST(Autograd, PostAccumulateGradHookRunsOnceWithEveryPathSummed) {
  TD w = vec({1.0, 2.0}).requires_grad_();
  TD b = vec({0.5}).requires_grad_();
  std::vector<std::vector<double>> seen;
  const int64_t id = w.register_post_accumulate_grad_hook([&](const TD& leaf) { seen.push_back(leaf.grad().to_vector()); });
  int b_calls = 0;
  b.register_post_accumulate_grad_hook([&](const TD&) { ++b_calls; });
  // w is read by three ops; the hook sees the sum, once: d/dw (sum(w*w) + sum(3w) + sum(w*b)) = 2w + 3 + b.
  TD loss = strata::sum(w * w) + strata::sum(w * 3.0) + strata::sum(w * b);
  loss.backward();
  ASSERT_EQ(seen.size(), 1u);
  EXPECT_DOUBLE_EQ(seen[0][0], 5.5);
  EXPECT_DOUBLE_EQ(seen[0][1], 7.5);
  EXPECT_EQ(b_calls, 1);
  // A second pass accumulates into grad() and calls the hook again with the total.
  (strata::sum(w * 3.0)).backward();
  ASSERT_EQ(seen.size(), 2u);
  EXPECT_DOUBLE_EQ(seen[1][0], 8.5);
  // Removed, it is not called; a pass that does not reach the leaf calls nothing.
  w.remove_post_accumulate_grad_hook(id);
  (strata::sum(w * 3.0)).backward();
  EXPECT_EQ(seen.size(), 2u);
  (strata::sum(b * 2.0)).backward();
  EXPECT_EQ(b_calls, 2);
  // Only a leaf that requires grad accumulates a gradient.
  TD y = w * 2.0;
  EXPECT_NE(error_of([&] { y.register_post_accumulate_grad_hook([](const TD&) {}); }).find("only a leaf"),
            std::string::npos);
  EXPECT_NE(error_of([] { vec({1.0}).register_post_accumulate_grad_hook([](const TD&) {}); }).find("only a leaf"),
            std::string::npos);
}
