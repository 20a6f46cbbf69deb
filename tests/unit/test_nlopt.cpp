// The NLopt bridge: convergence with gradient-based and derivative-free
// algorithms, a closed-form least-squares check, bounds, and error paths.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <strata/optim/nlopt.hpp>
#include <strata/strata.hpp>

#include <cmath>
#include <stdexcept>
#include <string>

namespace {

using strata::Tensor;
using strata::optim::NloptOptions;
using strata::optim::nlopt_minimize;
using strata::optim::ParamBounds;

template <class T>
Tensor<T> rosenbrock(const Tensor<T>& x) {
  auto a = x.slice(0, 0, 1), b = x.slice(0, 1, 2);
  auto one_minus = T(1) - a;
  auto d = b - a * a;
  return strata::sum(one_minus * one_minus + T(100) * d * d);
}

TEST(Nlopt, RosenbrockLbfgsConverges) {
  auto x = strata::tensor<double>({-1.2, 1.0});
  x.requires_grad_();
  NloptOptions o;
  o.algorithm = nlopt::LD_LBFGS;
  o.ftol_rel = 0;
  o.xtol_rel = 1e-14;
  auto r = nlopt_minimize<double>([&] { return rosenbrock(x); }, {x}, o);
  EXPECT_GT(static_cast<int>(r.code), 0) << r.reason;
  EXPECT_NEAR(x(0), 1.0, 1e-6);
  EXPECT_NEAR(x(1), 1.0, 1e-6);
  EXPECT_LT(r.loss, 1e-12);
  EXPECT_GT(r.evaluations, 10);
  EXPECT_FALSE(r.reason.empty());
  // The reported loss is the loss at the parameters left behind.
  EXPECT_NEAR(rosenbrock(x).item(), r.loss, 1e-15);
  EXPECT_FALSE(x.grad().defined());  // no stale gradient of some other point
}

TEST(Nlopt, RosenbrockFloatParameters) {
  auto x = strata::tensor<float>({-1.2f, 1.0f});
  x.requires_grad_();
  NloptOptions o;
  o.algorithm = nlopt::LD_LBFGS;
  auto r = nlopt_minimize<float>([&] { return rosenbrock(x); }, {x}, o);
  EXPECT_NEAR(x(0), 1.0f, 2e-3f) << r.reason;
  EXPECT_NEAR(x(1), 1.0f, 4e-3f) << r.reason;
}

TEST(Nlopt, RosenbrockBobyqaConverges) {
  auto x = strata::tensor<double>({-1.2, 1.0});  // no grad needed
  int seen_with_grad = 0;
  NloptOptions o;
  o.algorithm = nlopt::LN_BOBYQA;
  o.ftol_rel = 0;
  o.xtol_rel = 1e-10;
  o.max_eval = 20000;
  auto r = nlopt_minimize<double>(
      [&] {
        if (strata::is_grad_enabled()) ++seen_with_grad;
        return rosenbrock(x);
      },
      {x}, o);
  EXPECT_GT(static_cast<int>(r.code), 0) << r.reason;
  EXPECT_NEAR(x(0), 1.0, 1e-4);
  EXPECT_NEAR(x(1), 1.0, 1e-4);
  EXPECT_EQ(seen_with_grad, 0);  // derivative-free runs the closure without a graph
}

TEST(Nlopt, CobylaAndMmaAndSlsqpConverge) {
  for (auto alg : {nlopt::LN_COBYLA, nlopt::LD_MMA, nlopt::LD_SLSQP}) {
    auto x = strata::tensor<double>({0.5, -0.5, 2.0});
    x.requires_grad_();
    auto c = strata::tensor<double>({0.3, -1.0, 1.5});
    NloptOptions o;
    o.algorithm = alg;
    o.ftol_rel = 0;
    o.xtol_rel = 1e-10;
    o.max_eval = 5000;
    auto r = nlopt_minimize<double>([&] { return strata::sum((x - c) * (x - c)); }, {x}, o);
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(x(i), c(i), 1e-4) << nlopt::algorithm_name(alg) << ": " << r.reason;
  }
}

TEST(Nlopt, LinearProbeMatchesClosedFormLeastSquares) {
  strata::Generator gen(7);
  const int64_t n = 64, d = 5, k = 3;
  auto X = strata::randn<double>({n, d}, gen);
  auto Wtrue = strata::randn<double>({k, d}, gen);
  auto Y = strata::matmul(X, Wtrue.t()) + 0.1 * strata::randn<double>({n, k}, gen) + 0.5;
  Y = Y.detach().contiguous();
  strata::nn::Linear<double> probe(d, k, gen);
  NloptOptions o;
  o.algorithm = nlopt::LD_LBFGS;
  o.ftol_rel = 0;
  o.xtol_rel = 1e-14;
  auto r = nlopt_minimize<double>([&] { return strata::mse_loss(probe(X), Y); }, probe, o);
  EXPECT_GT(static_cast<int>(r.code), 0) << r.reason;

  // Closed form: [X 1] B = Y in the least-squares sense, B = [Wᵀ; b].
  Eigen::MatrixXd A(n, d + 1), Ye(n, k);
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < d; ++j) A(i, j) = X(i, j);
    A(i, d) = 1.0;
    for (int64_t j = 0; j < k; ++j) Ye(i, j) = Y(i, j);
  }
  Eigen::MatrixXd B = A.colPivHouseholderQr().solve(Ye);
  for (int64_t o_ = 0; o_ < k; ++o_) {
    for (int64_t j = 0; j < d; ++j) EXPECT_NEAR(probe.weight(o_, j), B(j, o_), 1e-6);
    EXPECT_NEAR(probe.bias(o_), B(d, o_), 1e-6);
  }
  double rss = (A * B - Ye).squaredNorm() / static_cast<double>(n * k);
  EXPECT_NEAR(r.loss, rss, 1e-10);
}

TEST(Nlopt, ScalarBoundsRespected) {
  auto x = strata::tensor<double>({-1.2, 1.0});
  x.requires_grad_();
  bool outside = false;
  NloptOptions o;
  o.algorithm = nlopt::LD_LBFGS;
  o.bounds = {ParamBounds::scalar(-2.0, 0.5)};
  auto r = nlopt_minimize<double>(
      [&] {
        if (x(0) < -2.0 || x(0) > 0.5 || x(1) < -2.0 || x(1) > 0.5) outside = true;
        return rosenbrock(x);
      },
      {x}, o);
  EXPECT_FALSE(outside);
  // The constrained minimum of Rosenbrock on this box: a = 0.5 on the bound, b = a² = 0.25.
  EXPECT_NEAR(x(0), 0.5, 1e-6) << r.reason;
  EXPECT_NEAR(x(1), 0.25, 1e-5) << r.reason;
}

TEST(Nlopt, ElementwiseBoundsAndStartClampedIntoBox) {
  auto x = strata::tensor<double>({5.0, -5.0, 0.0});  // start outside the box
  x.requires_grad_();
  auto y = strata::tensor<double>({0.0}, {1});
  y.requires_grad_();
  NloptOptions o;
  o.algorithm = nlopt::LD_MMA;
  o.xtol_rel = 1e-12;
  o.bounds = {ParamBounds::elementwise({-1.0, 1.0, -3.0}, {2.0, 4.0, -2.0}), ParamBounds::scalar(0.25, 10.0)};
  // Unconstrained minimum at 0 for every element.
  nlopt_minimize<double>([&] { return strata::sum(x * x) + strata::sum(y * y); }, {x, y}, o);
  EXPECT_NEAR(x(0), 0.0, 1e-6);
  EXPECT_NEAR(x(1), 1.0, 1e-9);
  EXPECT_NEAR(x(2), -2.0, 1e-9);
  EXPECT_NEAR(y(0), 0.25, 1e-9);
}

TEST(Nlopt, MaxEvalStopsWithReason) {
  auto x = strata::tensor<double>({-1.2, 1.0});
  x.requires_grad_();
  NloptOptions o;
  o.algorithm = nlopt::LN_COBYLA;
  o.max_eval = 7;
  auto r = nlopt_minimize<double>([&] { return rosenbrock(x); }, {x}, o);
  EXPECT_EQ(r.code, nlopt::MAXEVAL_REACHED);
  EXPECT_EQ(r.evaluations, 7);
  EXPECT_NE(r.reason.find("evaluations"), std::string::npos) << r.reason;
}

TEST(Nlopt, LowerAboveUpperIsStrataErrorWithNloptMessage) {
  auto x = strata::tensor<double>({0.0, 0.0});
  x.requires_grad_();
  NloptOptions o;
  o.bounds = {ParamBounds::scalar(1.0, -1.0)};
  try {
    nlopt_minimize<double>([&] { return rosenbrock(x); }, {x}, o);
    FAIL() << "expected an error";
  } catch (const strata::Error& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find("nlopt_minimize"), std::string::npos) << msg;
    EXPECT_NE(msg.find("bounds"), std::string::npos) << msg;  // NLopt's own words
  }
}

TEST(Nlopt, BadBoundsSizeIsValueError) {
  auto x = strata::tensor<double>({0.0, 0.0});
  x.requires_grad_();
  NloptOptions o;
  o.bounds = {ParamBounds::elementwise({0, 0, 0}, {1, 1, 1})};
  EXPECT_THROW(nlopt_minimize<double>([&] { return rosenbrock(x); }, {x}, o), strata::ValueError);
}

TEST(Nlopt, GradientAlgorithmNeedsRequiresGrad) {
  auto x = strata::tensor<double>({0.0, 0.0});
  EXPECT_THROW(nlopt_minimize<double>([&] { return rosenbrock(x); }, {x}), strata::ValueError);
}

TEST(Nlopt, NonScalarLossIsShapeError) {
  auto x = strata::tensor<double>({0.0, 0.0});
  x.requires_grad_();
  EXPECT_THROW(nlopt_minimize<double>([&] { return x * 2.0; }, {x}), strata::ShapeError);
}

TEST(Nlopt, RoundoffLimitedIsErrorUnlessAllowed) {
  // A loss with deterministic noise of 1e-6: BOBYQA's model cannot get below it.
  auto run = [](bool throw_on_roundoff, Tensor<double>& y) {
    y = strata::tensor<double>({1.3, -0.7});
    int k = 0;
    NloptOptions o;
    o.algorithm = nlopt::LN_BOBYQA;
    o.ftol_rel = 0;
    o.throw_on_roundoff = throw_on_roundoff;
    return nlopt_minimize<double>([&] { return strata::sum(y * y) + 1e-6 * ((++k * 7919) % 13); }, {y}, o);
  };
  Tensor<double> y;
  try {
    run(true, y);
    FAIL() << "expected strata::Error";
  } catch (const strata::Error& e) {
    EXPECT_NE(std::string(e.what()).find("roundoff"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::abs(y(0)) + std::abs(y(1)), 1e-2);  // the best point was left in the parameters
  auto r = run(false, y);
  EXPECT_EQ(r.code, nlopt::ROUNDOFF_LIMITED);
  EXPECT_FALSE(static_cast<bool>(r));
  EXPECT_LT(r.loss, 2e-5);
  EXPECT_LT(std::abs(y(0)) + std::abs(y(1)), 1e-2);
}

struct UserError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

TEST(Nlopt, ClosureExceptionPropagatesUnchanged) {
  for (auto alg : {nlopt::LD_LBFGS, nlopt::LN_BOBYQA}) {
    auto x = strata::tensor<double>({-1.2, 1.0});
    x.requires_grad_();
    int calls = 0;
    NloptOptions o;
    o.algorithm = alg;
    try {
      nlopt_minimize<double>(
          [&] {
            if (++calls == 3) throw UserError("data went away");
            return rosenbrock(x);
          },
          {x}, o);
      FAIL() << "expected UserError";
    } catch (const UserError& e) {
      EXPECT_STREQ(e.what(), "data went away");
    }
    EXPECT_EQ(calls, 3);  // NLopt stopped at once
  }
}

TEST(Nlopt, AlgorithmFromName) {
  EXPECT_EQ(strata::optim::nlopt_algorithm_from_name("LD_SLSQP"), nlopt::LD_SLSQP);
  EXPECT_THROW(strata::optim::nlopt_algorithm_from_name("LD_NOPE"), strata::ValueError);
}

}  // namespace
