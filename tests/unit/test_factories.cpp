// Factories and the counter-based generator.
#include <gtest/gtest.h>

#include <cmath>
#include <strata/strata.hpp>

using namespace strata;

TEST(Factories, Constants) {
  EXPECT_EQ(zeros<float>({2, 3}).to_vector(), std::vector<float>(6, 0.0f));
  EXPECT_EQ(ones<int32_t>({4}).to_vector(), std::vector<int32_t>(4, 1));
  EXPECT_EQ(full<double>({2}, 2.5).to_vector(), (std::vector<double>{2.5, 2.5}));
  EXPECT_EQ(arange<int64_t>(2, 11, 3).to_vector(), (std::vector<int64_t>{2, 5, 8}));
  EXPECT_EQ(arange<float>(0, 1, 0.25).numel(), 4);
  EXPECT_EQ(linspace<double>(0, 1, 5).to_vector(), (std::vector<double>{0, 0.25, 0.5, 0.75, 1}));
  auto i = eye<float>(3);
  EXPECT_EQ(i(1, 1), 1.0f);
  EXPECT_EQ(i(1, 2), 0.0f);
  EXPECT_EQ(eye<float>(2, 3).shape(), Shape({2, 3}));
  auto v = from_vector<int64_t>({1, 2, 3, 4, 5, 6}, {2, 3});
  EXPECT_EQ(v(1, 0), 4);
  EXPECT_THROW(from_vector<int64_t>({1, 2, 3}, {2, 2}), ShapeError);
  double raw[] = {1, 2};
  EXPECT_EQ(from_data(raw, {2})(1), 2.0);
  EXPECT_THROW(arange<float>(0, 1, 0), ValueError);
}

TEST(Generator, SameSeedSameNumbers) {
  Generator a(7), b(7), c(8);
  auto x = randn<float>({100}, a);
  auto y = randn<float>({100}, b);
  auto z = randn<float>({100}, c);
  EXPECT_EQ(x.to_vector(), y.to_vector());
  EXPECT_NE(x.to_vector(), z.to_vector());
  // consecutive draws differ, and a restored state repeats them
  auto x2 = randn<float>({100}, a);
  EXPECT_NE(x.to_vector(), x2.to_vector());
  Generator r(0);
  r.set_state(7, 100);
  EXPECT_EQ(randn<float>({100}, r).to_vector(), x2.to_vector());
}

TEST(Generator, DistributionsHaveTheRightMoments) {
  Generator g(3);
  auto u = rand<double>({200000}, g);
  auto n = randn<double>({200000}, g);
  EXPECT_NEAR(mean(u).item(), 0.5, 0.005);
  EXPECT_NEAR(var(u).item(), 1.0 / 12, 0.002);
  EXPECT_GE(min(u).item(), 0.0);
  EXPECT_LT(max(u).item(), 1.0);
  EXPECT_NEAR(mean(n).item(), 0.0, 0.01);
  EXPECT_NEAR(var(n).item(), 1.0, 0.01);
  auto k = randint<int64_t>(-2, 3, {10000}, g);
  EXPECT_EQ(min(k).item(), -2);
  EXPECT_EQ(max(k).item(), 2);
}

TEST(Generator, PhiloxIsACounterFunction) {
  // Element i depends only on (seed, offset + i): a draw of 10 is a prefix of a draw of 20.
  Generator a(11), b(11);
  auto x = rand<float>({10}, a).to_vector();
  auto y = rand<float>({20}, b).to_vector();
  EXPECT_TRUE(std::equal(x.begin(), x.end(), y.begin()));
  EXPECT_EQ(a.offset(), 10u);
  // different keys give unrelated streams
  auto r1 = detail::philox4x32(0, 0, 1), r2 = detail::philox4x32(0, 0, 2);
  EXPECT_NE(r1, r2);
}
