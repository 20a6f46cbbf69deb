// Double backward: backward({.create_graph = true}) records the backward pass,
// so differentiating a gradient again gives Hessian-vector products. Checked
// against central differences of the gradient, against closed-form Hessians,
// and with strata::gradgradcheck.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "autograd_helpers.hpp"
#if __has_include(<strata/ops/linalg.hpp>)
#include <strata/ops/linalg.hpp>
#define STRATA_TEST_HAVE_MATMUL 1
#endif
#if __has_include(<strata/ops/softmax.hpp>)
#include <strata/ops/softmax.hpp>
#define STRATA_TEST_HAVE_SOFTMAX 1
#endif

using strata::Tensor;

namespace {

using strata_test::error_of;

using TD = Tensor<double>;
using Inputs = std::vector<TD>;
using Fn = std::function<TD(const Inputs&)>;

Inputs leaves_of(const Inputs& xs) {
  Inputs out;
  for (const auto& x : xs) out.push_back(x.detach().clone().requires_grad_());
  return out;
}

// Gradient of the scalar f at xs (plain backward).
Inputs grad_at(const Fn& f, const Inputs& xs) {
  Inputs l = leaves_of(xs);
  f(l).backward();
  Inputs g;
  for (auto& x : l) g.push_back(x.grad().defined() ? x.grad() : strata::zeros<double>(x.shape()));
  return g;
}

// H·v by double backward: grad with create_graph, form <grad, v>, backpropagate it.
Inputs hvp(const Fn& f, const Inputs& xs, const Inputs& v) {
  Inputs l = leaves_of(xs);
  f(l).backward({.create_graph = true});
  TD dot;
  for (std::size_t i = 0; i < l.size(); ++i) {
    TD g = l[i].grad();
    l[i].zero_grad();
    if (!g.defined() || !g.requires_grad()) continue;  // f is at most linear in this input
    TD term = strata::sum(g * v[i]);
    dot = dot.defined() ? dot + term : term;
  }
  if (dot.defined()) dot.backward();
  Inputs out;
  for (auto& x : l) out.push_back(x.grad().defined() ? x.grad() : strata::zeros<double>(x.shape()));
  return out;
}

// (grad(x + eps v) - grad(x - eps v)) / 2 eps
Inputs hvp_numeric(const Fn& f, const Inputs& xs, const Inputs& v, double eps = 1e-6) {
  Inputs plus, minus;
  {
    strata::NoGradGuard ng;
    for (std::size_t i = 0; i < xs.size(); ++i) {
      plus.push_back(xs[i] + v[i] * eps);
      minus.push_back(xs[i] - v[i] * eps);
    }
  }
  Inputs gp = grad_at(f, plus), gm = grad_at(f, minus), out;
  strata::NoGradGuard ng;
  for (std::size_t i = 0; i < xs.size(); ++i) out.push_back((gp[i] - gm[i]) / (2 * eps));
  return out;
}

void expect_close(const TD& got, const TD& want, double tol, const std::string& what) {
  ASSERT_TRUE(got.defined()) << what;
  ASSERT_EQ(got.shape(), want.shape()) << what;
  std::vector<double> a = got.to_vector(), b = want.to_vector();
  for (std::size_t j = 0; j < a.size(); ++j)
    EXPECT_NEAR(a[j], b[j], tol * (1 + std::fabs(b[j]))) << what << " element " << j;
}

using strata_test::cube;

}  // namespace

TEST(DoubleBackward, ClosedFormHessianOfXXY) {
  // f = sum(x^2 y): d2f/dx2 = 2y, d2f/dxdy = 2x, d2f/dy2 = 0, all elementwise.
  Fn f = [](const Inputs& in) { return strata::sum(in[0] * in[0] * in[1]); };
  TD x = strata::tensor<double>({1, -2, 0.5}), y = strata::tensor<double>({3, 0.25, -1});
  TD vx = strata::tensor<double>({1, 2, -1}), vy = strata::tensor<double>({-0.5, 1, 4});
  Inputs h = hvp(f, {x, y}, {vx, vy});
  // (Hv)_x = 2y vx + 2x vy, (Hv)_y = 2x vx; exact in floating point for these values.
  std::vector<double> hx = h[0].to_vector(), hy = h[1].to_vector();
  std::vector<double> want_x = {2 * 3 * 1 + 2 * 1 * -0.5, 2 * 0.25 * 2 + 2 * -2 * 1, 2 * -1 * -1 + 2 * 0.5 * 4};
  std::vector<double> want_y = {2 * 1 * 1, 2 * -2 * 2, 2 * 0.5 * -1};
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_DOUBLE_EQ(hx[i], want_x[i]) << i;
    EXPECT_DOUBLE_EQ(hy[i], want_y[i]) << i;
  }
  // Unit vectors pick out the Hessian's columns: e_x0 gives d2f/dx0^2 = 2 y0 and d2f/dy0 dx0 = 2 x0.
  TD e0 = strata::tensor<double>({1, 0, 0}), zero = strata::zeros<double>({3});
  Inputs col = hvp(f, {x, y}, {e0, zero});
  EXPECT_EQ(col[0].to_vector(), (std::vector<double>{6, 0, 0}));
  EXPECT_EQ(col[1].to_vector(), (std::vector<double>{2, 0, 0}));
}

TEST(DoubleBackward, HvpMatchesFiniteDifferencesAndClosedForm) {
  // f = sum(x^2 y + exp(x y)): cross terms from both summands.
  Fn f = [](const Inputs& in) { return strata::sum(in[0] * in[0] * in[1] + strata::exp(in[0] * in[1])); };
  strata::Generator gen(11);
  TD x = strata::randn<double>({2, 3}, gen), y = strata::randn<double>({2, 3}, gen);
  TD vx = strata::randn<double>({2, 3}, gen), vy = strata::randn<double>({2, 3}, gen);
  Inputs h = hvp(f, {x, y}, {vx, vy});
  Inputs n = hvp_numeric(f, {x, y}, {vx, vy});
  expect_close(h[0], n[0], 1e-6, "Hv_x vs finite differences");
  expect_close(h[1], n[1], 1e-6, "Hv_y vs finite differences");
  // Closed form: e = exp(xy); Hxx = 2y + y^2 e, Hxy = 2x + (1 + xy) e, Hyy = x^2 e.
  strata::NoGradGuard ng;
  TD e = strata::exp(x * y);
  TD hxx = y * 2.0 + y * y * e, hxy = x * 2.0 + (x * y + 1.0) * e, hyy = x * x * e;
  expect_close(h[0], hxx * vx + hxy * vy, 1e-12, "Hv_x vs closed form");
  expect_close(h[1], hxy * vx + hyy * vy, 1e-12, "Hv_y vs closed form");
}

TEST(DoubleBackward, GradgradcheckCrossTermsAndBroadcast) {
  strata::Generator gen(12);
  TD x = strata::randn<double>({4, 3}, gen).t();  // non-contiguous [3,4]
  ASSERT_FALSE(x.is_contiguous());
  TD y = strata::randn<double>({3, 4}, gen);
  auto r = strata::gradgradcheck(
      [](const Inputs& in) { return strata::sum(in[0] * in[0] * in[1] + strata::exp(in[0] * in[1])); }, {x, y});
  EXPECT_TRUE(r) << r;
  // A broadcast bias [4] against [3,4]: its Hessian block sums over rows.
  TD b = strata::randn<double>({4}, gen);
  r = strata::gradgradcheck([](const Inputs& in) { return strata::sum(strata::tanh(in[0] * in[1] + in[1])); },
                            {x, b});
  EXPECT_TRUE(r) << r;
  r = strata::gradcheck([](const Inputs& in) { return strata::sum(strata::tanh(in[0] * in[1] + in[1])); }, {x, b});
  EXPECT_TRUE(r) << r;
}

TEST(DoubleBackward, SumAndMeanCompositions) {
  strata::Generator gen(13);
  TD x = strata::randn<double>({3, 4}, gen);
  TD y = strata::randn<double>({3, 4}, gen).slice(1, 0, 4, 2);  // [3,2], non-contiguous
  ASSERT_FALSE(y.is_contiguous());
  // Products of reductions along different axes couple every element with every other.
  Fn f = [](const Inputs& in) {
    TD a = strata::mean(in[0] * in[0], 1);  // [3]
    TD b = strata::sum(in[0], 1);           // [3]
    TD c = strata::sum(in[1], 1, true);     // [3,1]
    return strata::sum(a * b) + strata::mean(strata::sum(in[0], 0) * strata::sum(in[0], 0)) +
           strata::sum(c * c * strata::mean(in[0], 1, true));
  };
  auto r = strata::gradgradcheck(f, {x, y});
  EXPECT_TRUE(r) << r;
  Inputs v = {strata::randn<double>({3, 4}, gen), strata::randn<double>({3, 2}, gen)};
  Inputs h = hvp(f, {x, y}, v), n = hvp_numeric(f, {x, y}, v);
  expect_close(h[0], n[0], 1e-6, "Hv_x");
  expect_close(h[1], n[1], 1e-6, "Hv_y");
}

TEST(DoubleBackward, ElementwiseOps) {
  strata::Generator gen(14);
  TD x = strata::randn<double>({2, 3}, gen);
  TD pos = strata::rand<double>({2, 3}, gen) + 0.5;  // log and pow need positive inputs
  TD z = strata::randn<double>({3}, gen);
  struct Case {
    const char* name;
    Fn f;
  };
  std::vector<Case> cases = {
      {"sigmoid", [](const Inputs& in) { return strata::sum(strata::sigmoid(in[0] * in[1]) * in[2]); }},
      {"log", [](const Inputs& in) { return strata::sum(strata::log(in[1] * in[1] + in[1]) * in[0]); }},
      {"div", [](const Inputs& in) { return strata::sum(in[0] / in[1] + in[2] / (in[1] + 1.0)); }},
      {"pow tensor", [](const Inputs& in) { return strata::sum(strata::pow(in[1], in[0])); }},
      {"pow scalar", [](const Inputs& in) { return strata::sum(strata::pow(in[1], 2.5) * in[2]); }},
      {"tanh", [](const Inputs& in) { return strata::sum(strata::tanh(in[0] * in[2]) * in[1]); }},
      {"sqrt rsqrt", [](const Inputs& in) { return strata::sum(strata::sqrt(in[1]) * strata::rsqrt(in[1] + in[0] * in[0])); }},
      {"gelu silu", [](const Inputs& in) { return strata::sum(strata::gelu(in[0]) * strata::silu(in[2])); }},
  };
  for (const auto& c : cases) {
    auto r = strata::gradgradcheck(c.f, {x, pos, z});
    EXPECT_TRUE(r) << c.name << ": " << r;
    Inputs v = {strata::randn<double>({2, 3}, gen), strata::randn<double>({2, 3}, gen),
                strata::randn<double>({3}, gen)};
    Inputs h = hvp(c.f, {x, pos, z}, v), n = hvp_numeric(c.f, {x, pos, z}, v);
    for (std::size_t i = 0; i < 3; ++i) expect_close(h[i], n[i], 1e-5, std::string(c.name) + " input " + std::to_string(i));
  }
}

// gelu, layer_norm and rms_norm have fused backward kernels that are not
// differentiable; under create_graph they use their composite rules instead.
// Both give the same first derivatives, and only the second is a graph.
TEST(DoubleBackward, FusedKernelsFallBackToCompositeRulesUnderCreateGraph) {
  strata::Generator gen(21);
  TD x = strata::randn<double>({4, 5}, gen), w = strata::randn<double>({5}, gen), b = strata::randn<double>({5}, gen);
  std::vector<std::pair<const char*, Fn>> cases = {
      {"gelu", [](const Inputs& in) { return strata::sum(strata::gelu(in[0]) * in[1]); }},
      {"layer_norm", [](const Inputs& in) { return strata::sum(strata::tanh(strata::layer_norm(in[0], strata::Shape{5}, in[1], in[2]))); }},
      {"layer_norm plain", [](const Inputs& in) { return strata::sum(strata::tanh(strata::layer_norm(in[0], strata::Shape{5})) * in[1]); }},
      {"rms_norm", [](const Inputs& in) { return strata::sum(strata::tanh(strata::rms_norm(in[0], strata::Shape{5}, in[1])) + in[2]); }},
  };
  for (const auto& [name, f] : cases) {
    SCOPED_TRACE(name);
    std::vector<Inputs> grads;
    for (bool create : {false, true}) {
      Inputs in = {x.detach().requires_grad_(), w.detach().requires_grad_(), b.detach().requires_grad_()};
      f(in).backward({.retain_graph = false, .create_graph = create});
      EXPECT_EQ(in[0].grad().requires_grad(), create);
      grads.push_back({in[0].grad(), in[1].grad()});
      // A create_graph gradient held by its leaf is a reference cycle (leaf -> grad -> graph -> leaf),
      // as in PyTorch: drop it, or LeakSanitizer reports the graph.
      for (auto& t : in) t.zero_grad();
    }
    expect_close(grads[0][0], grads[1][0], 1e-12, "dx");
    expect_close(grads[0][1], grads[1][1], 1e-12, "dw");
    auto r = strata::gradgradcheck(f, {x, w, b});
    EXPECT_TRUE(r) << r;
  }
}

#ifdef STRATA_TEST_HAVE_MATMUL
TEST(DoubleBackward, TanhOfMatmul) {
  strata::Generator gen(15);
  TD a = strata::randn<double>({3, 4}, gen).t();  // [4,3], non-contiguous
  ASSERT_FALSE(a.is_contiguous());
  TD x = strata::randn<double>({3}, gen);
  TD xm = strata::randn<double>({3, 2}, gen);
  Fn fv = [](const Inputs& in) { return strata::sum(strata::tanh(strata::matmul(in[0], in[1]))); };
  auto r = strata::gradgradcheck(fv, {a, x});
  EXPECT_TRUE(r) << r;
  r = strata::gradgradcheck(fv, {a, xm});
  EXPECT_TRUE(r) << r;
  Inputs v = {strata::randn<double>({4, 3}, gen), strata::randn<double>({3, 2}, gen)};
  Inputs h = hvp(fv, {a, xm}, v), n = hvp_numeric(fv, {a, xm}, v);
  expect_close(h[0], n[0], 1e-6, "Hv_A");
  expect_close(h[1], n[1], 1e-6, "Hv_x");
  // Closed form for the x block with A fixed: H = A^T diag(-2 t (1 - t^2)) A, t = tanh(A x).
  TD xv = strata::tensor<double>({0.3, -0.2, 0.5}), vv = strata::tensor<double>({1, 2, -1});
  TD ac = a.contiguous();
  Inputs hx = hvp([ac](const Inputs& in) { return strata::sum(strata::tanh(strata::matmul(ac, in[0]))); }, {xv},
                  {vv});
  std::vector<double> A = ac.to_vector(), X = xv.to_vector(), V = vv.to_vector(), want(3, 0.0);
  for (int i = 0; i < 4; ++i) {
    double u = 0, av = 0;
    for (int j = 0; j < 3; ++j) {
      u += A[static_cast<std::size_t>(i * 3 + j)] * X[static_cast<std::size_t>(j)];
      av += A[static_cast<std::size_t>(i * 3 + j)] * V[static_cast<std::size_t>(j)];
    }
    double t = std::tanh(u), d2 = -2 * t * (1 - t * t);
    for (int k = 0; k < 3; ++k) want[static_cast<std::size_t>(k)] += A[static_cast<std::size_t>(i * 3 + k)] * d2 * av;
  }
  expect_close(hx[0], strata::from_vector(want), 1e-12, "Hv closed form");
}
#endif

#ifdef STRATA_TEST_HAVE_SOFTMAX
TEST(DoubleBackward, SoftmaxWeightedSum) {
  strata::Generator gen(16);
  TD x = strata::randn<double>({5, 3}, gen).t();  // [3,5], non-contiguous
  ASSERT_FALSE(x.is_contiguous());
  TD c = strata::randn<double>({3, 5}, gen);
  auto r = strata::gradgradcheck(
      [c](const Inputs& in) { return strata::sum(strata::softmax(in[0], -1) * c); }, {x});
  EXPECT_TRUE(r) << r;
  // With c an input too, and along the other axis.
  r = strata::gradgradcheck([](const Inputs& in) { return strata::sum(strata::softmax(in[0], 0) * in[1]); },
                            {x, c});
  EXPECT_TRUE(r) << r;
  r = strata::gradgradcheck([](const Inputs& in) { return strata::sum(strata::log_softmax(in[0], -1) * in[1]); },
                            {x, c});
  EXPECT_TRUE(r) << r;
  Fn f = [c](const Inputs& in) { return strata::sum(strata::softmax(in[0], -1) * c); };
  TD v = strata::randn<double>({3, 5}, gen);
  Inputs h = hvp(f, {x}, {v}), n = hvp_numeric(f, {x}, {v});
  expect_close(h[0], n[0], 1e-6, "Hv softmax");
  // Closed form, one row: with s = softmax(x), w = c, g_j = s_j (w_j - <s,w>); H v = d/dx <g, v>.
  std::vector<double> X = x.contiguous().to_vector(), C = c.to_vector(), V = v.to_vector(), H = h[0].to_vector();
  for (int row = 0; row < 3; ++row) {
    auto at = [row](const std::vector<double>& a, int j) { return a[static_cast<std::size_t>(row * 5 + j)]; };
    double mx = -1e300, z = 0, sw = 0, sv = 0, swv = 0;
    std::vector<double> s(5);
    for (int j = 0; j < 5; ++j) mx = std::max(mx, at(X, j));
    for (int j = 0; j < 5; ++j) z += (s[static_cast<std::size_t>(j)] = std::exp(at(X, j) - mx));
    for (int j = 0; j < 5; ++j) {
      double sj = s[static_cast<std::size_t>(j)] /= z;
      sw += sj * at(C, j);
      sv += sj * at(V, j);
      swv += sj * at(C, j) * at(V, j);
    }
    // f = <s, w>; Hessian-vector product:
    // (Hv)_k = s_k [ (w_k - sw)(v_k - sv) - (swv - sw sv) ]
    for (int k = 0; k < 5; ++k) {
      double sk = s[static_cast<std::size_t>(k)];
      double want = sk * ((at(C, k) - sw) * (at(V, k) - sv) - (swv - sw * sv));
      EXPECT_NEAR(at(H, k), want, 1e-12) << "row " << row << " col " << k;
    }
  }
}
#endif

TEST(DoubleBackward, CustomFunctionDoubleDifferentiable) {
  // The custom cube's backward is written with strata ops, so it differentiates again: d2/dx2 x^3 = 6x.
  TD x = strata::tensor<double>({1, -2, 0.5}).requires_grad_();
  strata::sum(cube(x, true)).backward({.create_graph = true});
  TD g = x.grad();
  ASSERT_TRUE(g.requires_grad());
  EXPECT_EQ(g.to_vector(), (std::vector<double>{3, 12, 0.75}));
  x.zero_grad();
  strata::sum(g).backward();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<double>{6, -12, 3}));
  auto r = strata::gradgradcheck([](const Inputs& in) { return strata::sum(cube(in[0] * in[1], true)); },
                                 {strata::tensor<double>({0.5, -1, 2}), strata::tensor<double>({1.5, 0.25, -0.5})});
  EXPECT_TRUE(r) << r;
}

TEST(DoubleBackward, CreateGraphThroughNonDifferentiableCustomFunctionThrows) {
  TD x = strata::tensor<double>({1, 2}).requires_grad_();
  std::string msg = error_of([&] { strata::sum(cube(x, false) * x).backward({.create_graph = true}); });
  EXPECT_NE(msg.find("cube"), std::string::npos) << msg;
  EXPECT_NE(msg.find("create_graph"), std::string::npos) << msg;
  EXPECT_NE(msg.find("double-backward"), std::string::npos) << msg;
  // x's two paths meet in its one gradient sink, which runs after both: the
  // error came first, so x holds no half-summed gradient.
  EXPECT_FALSE(x.grad().defined());
  // Never a silent zero: gradgradcheck propagates the same error instead of comparing zeros.
  std::string msg2 = error_of([] {
    (void)strata::gradgradcheck([](const Inputs& in) { return strata::sum(cube(in[0], false)); },
                                {strata::tensor<double>({1, 2})});
  });
  EXPECT_NE(msg2.find("cube"), std::string::npos) << msg2;
  // Before that, first-order gradients through it still work.
  auto r = strata::gradcheck([](const Inputs& in) { return strata::sum(cube(in[0], false)); },
                             {strata::tensor<double>({1, 2})});
  EXPECT_TRUE(r) << r;
}

TEST(DoubleBackward, ThirdDerivativeByRepeatedCreateGraph) {
  // d3/dx3 of x^4 = 24x; each backward with create_graph keeps the chain differentiable.
  TD x = strata::tensor<double>({1, 2, -0.5}).requires_grad_();
  strata::sum(x * x * x * x).backward({.create_graph = true});
  TD g1 = x.grad();
  x.zero_grad();
  strata::sum(g1).backward({.create_graph = true});
  TD g2 = x.grad();
  EXPECT_EQ(g2.to_vector(), (std::vector<double>{12, 48, 3}));
  x.zero_grad();
  strata::sum(g2).backward();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<double>{24, 48, -12}));
}
