// gradcheck must be able to fail. Each test plants a known mistake in the
// backward of a custom function and asserts that gradcheck (or
// gradgradcheck, or check_rejects) reports it, naming the input and element.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include <strata/strata.hpp>

using strata::Tensor;

namespace {

using TD = Tensor<double>;
using Inputs = std::vector<TD>;
using strata::autograd::custom_function;
using strata::autograd::Grads;

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Matrix product from broadcasting ops, so this file does not depend on ops/linalg.hpp:
// a [n,k], b [k,m] -> [n,m].
TD mm(const TD& a, const TD& b) { return strata::sum(a.unsqueeze(2) * b.unsqueeze(0), 1); }

// tanh with a backward scaled by `factor` (1 is correct).
TD scaled_tanh(const TD& x, double factor) {
  return custom_function<double>(
      "scaled_tanh", {x}, [](const Inputs& in) { return strata::tanh(in[0]); },
      [factor](const Inputs& in, const TD&, const TD& g) {
        TD t = strata::tanh(in[0]);  // recomputed: the `out` argument is detached
        return Grads<double>{g * (1.0 - t * t) * factor};
      });
}

// x [r,c] + b [c]; `mistake` picks the planted error in b's gradient.
enum class BiasMistake { none, unreduced, wrong_axis };
TD bias_add(const TD& x, const TD& b, BiasMistake mistake) {
  return custom_function<double>(
      "bias_add", {x, b}, [](const Inputs& in) { return in[0] + in[1]; },
      [mistake](const Inputs&, const TD&, const TD& g) {
        TD gb = mistake == BiasMistake::unreduced    ? g
                : mistake == BiasMistake::wrong_axis ? strata::sum(g, 1)
                                                     : strata::sum(g, 0);
        return Grads<double>{g, gb};
      });
}

// a·b with a planted transpose mistake in one of the gradients.
enum class MatmulMistake { none, db_without_transpose, da_without_transpose };
TD my_matmul(const TD& a, const TD& b, MatmulMistake mistake) {
  return custom_function<double>(
      "my_matmul", {a, b}, [](const Inputs& in) { return mm(in[0], in[1]); },
      [mistake](const Inputs& in, const TD&, const TD& g) {
        const TD& a = in[0];
        const TD& b = in[1];
        TD da = mistake == MatmulMistake::da_without_transpose ? mm(g, b) : mm(g, b.t());  // right: g·Bᵀ
        TD db = mistake == MatmulMistake::db_without_transpose ? mm(a, g) : mm(a.t(), g);  // right: Aᵀ·g
        return Grads<double>{da, db};
      });
}

}  // namespace

TEST(GradcheckSelf, CorrectCustomOpsPass) {
  strata::Generator gen(21);
  TD x = strata::randn<double>({3, 4}, gen).t();  // [4,3], non-contiguous
  ASSERT_FALSE(x.is_contiguous());
  TD b = strata::randn<double>({3}, gen);
  auto r = strata::gradcheck([](const Inputs& in) { return scaled_tanh(in[0], 1.0); }, {x});
  EXPECT_TRUE(r) << r;
  r = strata::gradcheck([](const Inputs& in) { return bias_add(in[0], in[1], BiasMistake::none); }, {x, b});
  EXPECT_TRUE(r) << r;
  TD a = strata::randn<double>({3, 3}, gen), c = strata::randn<double>({3, 3}, gen).t();
  ASSERT_FALSE(c.is_contiguous());
  r = strata::gradcheck([](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::none); }, {a, c});
  EXPECT_TRUE(r) << r;
  EXPECT_EQ(r.message, "");
  // The correct ops are also right to second order.
  r = strata::gradgradcheck([](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::none); }, {a, c});
  EXPECT_TRUE(r) << r;
}

TEST(GradcheckSelf, BackwardOffByOnePercentFails) {
  strata::Generator gen(22);
  TD x = strata::randn<double>({3, 4}, gen);
  auto r = strata::gradcheck([](const Inputs& in) { return scaled_tanh(in[0], 1.01); }, {x});
  EXPECT_FALSE(r);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.input, 0);
  ASSERT_GE(r.index, 0);
  ASSERT_LT(r.index, 12);
  // The reported element is the planted one: analytic is numeric * 1.01.
  EXPECT_NEAR(r.analytic, 1.01 * r.numeric, 1e-6 * std::fabs(r.numeric)) << r;
  std::string where = "input 0 element [" + std::to_string(r.index / 4) + "," + std::to_string(r.index % 4) + "]";
  EXPECT_TRUE(contains(r.message, where)) << r.message;
  EXPECT_TRUE(contains(r.message, "gradcheck")) << r.message;
  // The stream operator prints the failure, not "passed".
  std::ostringstream os;
  os << r;
  EXPECT_EQ(os.str(), r.message);
  // 0.01% is within the default rtol of 1e-3, so that passes: the check is not trivially failing.
  auto close = strata::gradcheck([](const Inputs& in) { return scaled_tanh(in[0], 1.0001); }, {x});
  EXPECT_TRUE(close) << close;
}

TEST(GradcheckSelf, NamesTheExactWrongElement) {
  // Only element [2,1] of the second input gets a wrong gradient.
  TD x = strata::tensor<double>({0.1, 0.2, 0.3, 0.4, 0.5, 0.6}, {3, 2});
  TD y = strata::tensor<double>({1, -1, 2, -2, 0.5, -0.5}, {3, 2});
  auto f = [](const Inputs& in) {
    return custom_function<double>(
        "one_bad_element", {in[0], in[1]}, [](const Inputs& v) { return v[0] * v[1]; },
        [](const Inputs& v, const TD&, const TD& g) {
          TD mask = strata::zeros<double>({3, 2});
          mask.set({2, 1}, 1.0);
          return Grads<double>{g * v[1], g * v[0] + mask * 0.5};
        });
  };
  auto r = strata::gradcheck(f, {x, y});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 1);
  EXPECT_EQ(r.index, 5);
  EXPECT_NEAR(r.analytic - r.numeric, 0.5, 1e-6);
  EXPECT_TRUE(contains(r.message, "input 1 element [2,1]")) << r.message;
}

TEST(GradcheckSelf, ForgottenBroadcastReductionIsAShapeError) {
  strata::Generator gen(23);
  TD x = strata::randn<double>({4, 3}, gen), b = strata::randn<double>({3}, gen);
  // custom_function checks gradient shapes, so the mistake surfaces as a ShapeError
  // (thrown through gradcheck) rather than as a failed comparison.
  bool threw = false;
  try {
    auto r = strata::gradcheck([](const Inputs& in) { return bias_add(in[0], in[1], BiasMistake::unreduced); },
                               {x, b});
    ADD_FAILURE() << "gradcheck returned instead of throwing: " << r;
  } catch (const strata::ShapeError& e) {
    threw = true;
    std::string msg = e.what();
    EXPECT_TRUE(contains(msg, "bias_add")) << msg;
    EXPECT_TRUE(contains(msg, "input 1")) << msg;
    EXPECT_TRUE(contains(msg, "[4,3]")) << msg;
    EXPECT_TRUE(contains(msg, "expected [3]")) << msg;
  }
  EXPECT_TRUE(threw);
}

TEST(GradcheckSelf, ReductionOverWrongAxisFails) {
  // Square input, so summing over the wrong axis still gives b's shape but wrong values.
  strata::Generator gen(24);
  TD x = strata::randn<double>({3, 3}, gen), b = strata::randn<double>({3}, gen);
  auto r = strata::gradcheck([](const Inputs& in) { return bias_add(in[0], in[1], BiasMistake::wrong_axis); },
                             {x, b});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 1);  // x's gradient is right; b's is not
  ASSERT_GE(r.index, 0);
  EXPECT_TRUE(contains(r.message, "input 1 element [" + std::to_string(r.index) + "]")) << r.message;
}

TEST(GradcheckSelf, WrongTransposeFails) {
  strata::Generator gen(25);
  TD a = strata::randn<double>({3, 3}, gen), b = strata::randn<double>({3, 3}, gen);
  auto r = strata::gradcheck(
      [](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::db_without_transpose); }, {a, b});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 1);
  ASSERT_GE(r.index, 0);
  std::string where = "input 1 element [" + std::to_string(r.index / 3) + "," + std::to_string(r.index % 3) + "]";
  EXPECT_TRUE(contains(r.message, where)) << r.message;

  r = strata::gradcheck(
      [](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::da_without_transpose); }, {a, b});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 0);
  EXPECT_TRUE(contains(r.message, "input 0 element [")) << r.message;

  // Non-square b: the forgotten transpose A·g still has b's shape [3,2] when a is square.
  TD b2 = strata::randn<double>({3, 2}, gen);
  r = strata::gradcheck(
      [](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::db_without_transpose); }, {a, b2});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 1);
  r = strata::gradcheck([](const Inputs& in) { return my_matmul(in[0], in[1], MatmulMistake::none); }, {a, b2});
  EXPECT_TRUE(r) << r;
}

TEST(GradcheckSelf, NaNGradientFails) {
  TD x = strata::tensor<double>({0.5, 1.5});
  auto r = strata::gradcheck(
      [](const Inputs& in) {
        return custom_function<double>(
            "nan_grad", {in[0]}, [](const Inputs& v) { return v[0] * 2.0; },
            [](const Inputs&, const TD&, const TD& g) { return Grads<double>{g * std::nan("")}; });
      },
      {x});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.input, 0);
  EXPECT_TRUE(std::isnan(r.analytic));
  EXPECT_TRUE(contains(r.message, "input 0 element [")) << r.message;
}

TEST(GradcheckSelf, GradgradcheckCatchesNonDifferentiableBackward) {
  // First derivative right, but computed from a detached input, so the second derivative is lost.
  auto f = [](const Inputs& in) {
    return custom_function<double>(
        "tanh_detached_backward", {in[0]}, [](const Inputs& v) { return strata::tanh(v[0]); },
        [](const Inputs& v, const TD&, const TD& g) {
          TD t = strata::tanh(v[0].detach());
          return Grads<double>{g * (1.0 - t * t)};
        });
  };
  strata::Generator gen(26);
  TD x = strata::randn<double>({2, 3}, gen);
  auto first = strata::gradcheck(f, {x});
  EXPECT_TRUE(first) << first;
  auto second = strata::gradgradcheck(f, {x});
  EXPECT_FALSE(second);
  EXPECT_EQ(second.input, 0);
  EXPECT_TRUE(contains(second.message, "gradgradcheck")) << second.message;
  EXPECT_TRUE(contains(second.message, "input 0 element [")) << second.message;
  // The same loss through the `out` argument, which custom_function passes detached.
  auto via_out = [](const Inputs& in) {
    return custom_function<double>(
        "tanh_backward_from_out", {in[0]}, [](const Inputs& v) { return strata::tanh(v[0]); },
        [](const Inputs&, const TD& out, const TD& g) { return Grads<double>{g * (1.0 - out * out)}; });
  };
  EXPECT_TRUE(strata::gradcheck(via_out, {x}));
  EXPECT_FALSE(strata::gradgradcheck(via_out, {x}));
  // The correct op passes gradgradcheck.
  auto good = strata::gradgradcheck([](const Inputs& in) { return scaled_tanh(in[0], 1.0); }, {x});
  EXPECT_TRUE(good) << good;
}

TEST(GradcheckSelf, CheckRejectsCatchesValidationOnOnePathOnly) {
  TD neg = strata::tensor<double>({1, -1});
  // Validates always: passes.
  auto always = [](const Inputs& in) {
    strata::check<strata::ValueError>(strata::min(in[0]).item() > 0, "safe_log: input must be positive");
    return strata::log(in[0]);
  };
  auto r = strata::check_rejects(always, {neg});
  EXPECT_TRUE(r) << r;
  // Validates only when no graph is recorded: caught.
  auto only_without_grad = [](const Inputs& in) {
    if (!in[0].requires_grad())
      strata::check<strata::ValueError>(strata::min(in[0]).item() > 0, "safe_log: input must be positive");
    return strata::log(in[0]);
  };
  r = strata::check_rejects(only_without_grad, {neg});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.message, "check_rejects: no strata::Error with autograd (forward or backward)");
  // Validates only on the gradient path: caught.
  auto only_with_grad = [](const Inputs& in) {
    if (strata::is_grad_enabled() && in[0].requires_grad())
      strata::check<strata::ValueError>(strata::min(in[0]).item() > 0, "safe_log: input must be positive");
    return strata::log(in[0]);
  };
  r = strata::check_rejects(only_with_grad, {neg});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.message, "check_rejects: no strata::Error without autograd");
  // Validating in the backward counts for the autograd path, but not for the plain one.
  auto in_backward = [](const Inputs& in) {
    return custom_function<double>(
        "checks_in_backward", {in[0]}, [](const Inputs& v) { return v[0] * 1.0; },
        [](const Inputs& v, const TD&, const TD& g) {
          strata::check<strata::ValueError>(strata::min(v[0]).item() > 0, "checks_in_backward: input must be positive");
          return Grads<double>{g};
        });
  };
  r = strata::check_rejects(in_backward, {neg});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.message, "check_rejects: no strata::Error without autograd");
  // Never validating is caught at the first path.
  r = strata::check_rejects([](const Inputs& in) { return strata::log(in[0]); }, {neg});
  EXPECT_FALSE(r);
  EXPECT_EQ(r.message, "check_rejects: no strata::Error without autograd");
  // A built-in op's shape check works on both paths.
  r = strata::check_rejects([](const Inputs& in) { return in[0] + in[1]; },
                            {strata::zeros<double>({2}), strata::zeros<double>({3})});
  EXPECT_TRUE(r) << r;
}

TEST(GradcheckSelf, RejectsExpandedInputs) {
  TD e = strata::tensor<double>({1, 2}).expand({3, 2});
  EXPECT_THROW((void)strata::gradcheck([](const Inputs& in) { return in[0] * 2.0; }, {e}), strata::ValueError);
}
