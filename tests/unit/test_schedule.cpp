// Schedules: values at key steps, the GeoLAM loss-weight ramp, LRScheduler on
// parameter groups, and state dicts.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <strata/strata.hpp>

using namespace strata;

TEST(Schedule, Constant) {
  optim::Constant c(0.3);
  EXPECT_EQ(c(0), 0.3);
  EXPECT_EQ(c(1000000), 0.3);
  EXPECT_THROW(c(-1), ValueError);
}

TEST(Schedule, LinearWarmup) {
  optim::LinearWarmup w(10);
  EXPECT_DOUBLE_EQ(w(0), 0.0);
  EXPECT_DOUBLE_EQ(w(5), 0.5);
  EXPECT_DOUBLE_EQ(w(9), 0.9);
  EXPECT_DOUBLE_EQ(w(10), 1.0);
  EXPECT_DOUBLE_EQ(w(500), 1.0);
  optim::LinearWarmup from(4, 0.2);
  EXPECT_DOUBLE_EQ(from(0), 0.2);
  EXPECT_DOUBLE_EQ(from(2), 0.6);
  EXPECT_DOUBLE_EQ(from(4), 1.0);
  EXPECT_DOUBLE_EQ(optim::LinearWarmup(0)(0), 1.0);  // no warm-up at all
}

TEST(Schedule, CosineWithWarmup) {
  optim::CosineWarmup c(100, 1100, 0.1);
  EXPECT_DOUBLE_EQ(c(0), 0.0);    // warm-up start
  EXPECT_DOUBLE_EQ(c(50), 0.5);
  EXPECT_DOUBLE_EQ(c(100), 1.0);  // warm-up end: the peak
  EXPECT_DOUBLE_EQ(c(600), 0.1 + 0.9 * 0.5);  // cosine midpoint: halfway between peak and floor
  double quarter = 0.1 + 0.9 * 0.5 * (1.0 + std::cos(std::numbers::pi * 0.25));
  EXPECT_DOUBLE_EQ(c(350), quarter);
  EXPECT_NEAR(c(1100), 0.1, 1e-15);  // end
  EXPECT_DOUBLE_EQ(c(5000), 0.1);  // after the end: the floor
  EXPECT_GT(c(101), c(102));       // decreasing after the peak
  EXPECT_THROW(optim::CosineWarmup(10, 10), ValueError);
}

TEST(Schedule, StepDecay) {
  optim::StepDecay s(30, 0.1);
  EXPECT_DOUBLE_EQ(s(0), 1.0);
  EXPECT_DOUBLE_EQ(s(29), 1.0);
  EXPECT_DOUBLE_EQ(s(30), 0.1);
  EXPECT_DOUBLE_EQ(s(59), 0.1);
  EXPECT_NEAR(s(60), 0.01, 1e-17);
  EXPECT_THROW(optim::StepDecay(0, 0.5), ValueError);
}

TEST(Schedule, PiecewiseLinear) {
  optim::PiecewiseLinear p({{10, 2.0}, {20, 4.0}, {40, 0.0}});
  EXPECT_EQ(p(0), 2.0);
  EXPECT_EQ(p(10), 2.0);
  EXPECT_DOUBLE_EQ(p(15), 3.0);
  EXPECT_EQ(p(20), 4.0);
  EXPECT_DOUBLE_EQ(p(30), 2.0);
  EXPECT_EQ(p(40), 0.0);
  EXPECT_EQ(p(1000), 0.0);
  optim::PiecewiseLinear jump({{0, 1.0}, {5, 1.0}, {5, 0.25}});
  EXPECT_EQ(jump(4), 1.0);
  EXPECT_EQ(jump(5), 0.25);
  EXPECT_EQ(jump(6), 0.25);
  EXPECT_THROW(optim::PiecewiseLinear({}), ValueError);
  EXPECT_THROW(optim::PiecewiseLinear({{5, 0.0}, {4, 1.0}}), ValueError);
}

TEST(Schedule, GeoLAMRampHoldsThenRampsToOne) {
  // Hold the geometric loss weight at 0 for 1000 steps, ramp to 1 by step 3000.
  optim::ScheduledValue w(optim::PiecewiseLinear::ramp(1000, 3000));
  EXPECT_EQ(w.value(), 0.0);
  for (int i = 0; i < 999; ++i) w.step();
  EXPECT_EQ(w.value(), 0.0);  // step 999
  w.step();
  EXPECT_EQ(w.value(), 0.0);  // step 1000: the ramp starts here
  w.step();
  EXPECT_DOUBLE_EQ(w.value(), 1.0 / 2000.0);
  for (int i = 0; i < 999; ++i) w.step();
  EXPECT_DOUBLE_EQ(w.value(), 0.5);  // step 2000
  auto st = w.state_dict();
  EXPECT_EQ(st.step, 2000);
  for (int i = 0; i < 1000; ++i) w.step();
  EXPECT_EQ(w.value(), 1.0);  // step 3000
  w.step();
  EXPECT_EQ(w.value(), 1.0);
  // A restored copy resumes where it was saved.
  optim::ScheduledValue r(optim::PiecewiseLinear::ramp(1000, 3000));
  r.load_state_dict(st);
  EXPECT_DOUBLE_EQ(r.value(), 0.5);
  r.step();
  EXPECT_DOUBLE_EQ(r.value(), 1001.0 / 2000.0);
}

TEST(LRScheduler, AppliesToEachGroupFromItsBaseLr) {
  auto a = zeros<double>({2}).requires_grad_(), b = zeros<double>({2}).requires_grad_();
  std::vector<optim::ParamGroup<double>> groups{{{a}, 0.1}, {{b}, 0.01}};
  optim::AdamW<double> opt(groups);
  optim::LRScheduler<double> sched(opt, optim::CosineWarmup(4, 12));
  EXPECT_EQ(sched.base_lrs(), (std::vector<double>{0.1, 0.01}));
  EXPECT_DOUBLE_EQ(opt.param_groups()[0].lr, 0.0);  // applied at construction: step 0
  EXPECT_DOUBLE_EQ(opt.param_groups()[1].lr, 0.0);
  for (int i = 0; i < 2; ++i) sched.step();
  EXPECT_DOUBLE_EQ(opt.param_groups()[0].lr, 0.05);
  EXPECT_DOUBLE_EQ(opt.param_groups()[1].lr, 0.005);
  for (int i = 0; i < 2; ++i) sched.step();
  EXPECT_DOUBLE_EQ(opt.param_groups()[0].lr, 0.1);
  EXPECT_DOUBLE_EQ(sched.last_lr()[1], 0.01);
  for (int i = 0; i < 4; ++i) sched.step();  // step 8: cosine midpoint
  EXPECT_DOUBLE_EQ(opt.param_groups()[0].lr, 0.05);
  EXPECT_EQ(sched.step_count(), 8);

  // state_dict: a fresh scheduler on a fresh optimizer resumes the same lrs.
  auto st = sched.state_dict();
  optim::AdamW<double> opt2(std::vector<optim::ParamGroup<double>>{{{a.clone().detach().requires_grad_()}, 0.1},
                                                                    {{b.clone().detach().requires_grad_()}, 0.01}});
  optim::LRScheduler<double> sched2(opt2, optim::CosineWarmup(4, 12));
  sched2.load_state_dict(st);
  for (int i = 0; i < 3; ++i) {
    sched.step();
    sched2.step();
    EXPECT_EQ(opt.param_groups()[0].lr, opt2.param_groups()[0].lr);
    EXPECT_EQ(opt.param_groups()[1].lr, opt2.param_groups()[1].lr);
  }
  EXPECT_NEAR(opt2.param_groups()[0].lr, 0.1 * 0.5 * (1.0 + std::cos(std::numbers::pi * 7.0 / 8.0)), 1e-15);
  EXPECT_THROW(sched2.load_state_dict({3, {0.1}}), ValueError);
}

TEST(LRScheduler, StepDecayChangesTheUpdate) {
  // The scheduled lr is the one the optimizer uses: SGD with lr 1 on grad 1.
  auto w = zeros<double>({1}).requires_grad_();
  optim::SGD<double> opt({w}, {.lr = 1.0});
  optim::LRScheduler<double> sched(opt, optim::StepDecay(2, 0.5));
  double expect = 0.0;
  for (int s = 0; s < 6; ++s) {
    w.set_grad(ones<double>({1}));
    opt.step();
    expect -= std::pow(0.5, s / 2);
    sched.step();
    EXPECT_DOUBLE_EQ(w(0), expect) << "step " << s;
  }
}
