// Gradient clipping: the global norm of every order, its scaling, non-contiguous
// gradients, thread-count independence, and clipping by value.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <strata/strata.hpp>
#include <vector>

#include "bitwise_equal.hpp"

using namespace strata;
using strata_test::bitwise_equal;

TEST(Clip, GradNormReturnsTotalAndScales) {
  auto a = zeros<double>({2}).requires_grad_(), b = zeros<double>({1}).requires_grad_();
  auto c = zeros<double>({4}).requires_grad_();  // no gradient: skipped
  a.set_grad(from_vector<double>({3.0, 4.0}));
  b.set_grad(from_vector<double>({12.0}, Shape{1}));
  double n = optim::clip_grad_norm_<double>({a, b, c}, 6.5);
  EXPECT_DOUBLE_EQ(n, 13.0);
  double coef = 6.5 / (13.0 + 1e-6);
  EXPECT_DOUBLE_EQ(a.grad()(0), 3.0 * coef);
  EXPECT_DOUBLE_EQ(a.grad()(1), 4.0 * coef);
  EXPECT_DOUBLE_EQ(b.grad()(0), 12.0 * coef);
  EXPECT_FALSE(c.grad().defined());
  // Now below the limit: returned, left alone.
  auto before = a.grad().clone();
  EXPECT_NEAR(optim::clip_grad_norm_<double>({a, b}, 100.0), 6.5, 1e-6);
  EXPECT_TRUE(bitwise_equal(a.grad(), before));
}

TEST(Clip, GradNormOtherOrdersAndNonContiguous) {
  Generator gen(2);
  auto p = zeros<double>({3, 2}).requires_grad_();
  auto g = randn<double>({2, 3}, gen).t();
  ASSERT_FALSE(g.is_contiguous());
  p.set_grad(g);
  auto v = g.to_vector();
  double l1 = 0, linf = 0;
  for (double x : v) {
    l1 += std::abs(x);
    linf = std::max(linf, std::abs(x));
  }
  EXPECT_NEAR(optim::clip_grad_norm_<double>({p}, 1e9, 1.0), l1, 1e-12);
  EXPECT_DOUBLE_EQ(optim::clip_grad_norm_<double>({p}, 1e9, std::numeric_limits<double>::infinity()), linf);
  double l3 = 0;
  for (double x : v) l3 += std::pow(std::abs(x), 3.0);
  EXPECT_NEAR(optim::clip_grad_norm_<double>({p}, 0.1, 3.0), std::cbrt(l3), 1e-12);
  double coef = 0.1 / (std::cbrt(l3) + 1e-6);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 2; ++j) EXPECT_NEAR(p.grad()(i, j), v[static_cast<std::size_t>(i * 2 + j)] * coef, 1e-15);
  auto q = zeros<double>({1}).requires_grad_();
  q.set_grad(from_vector<double>({std::nan("")}, Shape{1}));
  EXPECT_THROW(optim::clip_grad_norm_<double>({q}, 1.0, 2.0, true), ValueError);
  EXPECT_TRUE(std::isnan(optim::clip_grad_norm_<double>({q}, 1.0, std::numeric_limits<double>::infinity())));
}

TEST(Clip, GradNormSameForAnyThreadCount) {
  Generator gen(9);
  auto make = [&] {
    std::vector<Tensor<float>> ps;
    for (int64_t n : {70000, 5, 20000}) {
      auto p = zeros<float>({n}).requires_grad_();
      p.set_grad(randn<float>({n}, gen));
      ps.push_back(p);
    }
    return ps;
  };
  auto p1 = make();
  gen.set_state(9, 0);
  auto p2 = make();
  int saved = get_num_threads();
  set_num_threads(1);
  double n1 = optim::clip_grad_norm_<float>(p1, 1.0);
  set_num_threads(2);
  double n2 = optim::clip_grad_norm_<float>(p2, 1.0);
  set_num_threads(saved);
  EXPECT_EQ(std::memcmp(&n1, &n2, sizeof n1), 0);
  double ref = 0;
  gen.set_state(9, 0);
  for (auto& p : make())
    for (float x : p.grad().to_vector()) ref += static_cast<double>(x) * static_cast<double>(x);
  EXPECT_NEAR(n1, std::sqrt(ref), 1e-9 * std::sqrt(ref));
  for (std::size_t k = 0; k < p1.size(); ++k) EXPECT_TRUE(bitwise_equal(p1[k].grad(), p2[k].grad()));
}

TEST(Clip, GradValue) {
  auto p = zeros<double>({4}).requires_grad_();
  auto q = zeros<double>({1}).requires_grad_();
  p.set_grad(from_vector<double>({-3.0, 0.25, 2.0, -0.5}));
  optim::clip_grad_value_<double>({p, q}, 1.0);
  EXPECT_EQ(p.grad().to_vector(), (std::vector<double>{-1.0, 0.25, 1.0, -0.5}));
  EXPECT_FALSE(q.grad().defined());
  EXPECT_THROW(optim::clip_grad_value_<double>({p}, -1.0), ValueError);
}
