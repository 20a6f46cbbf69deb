// The guide's gradcheck example (docs/guide/gradcheck.md): an op of our own,
// written once as a template, checked in double precision with gradcheck,
// gradgradcheck and check_rejects; and two broken ops, to show that each check
// catches its kind of mistake. ctest runs it; it exits non-zero, naming the
// check, if any of them fails.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;

namespace {
// softplus(x) = log(1 + exp(x)) with a hand-written backward, sigmoid(x).
// A template, so that training uses the float instance and the checks the
// double one. The backward is made of strata ops on the inputs and the
// gradient, so it has a second derivative too.
template <class T>
Tensor<T> my_softplus(const Tensor<T>& x) {
  check<ShapeError>(x.ndim() >= 1, "my_softplus: expected at least one dimension, got shape ", x.shape());
  return autograd::custom_function<T>(
      "my_softplus", {x}, [](const auto& in) { return log1p(exp(in[0])); },
      [](const auto& in, const auto& /*out*/, const auto& g) { return autograd::Grads<T>{g * sigmoid(in[0])}; });
}

// x² with a backward that forgot the factor 2.
Tensor<double> bad_square(const Tensor<double>& x) {
  return autograd::custom_function<double>(
      "bad_square", {x}, [](const auto& in) { return in[0] * in[0]; },
      [](const auto& in, const auto&, const auto& g) { return autograd::Grads<double>{g * in[0]}; });
}

// exp(x) whose backward uses the (detached) output but still claims a second
// order: its first derivative is right, its second is not.
Tensor<double> exp_claims_second_order(const Tensor<double>& x) {
  return autograd::custom_function<double>(
      "exp_from_output", {x}, [](const auto& in) { return exp(in[0]); },
      [](const auto&, const auto& out, const auto& g) { return autograd::Grads<double>{g * out}; });
}
}  // namespace

int main() {
  Generator gen(7);
  const Tensor<double> x = randn<double>({3, 4}, gen);

  // ---- the op passes all three checks
  GradcheckResult first = gradcheck([](const auto& in) { return my_softplus(in[0]); }, {x});
  std::cout << "my_softplus: " << first << "\n";
  expect(static_cast<bool>(first), "gradcheck of my_softplus");
  GradcheckResult second = gradgradcheck([](const auto& in) { return my_softplus(in[0]); }, {x});
  expect(second.ok, "gradgradcheck of my_softplus");
  // A bad input must be refused with and without autograd.
  GradcheckResult rejects = check_rejects([](const auto& in) { return my_softplus(in[0]); }, {scalar<double>(1.0)});
  expect(rejects.ok, "check_rejects of my_softplus on a 0-d input");

  // Several inputs: every one is differentiated.
  const Tensor<double> y = randn<double>({3, 4}, gen);
  expect(gradcheck([](const auto& in) { return my_softplus(in[0] * in[1]); }, {x, y}).ok, "gradcheck, two inputs");

  // ---- a wrong first derivative: the worst element is reported
  GradcheckResult wrong = gradcheck([](const auto& in) { return bad_square(in[0]); }, {x});
  std::cout << "bad_square: " << wrong << "\n";
  expect(!wrong && wrong.input == 0 && wrong.message.find("gradcheck: input 0 element") == 0,
         "gradcheck catches a wrong backward and names the element");
  expect(std::abs(wrong.analytic * 2.0 - wrong.numeric) < 1e-6, "the analytic value is half the numeric one");

  // ---- a wrong second derivative passes gradcheck and fails gradgradcheck
  auto exp_fn = [](const auto& in) { return exp_claims_second_order(in[0]); };
  expect(gradcheck(exp_fn, {x}).ok, "gradcheck passes a right first derivative");
  GradcheckResult hvp = gradgradcheck(exp_fn, {x});
  std::cout << "exp_from_output: " << hvp << "\n";
  expect(!hvp.ok, "gradgradcheck catches the missing second order");

  // ---- check_rejects fails for a function that accepts what it should refuse
  GradcheckResult accepts = check_rejects([](const auto& in) { return sum(in[0]); }, {scalar<double>(1.0)});
  expect(!accepts.ok && accepts.message == "check_rejects: no strata::Error without autograd",
         "check_rejects reports a function that throws nothing");

  // ---- tolerances are options
  expect(gradcheck([](const auto& in) { return my_softplus(in[0]); }, {x}, {.eps = 1e-5, .atol = 1e-6}).ok,
         "gradcheck with tighter options");

  if (failures) return 1;
  std::printf("gradcheck: all checks passed\n");
  return 0;
}
