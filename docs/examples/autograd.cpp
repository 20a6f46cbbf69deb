// The guide's autograd example (docs/guide/autograd.md): gradients of leaves
// and of retained non-leaves, grad mode, detach, double backward, a custom
// function, the in-place rules and anomaly mode. ctest runs it; it exits
// non-zero, naming the check, if any of them fails.
#include <cmath>
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::error_of;
using guide::expect;
using guide::failures;

namespace {
bool contains(const std::string& s, const char* part) { return s.find(part) != std::string::npos; }
bool near(const Tensor<double>& t, const std::vector<double>& want) {
  std::vector<double> v = t.to_vector();
  if (v.size() != want.size()) return false;
  for (std::size_t i = 0; i < v.size(); ++i)
    if (std::fabs(v[i] - want[i]) > 1e-12 * (1 + std::fabs(want[i]))) return false;
  return true;
}

// cube(x) = x³ as a custom function: the backward is written with strata ops
// from the inputs and the gradient, so it can be differentiated again.
Tensor<double> cube(const Tensor<double>& x) {
  return autograd::custom_function<double>(
      "cube", {x}, [](const auto& in) { return in[0] * in[0] * in[0]; },
      [](const auto& in, const auto& /*out*/, const auto& g) {
        return autograd::Grads<double>{g * in[0] * in[0] * 3.0};
      });
}

// exp(x) whose backward reuses the forward's output: right to first order, but
// the output it receives is detached, so it must say it has no second order.
Tensor<double> exp_from_output(const Tensor<double>& x) {
  return autograd::custom_function<double>(
      "exp_from_output", {x}, [](const auto& in) { return exp(in[0]); },
      [](const auto&, const auto& out, const auto& g) { return autograd::Grads<double>{g * out}; },
      {.double_differentiable = false});
}
}  // namespace

int main() {
  // ---- leaves, backward, grad
  Tensor<double> x = from_vector<double>({1, 2, 3}).requires_grad_();
  Tensor<double> y = sum(pow(x, 3.0));
  y.backward();
  expect(near(x.grad(), {3, 12, 27}), "d sum(x³)/dx = 3x²");
  std::ostringstream shown;
  shown << x * 2.0;
  expect(contains(shown.str(), "grad_fn=<mul>"), "a result prints its grad_fn");

  // Gradients accumulate until zero_grad(), as in PyTorch.
  sum(x).backward();
  expect(near(x.grad(), {4, 13, 28}), "gradients accumulate");
  x.zero_grad();

  // ---- a non-leaf keeps its gradient only after retain_grad()
  {
    Tensor<double> h = x * x;
    sum(h * 2.0).backward();
    expect(contains(error_of([&] { (void)h.grad(); }), "call retain_grad()"),
           "grad() of a non-leaf without retain_grad() is an error");
  }
  x.zero_grad();
  {
    Tensor<double> h = x * x;
    h.retain_grad();
    sum(h * 2.0).backward();
    expect(near(h.grad(), {2, 2, 2}), "retain_grad(): d sum(2h)/dh = 2");
  }
  x.zero_grad();

  // ---- a hook sees a leaf's gradient once per pass, every path summed
  {
    std::vector<std::vector<double>> seen;
    const int64_t id = x.register_post_accumulate_grad_hook([&](const Tensor<double>& leaf) {
      seen.push_back(leaf.grad().to_vector());
    });
    sum(x * x + x * 3.0).backward();  // two paths reach x: d/dx = 2x + 3
    expect(seen.size() == 1 && seen[0] == std::vector<double>{5, 7, 9}, "the hook runs once, with 2x + 3");
    x.remove_post_accumulate_grad_hook(id);
  }
  x.zero_grad();

  // ---- a graph is freed by backward unless retain_graph is set
  {
    Tensor<double> l = sum(x * x);
    l.backward({.retain_graph = true});
    l.backward();  // the second pass is allowed because the first retained the graph
    expect(near(x.grad(), {4, 8, 12}), "retain_graph: two passes");
    expect(contains(error_of([&] { l.backward(); }), "already freed"), "a third pass finds the graph freed");
  }
  x.zero_grad();

  // ---- NoGradGuard and detach
  {
    NoGradGuard no_grad;
    expect(!(x * 2.0).requires_grad(), "no graph under NoGradGuard");
  }
  Tensor<double> d = x.detach();
  expect(!d.requires_grad() && d.storage() == x.storage(), "detach(): same storage, no graph");

  // ---- double backward
  {
    Tensor<double> l = sum(pow(x, 3.0));
    l.backward({.create_graph = true});
    Tensor<double> g = x.grad();  // 3x², itself recorded on a graph
    x.zero_grad();                // the leaf lets go of it before the second pass
    sum(g).backward();            // d/dx sum(3x²) = 6x
    expect(near(x.grad(), {6, 12, 18}), "create_graph: second derivative 6x");
  }
  x.zero_grad();

  // ---- custom functions
  {
    Tensor<double> c = cube(x);
    sum(c).backward();
    expect(near(c.detach(), {1, 8, 27}) && near(x.grad(), {3, 12, 27}), "custom cube: value and gradient");
    x.zero_grad();
    Tensor<double> e = sum(exp_from_output(x));
    expect(contains(error_of([&] { e.backward({.create_graph = true}); }), "no double-backward rule"),
           "create_graph through a function without a second order is an error");
  }
  x.zero_grad();

  // ---- in-place rules
  expect(contains(error_of([&] { x.add_(1.0); }), "in-place modification of a tensor that requires grad"),
         "in place on a tensor that requires grad, with grad mode on, is refused");
  {
    NoGradGuard no_grad;  // what an optimizer step does
    x.add_(1.0);
    x.add_(-1.0);
  }
  {
    Tensor<double> w = from_vector<double>({1, 1, 1});  // no grad: in place is allowed on it
    Tensor<double> l = sum(x * w);                      // mul saves w for its backward
    w.mul_(2.0);                                        // ...and this write bumps w's version
    expect(contains(error_of([&] { l.backward(); }), "modified in place after it was saved"),
           "a saved tensor written in place is caught at backward");
  }
  x.zero_grad();

  // ---- anomaly mode
  Tensor<double> at0 = from_vector<double>({0, 1}).requires_grad_();
  sum(sqrt(at0)).backward();  // d sqrt/dx at 0 is inf; without anomaly mode nothing complains
  expect(std::isinf(at0.grad().to_vector()[0]), "without anomaly mode the inf goes through");
  at0.zero_grad();
  {
    DetectAnomalyGuard anomaly;
    expect(contains(error_of([&] { sum(sqrt(at0)).backward(); }), "the backward of sqrt produced a NaN or Inf"),
           "anomaly mode names the backward that made the inf");
    expect(contains(error_of([&] { (void)log(at0); }), "the forward of log produced a NaN or Inf"),
           "anomaly mode names the forward that made the inf");
  }

  if (failures) return 1;
  std::printf("autograd: all checks passed\n");
  return 0;
}
