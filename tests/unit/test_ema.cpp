// The exponential moving average of weights: warm-up decay, values, swapping
// into a module and back, its state dict.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <strata/strata.hpp>
#include <vector>

#include "bitwise_equal.hpp"

using namespace strata;
using strata_test::bitwise_equal;

namespace {
struct Tiny : nn::Module<double> {
  Tensor<double> w, b;
  Tiny() {
    w = register_parameter("weight", from_vector<double>({1.0, 2.0}));
    b = register_parameter("bias", from_vector<double>({-1.0}, Shape{1}));
  }
};
}  // namespace

TEST(EMA, WarmupDecayAndValues) {
  Tiny m;
  optim::EMA<double> ema(m, 0.5);
  // (1+n)/(10+n) for n = 0, 1, 2 is 0.1, 0.1818..., 0.25: below 0.5 so it wins.
  std::vector<double> w_values{3.0, 5.0, 7.0};
  double s = 1.0;
  for (int n = 0; n < 3; ++n) {
    double d = std::min(0.5, (1.0 + n) / (10.0 + n));
    EXPECT_DOUBLE_EQ(ema.current_decay(), d);
    NoGradGuard ng;
    m.w.fill_(w_values[static_cast<std::size_t>(n)]);
    ema.update(m);
    s = d * s + (1.0 - d) * w_values[static_cast<std::size_t>(n)];
    EXPECT_NEAR(ema.shadow()[0].second(0), s, 1e-15);
  }
  EXPECT_EQ(ema.num_updates(), 3);
  EXPECT_NEAR(ema.shadow()[1].second(0), -1.0, 1e-15);  // bias never moved
  // Later the configured decay caps the warm-up: n = 10 gives 11/20 > 0.5.
  for (int n = 3; n < 10; ++n) ema.update(m);
  EXPECT_DOUBLE_EQ(ema.current_decay(), 0.5);
  optim::EMA<double> plain(m, 0.9, false);
  EXPECT_DOUBLE_EQ(plain.current_decay(), 0.9);
}

TEST(EMA, SwapIntoAndRestore) {
  Tiny m;
  optim::EMA<double> ema(m, 0.9, false);
  {
    NoGradGuard ng;
    m.w.fill_(11.0);
  }
  ema.update(m);  // shadow w = 0.9*[1,2] + 0.1*11 = [2.0, 2.9]
  auto orig = m.w.clone().detach();
  {
    auto guard = ema.swap_into(m);
    EXPECT_NEAR(m.w(0), 2.0, 1e-15);
    EXPECT_NEAR(m.w(1), 2.9, 1e-15);
    EXPECT_THROW(ema.update(m), ValueError);
    EXPECT_THROW(static_cast<void>(ema.swap_into(m)), ValueError);
  }
  EXPECT_TRUE(bitwise_equal(m.w, orig));
  EXPECT_NEAR(ema.shadow()[0].second(1), 2.9, 1e-15);
  ema.update(m);  // allowed again
  {
    auto guard = ema.swap_into(m);
    guard.restore();
    EXPECT_TRUE(bitwise_equal(m.w, orig));
  }
  EXPECT_TRUE(bitwise_equal(m.w, orig));
  ema.copy_to(m);
  EXPECT_TRUE(bitwise_equal(m.w, ema.shadow()[0].second));
}

TEST(EMA, StateDictRoundTrip) {
  Tiny m;
  optim::EMA<double> ema(m, 0.99);
  {
    NoGradGuard ng;
    m.w.fill_(4.0);
  }
  ema.update(m);
  ema.update(m);
  auto [tensors, st] = ema.state_dict();
  ASSERT_EQ(tensors.size(), 2u);
  EXPECT_EQ(tensors[0].first, "shadow.weight");
  EXPECT_EQ(tensors[1].first, "shadow.bias");
  EXPECT_EQ(st.num_updates, 2);
  Tiny m2;
  optim::EMA<double> ema2(m2, 0.99);
  ema2.load_state_dict(tensors, st);
  ema.update(m);
  ema2.update(m);
  EXPECT_TRUE(bitwise_equal(ema.shadow()[0].second, ema2.shadow()[0].second));
  EXPECT_EQ(ema2.num_updates(), 3);
  nn::NamedTensors<double> wrong{{"shadow.weight", zeros<double>({3})}, {"shadow.bias", zeros<double>({1})}};
  EXPECT_THROW(ema2.load_state_dict(wrong, st), ShapeError);
}

TEST(EMA, RejectsAnotherModule) {
  Tiny m;
  Generator gen(1);
  nn::Linear<double> lin(2, 1, gen);
  optim::EMA<double> ema(m, 0.9);
  EXPECT_THROW(ema.update(lin), Error);
}
