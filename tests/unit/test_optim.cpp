// Optimizers (SGD, Adam, AdamW), parameter groups, the no-decay helper, state
// dicts and convergence (clipping: test_clip.cpp; EMA: test_ema.cpp).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <utility>
#include <strata/strata.hpp>

#include "bitwise_equal.hpp"

using namespace strata;
using strata_test::bitwise_equal;

namespace {

// The test problem: loss = sum(0.5 * a * w^2 + b * w), so grad = a * w + b.
const std::vector<double> kA{1.0, 3.0, 0.5};
const std::vector<double> kB{0.2, -0.7, 1.5};
const std::vector<double> kW0{1.0, -2.0, 0.5};

std::vector<double> grad_of(const std::vector<double>& w) {
  std::vector<double> g(w.size());
  for (std::size_t i = 0; i < w.size(); ++i) g[i] = kA[i] * w[i] + kB[i];
  return g;
}
template <class T>
void set_problem_grad(Tensor<T>& w) {
  std::vector<double> wd;
  for (T v : w.to_vector()) wd.push_back(static_cast<double>(v));
  std::vector<T> g;
  for (double v : grad_of(wd)) g.push_back(static_cast<T>(v));
  w.set_grad(from_vector<T>(g));
}

// References, in double, written from the formulas of torch.optim.
std::vector<std::vector<double>> ref_sgd(int steps, double lr, double mom, double damp, double wd, bool nesterov) {
  std::vector<double> w = kW0, buf(3, 0.0);
  std::vector<std::vector<double>> out;
  for (int t = 0; t < steps; ++t) {
    auto g = grad_of(w);
    for (int i = 0; i < 3; ++i) {
      double d = g[i] + wd * w[i];
      if (mom != 0.0) {
        buf[i] = t == 0 ? d : mom * buf[i] + (1.0 - damp) * d;
        d = nesterov ? d + mom * buf[i] : buf[i];
      }
      w[i] -= lr * d;
    }
    out.push_back(w);
  }
  return out;
}
std::vector<std::vector<double>> ref_adam(int steps, double lr, double b1, double b2, double eps, double wd,
                                          bool decoupled) {
  std::vector<double> w = kW0, m(3, 0.0), v(3, 0.0);
  std::vector<std::vector<double>> out;
  for (int t = 1; t <= steps; ++t) {
    auto g = grad_of(w);
    for (int i = 0; i < 3; ++i) {
      if (decoupled) w[i] *= 1.0 - lr * wd;
      else g[i] += wd * w[i];
      m[i] = b1 * m[i] + (1.0 - b1) * g[i];
      v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
      double mhat = m[i] / (1.0 - std::pow(b1, t));
      double vhat = v[i] / (1.0 - std::pow(b2, t));
      w[i] -= lr * mhat / (std::sqrt(vhat) + eps);
    }
    out.push_back(w);
  }
  return out;
}

template <class Opt>
void expect_matches(Opt& opt, Tensor<double>& w, const std::vector<std::vector<double>>& ref, double tol) {
  for (std::size_t t = 0; t < ref.size(); ++t) {
    set_problem_grad(w);
    opt.step();
    opt.zero_grad();
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(w(i), ref[t][static_cast<std::size_t>(i)], tol) << "step " << t + 1;
  }
  EXPECT_EQ(opt.step_count(), static_cast<int64_t>(ref.size()));
}

Tensor<double> fresh_w() { return from_vector<double>(kW0).requires_grad_(); }

}  // namespace

// ------------------------------------------------------------------ update rules

TEST(SGD, PlainStepByHand) {
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.1});
  set_problem_grad(w);
  opt.step();
  // w - 0.1 * (a*w + b): 1 - 0.1*1.2, -2 - 0.1*(-6.7), 0.5 - 0.1*1.75
  EXPECT_NEAR(w(0), 0.88, 1e-15);
  EXPECT_NEAR(w(1), -1.33, 1e-15);
  EXPECT_NEAR(w(2), 0.325, 1e-15);
}

TEST(SGD, MomentumDampeningMatchesFormula) {
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.05, .momentum = 0.9, .dampening = 0.3});
  expect_matches(opt, w, ref_sgd(3, 0.05, 0.9, 0.3, 0.0, false), 1e-14);
}

TEST(SGD, NesterovWithWeightDecayMatchesFormula) {
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.05, .momentum = 0.8, .weight_decay = 0.1, .nesterov = true});
  auto ref = ref_sgd(3, 0.05, 0.8, 0.0, 0.1, true);
  // Nesterov differs from heavy-ball momentum from the first step on.
  EXPECT_GT(std::abs(ref[0][1] - ref_sgd(1, 0.05, 0.8, 0.0, 0.1, false)[0][1]), 1e-3);
  expect_matches(opt, w, ref, 1e-14);
}

TEST(SGD, RejectsBadOptions) {
  auto w = fresh_w();
  EXPECT_THROW(optim::SGD<double>({w}, {.lr = 0.1, .nesterov = true}), ValueError);
  EXPECT_THROW(optim::SGD<double>({w}, {.lr = -0.1}), ValueError);
}

TEST(Adam, MatchesFormula) {
  auto w = fresh_w();
  optim::Adam<double> opt({w}, {.lr = 0.1, .beta1 = 0.8, .beta2 = 0.99, .eps = 1e-6});
  expect_matches(opt, w, ref_adam(3, 0.1, 0.8, 0.99, 1e-6, 0.0, false), 1e-14);
}

TEST(Adam, FirstStepIsSignTimesLr) {
  // With bias correction, the first Adam step is lr * g / (|g| + eps).
  auto w = fresh_w();
  optim::Adam<double> opt({w}, {.lr = 0.1, .eps = 0.0});
  set_problem_grad(w);
  opt.step();
  EXPECT_NEAR(w(0), 0.9, 1e-14);
  EXPECT_NEAR(w(1), -1.9, 1e-14);
  EXPECT_NEAR(w(2), 0.4, 1e-14);
}

TEST(Adam, L2WeightDecayMatchesFormula) {
  auto w = fresh_w();
  optim::Adam<double> opt({w}, {.lr = 0.1, .weight_decay = 0.5});
  expect_matches(opt, w, ref_adam(3, 0.1, 0.9, 0.999, 1e-8, 0.5, false), 1e-14);
}

TEST(AdamW, DecoupledWeightDecayMatchesFormula) {
  auto w = fresh_w();
  optim::AdamW<double> opt({w}, {.lr = 0.1, .weight_decay = 0.5});
  auto ref = ref_adam(3, 0.1, 0.9, 0.999, 1e-8, 0.5, true);
  // Decoupled decay is a different rule from the L2 penalty.
  EXPECT_GT(std::abs(ref[2][0] - ref_adam(3, 0.1, 0.9, 0.999, 1e-8, 0.5, false)[2][0]), 1e-3);
  expect_matches(opt, w, ref, 1e-14);
}

// Long enough for the vectorized update (and its unaligned head and tail) in
// every weight-decay mode; the 3-element tests above run its scalar path only.
template <class T>
void expect_long_adam_matches_formula(double wd, bool decoupled, double tol) {
  const int64_t n = 1000 + 37;
  const double lr = 0.05, b1 = 0.8, b2 = 0.95, eps = 1e-6;
  Generator gen(11);
  Tensor<T> w = randn<T>({n}, gen).requires_grad_();
  std::unique_ptr<optim::Optimizer<T>> opt;
  if (decoupled) opt = std::make_unique<optim::AdamW<T>>(std::vector{w}, optim::AdamWOptions{lr, b1, b2, eps, wd});
  else opt = std::make_unique<optim::Adam<T>>(std::vector{w}, optim::AdamOptions{lr, b1, b2, eps, wd});
  std::vector<double> rw, m(static_cast<std::size_t>(n), 0.0), v(static_cast<std::size_t>(n), 0.0);
  for (T x : w.to_vector()) rw.push_back(static_cast<double>(x));
  for (int t = 1; t <= 3; ++t) {
    Tensor<T> g = randn<T>({n}, gen);
    w.set_grad(g);
    opt->step();
    std::vector<T> gv = g.to_vector();
    for (std::size_t i = 0; i < rw.size(); ++i) {
      double gi = static_cast<double>(gv[i]);
      if (decoupled) rw[i] *= 1.0 - lr * wd;
      else gi += wd * rw[i];
      m[i] = b1 * m[i] + (1.0 - b1) * gi;
      v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
      rw[i] -= lr * (m[i] / (1.0 - std::pow(b1, t))) / (std::sqrt(v[i] / (1.0 - std::pow(b2, t))) + eps);
    }
    std::vector<T> got = w.to_vector();
    double worst = 0;
    for (std::size_t i = 0; i < rw.size(); ++i) worst = std::max(worst, std::fabs(static_cast<double>(got[i]) - rw[i]));
    EXPECT_LE(worst, tol) << "step " << t << ", weight decay " << wd << (decoupled ? " (AdamW)" : " (Adam)");
  }
}

TEST(Adam, LongVectorsMatchFormulaInEveryDecayMode) {
  for (auto [wd, decoupled] : {std::pair{0.0, false}, std::pair{0.3, false}, std::pair{0.3, true}}) {
    expect_long_adam_matches_formula<double>(wd, decoupled, 1e-13);
    expect_long_adam_matches_formula<float>(wd, decoupled, 2e-6);
  }
}

TEST(AdamW, DefaultsArePyTorchs) {
  auto w = fresh_w();
  optim::AdamW<double> opt({w});
  EXPECT_EQ(opt.param_groups()[0].lr, 1e-3);
  EXPECT_EQ(opt.param_groups()[0].weight_decay, 1e-2);
  EXPECT_EQ(opt.options().beta2, 0.999);
  optim::Adam<double> adam({fresh_w()});
  EXPECT_EQ(adam.param_groups()[0].weight_decay, 0.0);
}

TEST(Optimizer, FloatFollowsTheDoubleReference) {
  auto w = from_vector<float>({1.0f, -2.0f, 0.5f}).requires_grad_();
  optim::AdamW<float> opt({w}, {.lr = 0.1, .weight_decay = 0.5});
  auto ref = ref_adam(3, 0.1, 0.9, 0.999, 1e-8, 0.5, true);
  for (int t = 0; t < 3; ++t) {
    set_problem_grad(w);
    opt.step();
  }
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(w(i), ref[2][static_cast<std::size_t>(i)], 1e-6);
}

TEST(Optimizer, SkipsParametersWithoutGradient) {
  auto w = fresh_w();
  auto u = from_vector<double>({5.0, 6.0}).requires_grad_();
  optim::Adam<double> opt({w, u}, {.lr = 0.1});
  set_problem_grad(w);
  opt.step();
  EXPECT_EQ(u(0), 5.0);
  EXPECT_EQ(u(1), 6.0);
  auto st = opt.state_dict();
  for (const auto& [k, v] : st.tensors) EXPECT_EQ(k.rfind("state.0.1.", 0), std::string::npos) << k;
}

TEST(Optimizer, ZeroGrad) {
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.1});
  set_problem_grad(w);
  opt.zero_grad(false);
  ASSERT_TRUE(w.grad().defined());
  EXPECT_EQ(w.grad().to_vector(), (std::vector<double>{0, 0, 0}));
  opt.zero_grad();
  EXPECT_FALSE(w.grad().defined());
}

TEST(Optimizer, RejectsBadParameters) {
  Generator gen(3);
  auto m = randn<double>({3, 4}, gen).requires_grad_();
  auto nc = m.t();
  ASSERT_FALSE(nc.is_contiguous());
  EXPECT_THROW(optim::SGD<double>({nc.detach().requires_grad_()}, {.lr = 0.1}), ValueError);
  auto w = fresh_w();
  EXPECT_THROW(optim::SGD<double>({w, w}, {.lr = 0.1}), ValueError);
  EXPECT_THROW(optim::SGD<double>({w * 2.0}, {.lr = 0.1}), ValueError);  // not a leaf
  auto u = fresh_w();
  optim::SGD<double> opt({u, w}, {.lr = 0.1});
  set_problem_grad(u);
  w.set_grad(zeros<double>({2}));
  EXPECT_THROW(opt.step(), ShapeError);
  EXPECT_EQ(u(0), 1.0);  // checked before anything changed
  EXPECT_EQ(opt.step_count(), 0);
}

TEST(Optimizer, SameForAnyThreadCount) {
  // Large enough for the update to run in parallel chunks.
  auto run = [](int threads) {
    set_num_threads(threads);
    Generator gen(21);
    auto w = randn<float>({100000}, gen).requires_grad_();
    optim::AdamW<float> opt({w}, {.lr = 0.01});
    for (int t = 0; t < 3; ++t) {
      w.set_grad(randn<float>({100000}, gen));
      opt.step();
    }
    return w;
  };
  int saved = get_num_threads();
  auto w1 = run(1), w2 = run(2);
  set_num_threads(saved);
  EXPECT_TRUE(bitwise_equal(w1, w2));
}

TEST(Optimizer, StepRunsWithGradModeOn) {
  // Parameters require grad; the update must not be recorded nor refused.
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.1});
  ASSERT_TRUE(is_grad_enabled());
  set_problem_grad(w);
  opt.step();
  EXPECT_TRUE(w.is_leaf());
  EXPECT_TRUE(is_grad_enabled());
  EXPECT_NEAR(w(0), 0.88, 1e-15);
}

// ------------------------------------------------------------------ groups

TEST(ParamGroups, EachGroupUsesItsOwnLrAndDecay) {
  auto w1 = fresh_w(), w2 = fresh_w(), w3 = fresh_w();
  std::vector<optim::ParamGroup<double>> groups{{{w1}, 0.1, 0.0}, {{w2}, 0.02, 0.3}, {{w3}}};
  optim::SGD<double> opt(groups, {.lr = 0.07, .momentum = 0.5, .weight_decay = 0.2});
  EXPECT_EQ(opt.param_groups()[2].lr, 0.07);  // unset: the optimizer's default
  EXPECT_EQ(opt.param_groups()[2].weight_decay, 0.2);
  auto r1 = ref_sgd(3, 0.1, 0.5, 0.0, 0.0, false);
  auto r2 = ref_sgd(3, 0.02, 0.5, 0.0, 0.3, false);
  auto r3 = ref_sgd(3, 0.07, 0.5, 0.0, 0.2, false);
  for (int t = 0; t < 3; ++t) {
    set_problem_grad(w1);
    set_problem_grad(w2);
    set_problem_grad(w3);
    opt.step();
  }
  for (int i = 0; i < 3; ++i) {
    auto k = static_cast<std::size_t>(i);
    EXPECT_NEAR(w1(i), r1[2][k], 1e-14);
    EXPECT_NEAR(w2(i), r2[2][k], 1e-14);
    EXPECT_NEAR(w3(i), r3[2][k], 1e-14);
  }
}

TEST(ParamGroups, LrChangesTakeEffect) {
  auto w = fresh_w();
  optim::SGD<double> opt({w}, {.lr = 0.1});
  opt.param_groups()[0].lr = 0.0;
  set_problem_grad(w);
  opt.step();
  EXPECT_EQ(w(0), 1.0);
}

TEST(ParamGroups, NoDecayHelperOnLinear) {
  Generator gen(5);
  nn::Linear<double> lin(3, 2, gen);
  auto groups = optim::param_groups_no_decay(lin.named_parameters(), 0.1);
  ASSERT_EQ(groups.size(), 2u);
  ASSERT_EQ(groups[0].params.size(), 1u);
  EXPECT_TRUE(groups[0].params[0].is_same(lin.weight));
  EXPECT_EQ(groups[0].names, std::vector<std::string>{"weight"});
  EXPECT_EQ(groups[0].weight_decay, 0.1);
  ASSERT_EQ(groups[1].params.size(), 1u);
  EXPECT_TRUE(groups[1].params[0].is_same(lin.bias));
  EXPECT_EQ(groups[1].weight_decay, 0.0);

  // With zero gradients only decoupled decay moves anything: the weight shrinks, the bias stays.
  auto w0 = lin.weight.clone().detach(), b0 = lin.bias.clone().detach();
  optim::AdamW<double> opt(groups, {.lr = 0.5});
  lin.weight.set_grad(zeros<double>({2, 3}));
  lin.bias.set_grad(zeros<double>({2}));
  opt.step();
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(lin.weight(i, j), w0(i, j) * (1.0 - 0.5 * 0.1));
  EXPECT_TRUE(bitwise_equal(lin.bias, b0));
}

TEST(ParamGroups, NoDecayHelperRules) {
  nn::NamedTensors<double> named{{"enc.proj.weight", zeros<double>({2, 2})},
                                 {"enc.norm.weight", zeros<double>({2})},
                                 {"enc.proj.bias", zeros<double>({2, 1})},
                                 {"scale", zeros<double>({})},
                                 {"embedding.bias_table", zeros<double>({3, 3})}};
  auto groups = optim::param_groups_no_decay(named, 0.05);
  ASSERT_EQ(groups.size(), 2u);
  EXPECT_EQ(groups[0].names, (std::vector<std::string>{"enc.proj.weight", "embedding.bias_table"}));
  EXPECT_EQ(groups[1].names, (std::vector<std::string>{"enc.norm.weight", "enc.proj.bias", "scale"}));
}

// ------------------------------------------------------------------ state dict

namespace {
template <class T, class Make>
void check_round_trip(Make make, const std::vector<std::string>& expect_keys) {
  std::vector<T> w0{T(1.0), T(-2.0), T(0.5)};
  auto w = from_vector<T>(w0).requires_grad_();
  auto opt = make(w);
  for (int t = 0; t < 3; ++t) {
    set_problem_grad(w);
    opt->step();
  }
  auto st = opt->state_dict();
  std::vector<std::string> keys;
  for (const auto& kv : st.tensors) keys.push_back(kv.first);
  EXPECT_EQ(keys, expect_keys);
  EXPECT_EQ(st.meta.step, 3);
  // A snapshot, as a checkpoint writer would store it.
  optim::OptimizerState<T> saved{{}, st.meta};
  for (const auto& [k, v] : st.tensors) saved.tensors.emplace_back(k, v.clone().detach());

  auto w2 = w.clone().detach().requires_grad_();
  auto opt2 = make(w2);
  opt2->param_groups()[0].lr = 123.0;  // restored from the state
  opt2->load_state_dict(saved);
  EXPECT_EQ(opt2->step_count(), 3);
  EXPECT_EQ(opt2->param_groups()[0].lr, opt->param_groups()[0].lr);
  for (int t = 0; t < 3; ++t) {
    set_problem_grad(w);
    opt->step();
    set_problem_grad(w2);
    opt2->step();
  }
  EXPECT_TRUE(bitwise_equal(w, w2));
  auto a = opt->state_dict(), b = opt2->state_dict();
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (std::size_t i = 0; i < a.tensors.size(); ++i) EXPECT_TRUE(bitwise_equal(a.tensors[i].second, b.tensors[i].second));
}
}  // namespace

TEST(StateDict, AdamRoundTripContinuesBitwise) {
  check_round_trip<float>(
      [](Tensor<float> w) { return std::make_unique<optim::Adam<float>>(std::vector{w}, optim::AdamOptions{.lr = 0.1}); },
      {"step", "state.0.0.step", "state.0.0.exp_avg", "state.0.0.exp_avg_sq"});
}
TEST(StateDict, AdamWRoundTripContinuesBitwise) {
  check_round_trip<double>(
      [](Tensor<double> w) {
        return std::make_unique<optim::AdamW<double>>(std::vector{w}, optim::AdamWOptions{.lr = 0.1});
      },
      {"step", "state.0.0.step", "state.0.0.exp_avg", "state.0.0.exp_avg_sq"});
}
TEST(StateDict, SGDMomentumRoundTripContinuesBitwise) {
  check_round_trip<float>(
      [](Tensor<float> w) {
        return std::make_unique<optim::SGD<float>>(std::vector{w}, optim::SGDOptions{.lr = 0.1, .momentum = 0.9});
      },
      {"step", "state.0.0.step", "state.0.0.momentum_buffer"});
}

TEST(StateDict, LoadRejectsMismatches) {
  auto w = fresh_w();
  optim::Adam<double> opt({w}, {.lr = 0.1});
  set_problem_grad(w);
  opt.step();
  auto st = opt.state_dict();
  optim::AdamW<double> other({fresh_w()});
  EXPECT_THROW(other.load_state_dict(st), ValueError);  // kind
  optim::Adam<double> two({fresh_w(), fresh_w()});
  EXPECT_THROW(two.load_state_dict(st), ValueError);  // parameter count
  optim::Adam<double> target({fresh_w()});
  auto bad_shape = st;
  bad_shape.tensors[2].second = zeros<double>({2});
  EXPECT_THROW(target.load_state_dict(bad_shape), ShapeError);
  auto extra = st;
  extra.tensors.emplace_back("state.0.0.exp_avg_max", zeros<double>({3}));
  EXPECT_THROW(target.load_state_dict(extra), ValueError);
  auto bad_step = st;
  bad_step.meta.step = 7;
  EXPECT_THROW(target.load_state_dict(bad_step), ValueError);
  EXPECT_EQ(target.step_count(), 0);  // a failed load changes nothing
  target.load_state_dict(st);
  EXPECT_EQ(target.step_count(), 1);
}

// ------------------------------------------------------------------ convergence

namespace {
// Least squares: minimize mean((X w - y)^2); the answer is (XᵀX)⁻¹Xᵀy.
struct LeastSquares {
  Tensor<double> x, y;
  Eigen::VectorXd solution;
  LeastSquares() {
    Generator gen(11);
    x = randn<double>({32, 3}, gen);
    y = randn<double>({32, 1}, gen);
    Eigen::MatrixXd X = x.eigen();
    Eigen::VectorXd Y = Eigen::Map<Eigen::VectorXd>(y.data(), 32);
    solution = (X.transpose() * X).ldlt().solve(X.transpose() * Y);
  }
  template <class Opt>
  void fit(Opt& opt, Tensor<double>& w, int steps, optim::LRScheduler<double>* sched = nullptr) {
    for (int s = 0; s < steps; ++s) {
      auto loss = mse_loss(matmul(x, w), y);
      opt.zero_grad();
      loss.backward();
      opt.step();
      if (sched) sched->step();
    }
  }
  void expect_solved(const Tensor<double>& w) const {
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(w(i, 0), solution(i), 1e-4) << "component " << i;
  }
};
}  // namespace

TEST(Convergence, SGDMomentumSolvesLeastSquares) {
  LeastSquares ls;
  auto w = zeros<double>({3, 1}).requires_grad_();
  optim::SGD<double> opt({w}, {.lr = 0.05, .momentum = 0.9});
  ls.fit(opt, w, 1000);
  ls.expect_solved(w);
}

TEST(Convergence, AdamSolvesLeastSquares) {
  LeastSquares ls;
  auto w = zeros<double>({3, 1}).requires_grad_();
  optim::Adam<double> opt({w}, {.lr = 0.05});
  optim::LRScheduler<double> sched(opt, optim::CosineWarmup(10, 3000, 1e-3));
  ls.fit(opt, w, 3000, &sched);
  ls.expect_solved(w);
}

TEST(Convergence, AdamWSolvesLeastSquares) {
  // Without decay the fixed point is the least-squares solution (with decay it is shrunk).
  LeastSquares ls;
  auto w = zeros<double>({3, 1}).requires_grad_();
  optim::AdamW<double> opt({w}, {.lr = 0.05, .weight_decay = 0.0});
  optim::LRScheduler<double> sched(opt, optim::CosineWarmup(10, 3000, 1e-3));
  ls.fit(opt, w, 3000, &sched);
  ls.expect_solved(w);
}

// ------------------------------------------------------------------ the PyTorch habit: (params, lr)
TEST(Optimizers, APlainLearningRateMeansTheDefaultsWithThatRate) {
  // AdamW(params, lr) is AdamW(params, {.lr = lr}): PyTorch's weight decay 0.01 included.
  Tensor<double> a = fresh_w(), b = fresh_w();
  optim::AdamW opt_a(std::vector<Tensor<double>>{a}, 0.05);  // class template argument deduction works too
  optim::AdamW<double> opt_b({b}, {.lr = 0.05});
  expect_matches(opt_a, a, ref_adam(5, 0.05, 0.9, 0.999, 1e-8, 1e-2, true), 1e-12);
  expect_matches(opt_b, b, ref_adam(5, 0.05, 0.9, 0.999, 1e-8, 1e-2, true), 1e-12);
  Tensor<double> c = fresh_w();
  optim::Adam<double> adam({c}, 0.05);
  expect_matches(adam, c, ref_adam(5, 0.05, 0.9, 0.999, 1e-8, 0.0, false), 1e-12);
  Tensor<double> d = fresh_w();
  optim::SGD<double> sgd({d}, 0.1);
  expect_matches(sgd, d, ref_sgd(5, 0.1, 0.0, 0.0, 0.0, false), 1e-12);
  EXPECT_EQ(sgd.options().momentum, 0.0);
}
