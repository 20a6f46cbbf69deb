// Finite-difference gradient checks (first and second order, in double) for
// every differentiable op of ops/elementwise, activation, reduce, shape, join
// and index, and for the fused linear, with broadcast and non-contiguous
// inputs; and check_rejects for bad inputs. Table-driven: one TEST per table
// keeps compile time down.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include <strata/strata.hpp>

namespace {

using strata::Shape;
using D = strata::Tensor<double>;
using I = strata::Tensor<int64_t>;
using In = std::vector<D>;

struct Case {
  std::string name;
  strata::GradcheckFn fn;
  In inputs;
  int noncontiguous = -1;  // this input must be a non-contiguous view
  bool second_order = true;
};

strata::Generator& gen() {
  static strata::Generator g(2024);
  return g;
}
D randn(const Shape& s) { return strata::randn<double>(s, gen()); }
// A non-contiguous [r, c] tensor: the transpose of a fresh [c, r] one.
D randn_t(int64_t r, int64_t c) { return randn({c, r}).t(); }
// Uniform in [lo, hi).
D uniform(const Shape& s, double lo, double hi) { return strata::rand<double>(s, gen()) * (hi - lo) + lo; }
// Random values at least `gap` away from zero (for kinks at 0), either sign.
D away_from_zero(const D& x, double gap) { return x + strata::sign(x) * gap; }
// Every other column: non-contiguous.
D every_other_column(const D& x) { return x.slice(-1, 0, x.shape()[x.ndim() - 1], 2); }

void run(const std::vector<Case>& cases) {
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    if (c.noncontiguous >= 0) {
      ASSERT_FALSE(c.inputs[static_cast<std::size_t>(c.noncontiguous)].is_contiguous());
    }
    auto r = strata::gradcheck(c.fn, c.inputs);
    EXPECT_TRUE(r) << c.name << ": " << r;
    if (c.second_order) {
      auto r2 = strata::gradgradcheck(c.fn, c.inputs);
      EXPECT_TRUE(r2) << c.name << ": " << r2;
    }
  }
}

// ------------------------------------------------------------------ elementwise

TEST(Gradcheck, Elementwise) {
  using namespace strata;
  std::vector<Case> cases = {
      {"add broadcast", [](const In& x) { return add(x[0], x[1]); }, {randn({3, 4}), randn({4})}},
      {"add non-contiguous", [](const In& x) { return x[0] + x[1]; }, {randn_t(3, 4), randn({3, 1})}, 0},
      {"sub broadcast both", [](const In& x) { return sub(x[0], x[1]); }, {randn({2, 3, 1}), randn({3, 4})}},
      {"sub non-contiguous", [](const In& x) { return x[1] - x[0]; }, {randn({4, 3}), randn_t(4, 3)}, 1},
      {"mul broadcast", [](const In& x) { return mul(x[0], x[1]); }, {randn({2, 3}), randn({2, 1})}},
      {"mul non-contiguous", [](const In& x) { return x[0] * x[1]; }, {randn_t(3, 2), randn({2})}, 0},
      {"div broadcast", [](const In& x) { return div(x[0], x[1]); }, {randn({3, 2}), uniform({2}, 0.5, 2)}},
      {"div non-contiguous", [](const In& x) { return x[0] / x[1]; },
       {randn({2, 3}), uniform({3, 2}, 0.5, 2).t()}, 1},
      {"scalar operators", [](const In& x) { return (2.0 - x[0]) * 3.0 + x[0] / 4.0 - 1.0 / (x[0] + 5.0); },
       {uniform({5}, -1, 1)}},
      {"maximum broadcast", [](const In& x) { return maximum(x[0], x[1]); },
       {strata::tensor<double>({-1.0, 0.3, 2.0, -0.4, 1.1, 0.0}, Shape{2, 3}), strata::tensor<double>({0.5, 0.1, 1.0})}},
      {"minimum non-contiguous", [](const In& x) { return minimum(x[0], x[1]); },
       {strata::tensor<double>({-1.0, 0.3, 2.0, -0.4, 1.1, 0.0}, Shape{3, 2}).t(), strata::tensor<double>({0.5, 0.1, 1.0})},
       0},
      {"pow tensor broadcast", [](const In& x) { return pow(x[0], x[1]); },
       {uniform({2, 3}, 0.5, 2), uniform({3}, -1.5, 1.5)}},
      {"pow tensor non-contiguous", [](const In& x) { return pow(x[0], x[1]); },
       {uniform({3, 2}, 0.5, 2).t(), uniform({2, 1}, -1, 2)}, 0},
      {"pow scalar", [](const In& x) { return pow(x[0], 2.5); }, {every_other_column(uniform({2, 6}, 0.5, 2))}, 0},
      {"neg", [](const In& x) { return neg(x[0]); }, {randn_t(2, 3)}, 0},
      {"exp", [](const In& x) { return exp(x[0]); }, {randn_t(2, 3)}, 0},
      {"log", [](const In& x) { return log(x[0]); }, {uniform({3, 2}, 0.3, 3).t()}, 0},
      {"log1p", [](const In& x) { return log1p(x[0]); }, {uniform({3, 2}, -0.5, 3).t()}, 0},
      {"sqrt", [](const In& x) { return sqrt(x[0]); }, {uniform({3, 2}, 0.3, 3).t()}, 0},
      {"rsqrt", [](const In& x) { return rsqrt(x[0]); }, {uniform({3, 2}, 0.3, 3).t()}, 0},
      // abs and clamp: first order only, their derivatives are piecewise constant
      {"abs", [](const In& x) { return abs(x[0]); }, {away_from_zero(randn({3, 3}), 0.1).t()}, 0},
      {"clamp", [](const In& x) { return clamp(x[0], -0.5, 0.6); },
       {strata::tensor<double>({-1.2, -0.3, 0.1, 0.55, 0.9, -0.7, 2.0, 0.0}, Shape{4, 2}).t()}, 0},
      {"tanh", [](const In& x) { return tanh(x[0]); }, {randn_t(2, 4)}, 0},
      {"sigmoid", [](const In& x) { return sigmoid(x[0]); }, {randn_t(2, 4)}, 0},
      {"erf", [](const In& x) { return erf(x[0]); }, {randn_t(2, 4)}, 0},
      {"where broadcast", [](const In& x) { return where(gt(x[0], 0.0), x[0] * 2.0, x[1]); },
       {away_from_zero(randn({2, 3}), 0.1), randn({3})}},
      {"where non-contiguous", [](const In& x) { return where(lt(x[1], 0.0), exp(x[0]), x[1]); },
       {randn_t(3, 2), away_from_zero(randn({1, 2}), 0.1)}, 0},
      {"masked_fill", [](const In& x) { return masked_fill(x[0], gt(x[1], 0.0), 3.0) * x[1]; },
       {randn_t(2, 3), away_from_zero(randn({3}), 0.1)}, 0},
  };
  run(cases);
}

TEST(Gradcheck, Activations) {
  using namespace strata;
  std::vector<Case> cases = {
      {"relu", [](const In& x) { return relu(x[0]); }, {away_from_zero(randn({4, 3}), 0.1).t()}, 0, false},
      {"gelu", [](const In& x) { return gelu(x[0]); }, {randn_t(3, 4)}, 0},
      {"gelu broadcast", [](const In& x) { return gelu(x[0] * x[1]); }, {randn({2, 3, 1}), randn({4}) * 2.0}},
      {"gelu tanh", [](const In& x) { return gelu(x[0], GeluApprox::tanh); }, {randn_t(3, 4)}, 0},
      {"silu", [](const In& x) { return silu(x[0]); }, {randn_t(3, 4)}, 0},
      {"softplus", [](const In& x) { return softplus(x[0]); }, {randn_t(3, 4)}, 0},
      {"softplus beta", [](const In& x) { return softplus(x[0], 2.0, 5.0); },
       {strata::tensor<double>({-3.0, -0.2, 0.4, 1.5, 3.0, 4.0}, Shape{3, 2}).t()}, 0},
      {"relu of sum", [](const In& x) { return relu(x[0] + x[1]); },
       {strata::tensor<double>({-1.0, 0.5, 2.0, -0.3, 0.8, -2.0}, Shape{2, 3}), strata::tensor<double>({0.2, -0.1, 0.4})},
       -1, false},
  };
  run(cases);
}

// ------------------------------------------------------------------ reductions

TEST(Gradcheck, Reductions) {
  using namespace strata;
  std::vector<Case> cases;
  struct Red {
    const char* name;
    std::function<D(const D&, Axes, bool)> f;
    bool second_order;
  };
  std::vector<Red> reds = {
      {"sum", [](const D& x, Axes a, bool k) { return sum(x, a, k); }, true},
      {"mean", [](const D& x, Axes a, bool k) { return mean(x, a, k); }, true},
      {"var", [](const D& x, Axes a, bool k) { return var(x, a, k); }, true},
      {"var0", [](const D& x, Axes a, bool k) { return var(x, a, k, 0); }, true},
      {"max", [](const D& x, Axes a, bool k) { return max(x, a, k); }, true},
      {"min", [](const D& x, Axes a, bool k) { return min(x, a, k); }, true},
      {"logsumexp", [](const D& x, Axes a, bool k) { return logsumexp(x, a, k); }, true},
  };
  struct AxesCase {
    const char* name;
    Axes axes;
  };
  std::vector<AxesCase> axes = {{"axis 1", Axes(1)}, {"axis -1", Axes(-1)}, {"axes {0,2}", Axes({0, 2})},
                                {"all", Axes::all()}};
  for (const auto& r : reds)
    for (const auto& a : axes)
      for (bool keepdim : {false, true}) {
        // [2,3,4] from a permuted [4,3,2]: not contiguous; random values make max ties unlikely.
        D x = randn({4, 3, 2}).permute({2, 1, 0});
        auto f = r.f;
        Axes ax = a.axes;
        cases.push_back({std::string(r.name) + " " + a.name + (keepdim ? " keepdim" : ""),
                         [f, ax, keepdim](const In& in) { return f(in[0], ax, keepdim); }, {x}, 0, r.second_order});
      }
  // a broadcast before the reduction, and logsumexp of large values
  cases.push_back({"sum of broadcast product", [](const In& x) { return sum(x[0] * x[1], {0}); },
                   {randn({3, 1}), randn({4})}});
  cases.push_back({"logsumexp large", [](const In& x) { return logsumexp(x[0] + 500.0, 1); }, {randn({2, 5})}});
  cases.push_back({"mean keepdim broadcast back", [](const In& x) { return x[0] - mean(x[0], {1}, true); },
                   {randn_t(3, 4)}, 0});
  run(cases);
}

// ------------------------------------------------------------------ views

TEST(Gradcheck, ShapeViews) {
  using namespace strata;
  std::vector<Case> cases = {
      {"reshape non-contiguous (copy)", [](const In& x) { return x[0].reshape({12}) * x[0].reshape({2, 6}).reshape({12}); },
       {randn_t(3, 4)}, 0},
      {"reshape -1", [](const In& x) { return x[0].reshape({-1, 3}); }, {randn({2, 2, 3})}},
      {"view", [](const In& x) { return x[0].view({4, 3}) * 2.0; }, {randn({3, 4})}},
      {"flatten", [](const In& x) { return exp(x[0].flatten()); }, {randn_t(2, 3)}, 0},
      {"permute", [](const In& x) { return x[0].permute({2, 0, 1}) * x[1]; },
       {randn({2, 3, 4}), randn({4, 2, 3})}},
      {"permute non-contiguous", [](const In& x) { return x[0].permute({1, 0}) * x[1]; },
       {randn_t(2, 3), randn({2})}, 0},
      {"transpose", [](const In& x) { return x[0].transpose(0, 2) * x[0].transpose(0, 2); }, {randn({2, 3, 2})}},
      {"t", [](const In& x) { return x[0].t() * x[1]; }, {randn({3, 2}), randn({3})}},
      {"slice step", [](const In& x) { return x[0].slice(1, 1, 6, 2) * 3.0; }, {randn({3, 7})}},
      {"slice of non-contiguous", [](const In& x) { return x[0].slice(0, -3, 4, 2); }, {randn_t(5, 3)}, 0},
      {"narrow", [](const In& x) { return x[0].narrow(1, 1, 2) * x[1]; }, {randn({3, 4}), randn({2})}},
      {"select", [](const In& x) { return x[0].select(1, -1) * x[0].select(0, 1); }, {randn({3, 3})}},
      {"select non-contiguous", [](const In& x) { return x[0].select(0, 2) * 2.0; }, {randn_t(3, 4)}, 0},
      {"expand", [](const In& x) { return x[0].expand({2, 3, 4}) * x[1]; }, {randn({3, 1}), randn({2, 3, 4})}},
      {"expand non-contiguous", [](const In& x) { return x[0].unsqueeze(0).expand({3, 2, 4}); }, {randn_t(2, 4)}, 0},
      {"squeeze", [](const In& x) { return x[0].squeeze() * x[0].squeeze(1).reshape({3}); }, {randn({3, 1, 1})}},
      {"unsqueeze", [](const In& x) { return x[0].unsqueeze(1) * x[1]; }, {randn({3}), randn({2, 3, 4})}},
      {"unsqueeze non-contiguous", [](const In& x) { return x[0].unsqueeze(-1) * 2.0; }, {randn_t(2, 3)}, 0},
      {"clone", [](const In& x) { return x[0].clone() * x[0]; }, {randn_t(2, 3)}, 0},
      {"contiguous", [](const In& x) { return x[0].contiguous() * 2.0; }, {randn_t(2, 3)}, 0},
  };
  run(cases);
}

// ------------------------------------------------------------------ join and index

TEST(Gradcheck, JoinAndIndex) {
  using namespace strata;
  I rows = strata::tensor<int64_t>({2, 0, 2, 1, 2});  // repeats accumulate in backward
  I g1 = strata::tensor<int64_t>({0, 2, 2, 1, 0, 0, 1, 1}, Shape{2, 4});  // for axis 1 of a [2,3] input
  I g0 = strata::tensor<int64_t>({1, 0, 1, 1, 1, 0}, Shape{3, 2});        // for axis 0 of a [2,3] input
  In many;
  for (int i = 0; i < 40; ++i) many.push_back(randn({1, 2}));
  std::vector<Case> cases = {
      {"cat axis 1", [](const In& x) { return cat<double>({x[0], x[1], x[2]}, 1); },
       {randn({2, 3}), randn_t(2, 2), randn({2, 1})}, 1},
      {"cat axis 0 with reuse", [](const In& x) { return cat<double>({x[0], x[1] * x[1], x[0]}, 0); },
       {randn({1, 3}), randn({2, 3})}},
      {"cat of 40 inputs", [](const In& x) { return cat(x, 0) * 2.0; }, many, -1, false},
      {"stack axis 0", [](const In& x) { return stack<double>({x[0], x[1]}, 0); }, {randn({2, 3}), randn_t(2, 3)}, 1},
      {"stack axis -1", [](const In& x) { return stack<double>({x[0] * x[1], x[1]}, -1); },
       {randn({2, 3}), randn({2, 3})}},
      {"split size", [](const In& x) {
         auto p = split(x[0], 2, 1);
         return cat<double>({p[2] * 3.0, exp(p[0]), p[1] * p[1]}, 1);
       },
       {randn_t(2, 5)}, 0},
      {"split sizes", [](const In& x) {
         auto p = split(x[0], std::vector<int64_t>{1, 3}, 0);
         return p[0] * sum(p[1], 0);
       },
       {randn({4, 2})}},
      {"chunk", [](const In& x) {
         auto p = chunk(x[0], 3, -1);
         return p[0] * p[1] + sum(p[2]) * 2.0;
       },
       {randn_t(2, 6)}, 0},
      {"index_select axis 0", [rows](const In& x) { return index_select(x[0], 0, rows) * x[1]; },
       {randn_t(3, 2), randn({2})}, 0},
      {"index_select axis 1", [](const In& x) { return index_select(x[0], 1, strata::tensor<int64_t>({3, 3, 0})); },
       {randn({2, 4, 2})}},
      {"index_add", [rows](const In& x) { return index_add(x[0], 0, rows, x[1] * x[1]); },
       {randn({3, 2}), randn_t(5, 2)}, 1},
      {"gather axis 1", [g1](const In& x) { return gather(x[0], 1, g1) * gather(x[0], 1, g1); },
       {randn_t(2, 3)}, 0},
      {"gather axis 0", [g0](const In& x) { return gather(x[0], 0, g0); }, {randn({2, 3})}},
      {"gather smaller index", [](const In& x) {
         return exp(gather(x[0], 1, strata::tensor<int64_t>({2, 0}, Shape{1, 2})));
       },
       {randn({3, 4})}},
      {"scatter_add axis 1", [g1](const In& x) { return scatter_add(x[0], 1, g1, x[1] * x[1]); },
       {randn({2, 3}), randn({2, 4})}},
      {"scatter_add axis 0 src larger", [g0](const In& x) { return scatter_add(x[0] * x[0], 0, g0, x[1]); },
       {randn({2, 3}), randn_t(4, 4)}, 1},
  };
  run(cases);
}

// ------------------------------------------------------------------ linear

// The fused linear (one node, bias written under the GEMM): x of rank 1 to 3,
// with and without bias, and inputs GEMM reads in place (a transposed x or w)
// or copies (strided columns).
TEST(Gradcheck, Linear) {
  using namespace strata;
  auto lin = [](const In& x) { return linear(x[0], x[1], x[2]); };
  auto lin_nb = [](const In& x) { return linear(x[0], x[1]); };
  auto tanh_lin = [](const In& x) { return tanh(linear(x[0], x[1], x[2])); };
  std::vector<Case> cases = {
      {"1-D x, bias", lin, {randn({4}), randn({3, 4}), randn({3})}},
      {"1-D x, no bias", lin_nb, {randn({4}), randn({3, 4})}},
      {"2-D x, bias", lin, {randn({5, 4}), randn({3, 4}), randn({3})}},
      {"2-D x, no bias", lin_nb, {randn({5, 4}), randn({3, 4})}},
      {"3-D x, bias", tanh_lin, {randn({2, 3, 4}), randn({5, 4}), randn({5})}},
      {"3-D x, no bias", lin_nb, {randn({2, 3, 4}), randn({5, 4})}},
      {"2-D x transposed", lin, {randn_t(5, 4), randn({3, 4}), randn({3})}, 0},
      {"3-D x permuted", tanh_lin, {randn({4, 2, 3}).permute({1, 2, 0}), randn({2, 4}), randn({2})}, 0},
      {"3-D x strided columns", lin, {every_other_column(randn({2, 3, 8})), randn({3, 4}), randn({3})}, 0},
      {"1-D x strided", lin_nb, {every_other_column(randn({8})), randn({3, 4})}, 0},
      {"w transposed", tanh_lin, {randn({2, 3, 4}), randn_t(5, 4), randn({5})}, 1},
      {"w strided, bias strided", lin, {randn({3, 4}), every_other_column(randn({2, 8})), every_other_column(randn({4}))},
       1},
  };
  run(cases);
}

// Hand-computed gradients where finite differences cannot look: ties and
// repeated indices; and inputs that need no gradient.
TEST(Gradcheck, TiesRepeatsAndPartialNeeds) {
  using namespace strata;
  D x = strata::tensor<double>({1, 3, 3}).requires_grad_();
  max(x).backward();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<double>{0, 0.5, 0.5}));  // split evenly between ties
  D y = strata::tensor<double>({2, 3}).requires_grad_(), z = strata::tensor<double>({2, 1}, Shape{2, 1}).requires_grad_();
  sum(maximum(y, z)).backward();  // [2,2] = max(y[j], z[i]): one tie, at (0,0)
  EXPECT_EQ(y.grad().to_vector(), (std::vector<double>{1.5, 2}));
  EXPECT_EQ(z.grad().to_vector(), (std::vector<double>{0.5, 0}));

  D e = strata::arange<double>(6).reshape({3, 2}).requires_grad_();
  sum(index_select(e, 0, strata::tensor<int64_t>({2, 2, 0, 2})) * strata::tensor<double>({1, 10})).backward();
  EXPECT_EQ(e.grad().to_vector(), (std::vector<double>{1, 10, 0, 0, 3, 30}));
  D f = strata::arange<double>(3).requires_grad_();
  sum(gather(f, 0, strata::tensor<int64_t>({1, 1, 1, 0})) * strata::tensor<double>({1, 2, 3, 4})).backward();
  EXPECT_EQ(f.grad().to_vector(), (std::vector<double>{4, 6, 0}));

  // only some inputs of cat need a gradient
  D a = strata::ones<double>({2}).requires_grad_(), b = strata::ones<double>({3});
  sum(cat<double>({b, a, b}, 0) * strata::arange<double>(8)).backward();
  EXPECT_EQ(a.grad().to_vector(), (std::vector<double>{3, 4}));
  EXPECT_FALSE(b.grad().defined());
  D src = strata::ones<double>({1, 3}).requires_grad_();
  sum(scatter_add(strata::zeros<double>({2, 3}), 0, strata::tensor<int64_t>({1, 0, 1}, Shape{1, 3}), src) *
      strata::arange<double>(6).reshape({2, 3}))
      .backward();
  EXPECT_EQ(src.grad().to_vector(), (std::vector<double>{3, 1, 5}));
}

TEST(Gradcheck, IndexModifiedInPlaceAfterUseIsCaught) {
  using namespace strata;
  D x = strata::randn<double>({3, 2}, gen()).requires_grad_();
  I index = strata::tensor<int64_t>({0, 2});
  D y = index_select(x, 0, index);
  index.set({0}, 1);
  try {
    sum(y).backward();
    ADD_FAILURE() << "no exception";
  } catch (const strata::Error& err) {
    EXPECT_NE(std::string(err.what()).find("index_select"), std::string::npos) << err.what();
    EXPECT_NE(std::string(err.what()).find("modified in place"), std::string::npos) << err.what();
  }
}

// ------------------------------------------------------------------ rejects

TEST(Gradcheck, RejectsBadInputs) {
  using namespace strata;
  std::vector<Case> cases = {
      {"add broadcast", [](const In& x) { return add(x[0], x[1]); }, {randn({2, 3}), randn({4})}},
      {"mul broadcast", [](const In& x) { return x[0] * x[1]; }, {randn({2, 3}), randn({2})}},
      {"sum bad axis", [](const In& x) { return sum(x[0], 2); }, {randn({2, 3})}},
      {"max repeated axis", [](const In& x) { return max(x[0], {1, -1}); }, {randn({2, 3})}},
      {"log of bad reshape", [](const In& x) { return log(x[0].reshape({4})); }, {randn({2, 3})}},
      {"cat mismatch", [](const In& x) { return cat<double>({x[0], x[1]}, 0); }, {randn({2, 3}), randn({2, 2})}},
      {"stack mismatch", [](const In& x) { return stack<double>({x[0], x[1]}, 0); }, {randn({2, 3}), randn({3, 2})}},
      {"gather bad index", [](const In& x) { return gather(x[0], 1, strata::tensor<int64_t>({0, 3}, Shape{1, 2})); },
       {randn({2, 3})}},
      {"gather negative index",
       [](const In& x) { return gather(x[0], 0, strata::tensor<int64_t>({-1}, Shape{1, 1})); }, {randn({2, 3})}},
      {"index_select bad index", [](const In& x) { return index_select(x[0], 0, strata::tensor<int64_t>({2})); },
       {randn({2, 3})}},
      {"scatter_add bad index",
       [](const In& x) { return scatter_add(x[0], 0, strata::tensor<int64_t>({0, 7}, Shape{1, 2}), x[1]); },
       {randn({2, 3}), randn({1, 2})}},
      {"index_add wrong src", [](const In& x) { return index_add(x[0], 0, strata::tensor<int64_t>({0}), x[1]); },
       {randn({2, 3}), randn({1, 2})}},
  };
  for (const auto& c : cases) {
    auto r = strata::check_rejects(c.fn, c.inputs);
    EXPECT_TRUE(r) << c.name << ": " << r;
  }
}

}  // namespace
