// Forward values of the ops in ops/ (elementwise, activation, reduce, shape
// views, join, index) against hand-computed values or naive loops, plus the
// text of their error messages.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include <strata/strata.hpp>

namespace {

using strata::Shape;
using D = strata::Tensor<double>;
using I = strata::Tensor<int64_t>;

D t(const std::vector<double>& v, const Shape& s) { return strata::from_vector(v, s); }
I idx(const std::vector<int64_t>& v, const Shape& s) { return strata::from_vector(v, s); }

// Every multi-index of `s` in row-major order.
void for_each_index(const Shape& s, const std::function<void(const std::vector<int64_t>&)>& fn) {
  std::vector<int64_t> i(static_cast<std::size_t>(s.ndim()), 0);
  if (s.numel() == 0) return;
  while (true) {
    fn(i);
    int d = s.ndim() - 1;
    for (; d >= 0; --d) {
      auto& v = i[static_cast<std::size_t>(d)];
      if (++v < s[d]) break;
      v = 0;
    }
    if (d < 0) return;
  }
}

// x at the index `i` of a broadcast result (right-aligned, size-1 dims repeat),
// read straight from storage with x's strides.
template <class T>
T bget(const strata::Tensor<T>& x, const std::vector<int64_t>& i) {
  int lead = static_cast<int>(i.size()) - x.ndim();
  int64_t off = 0;
  for (int d = 0; d < x.ndim(); ++d)
    if (x.shape()[d] != 1) off += i[static_cast<std::size_t>(d + lead)] * x.strides()[d];
  return x.data()[off];
}

void expect_values(const D& got, const Shape& shape, const std::vector<double>& want, double tol = 1e-12) {
  ASSERT_EQ(got.shape(), shape);
  std::vector<double> g = got.to_vector();
  ASSERT_EQ(g.size(), want.size());
  for (std::size_t k = 0; k < g.size(); ++k) {
    if (std::isinf(want[k])) EXPECT_EQ(g[k], want[k]) << "element " << k;
    else EXPECT_NEAR(g[k], want[k], tol * std::max(1.0, std::fabs(want[k]))) << "element " << k;
  }
}

template <class E, class F>
void expect_error(F f, const std::vector<std::string>& parts) {
  try {
    f();
    ADD_FAILURE() << "no exception";
  } catch (const E& e) {
    std::string m = e.what();
    for (const auto& p : parts) EXPECT_NE(m.find(p), std::string::npos) << "message '" << m << "' lacks '" << p << "'";
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
}

// ------------------------------------------------------------------ elementwise

TEST(Elementwise, BroadcastBinaryMatchesNaiveLoop) {
  strata::Generator gen(1);
  D a = strata::randn<double>({3, 2, 1}, gen).permute({1, 0, 2});  // [2,3,1], not contiguous
  ASSERT_FALSE(a.is_contiguous());
  D b = strata::rand<double>({4}, gen) + 0.5;
  struct Case {
    const char* name;
    std::function<D(const D&, const D&)> op;
    std::function<double(double, double)> ref;
  };
  std::vector<Case> cases = {
      {"add", [](const D& x, const D& y) { return strata::add(x, y); }, [](double x, double y) { return x + y; }},
      {"sub", [](const D& x, const D& y) { return x - y; }, [](double x, double y) { return x - y; }},
      {"mul", [](const D& x, const D& y) { return x * y; }, [](double x, double y) { return x * y; }},
      {"div", [](const D& x, const D& y) { return x / y; }, [](double x, double y) { return x / y; }},
      {"maximum", [](const D& x, const D& y) { return strata::maximum(x, y); },
       [](double x, double y) { return std::max(x, y); }},
      {"minimum", [](const D& x, const D& y) { return strata::minimum(x, y); },
       [](double x, double y) { return std::min(x, y); }},
      {"pow", [](const D& x, const D& y) { return strata::pow(strata::abs(x) + 0.1, y); },
       [](double x, double y) { return std::pow(std::fabs(x) + 0.1, y); }},
  };
  Shape out{2, 3, 4};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    for (int order = 0; order < 2; ++order) {
      D x = order ? b : a, y = order ? a : b;
      D r = c.op(x, y);
      ASSERT_EQ(r.shape(), out);
      std::vector<double> want;
      for_each_index(out, [&](const std::vector<int64_t>& i) { want.push_back(c.ref(bget(x, i), bget(y, i))); });
      expect_values(r, out, want);
    }
  }
}

TEST(Elementwise, ScalarOperators) {
  D a = t({1, -2, 4}, {3});
  expect_values(a + 2.0, {3}, {3, 0, 6});
  expect_values(2.0 + a, {3}, {3, 0, 6});
  expect_values(a - 1.0, {3}, {0, -3, 3});
  expect_values(1.0 - a, {3}, {0, 3, -3});
  expect_values(a * 3.0, {3}, {3, -6, 12});
  expect_values(3.0 * a, {3}, {3, -6, 12});
  expect_values(a / 2.0, {3}, {0.5, -1, 2});
  expect_values(8.0 / a, {3}, {8, -4, 2});
  expect_values(-a, {3}, {-1, 2, -4});
  expect_values(strata::pow(a, 2.0), {3}, {1, 4, 16});
}

TEST(Elementwise, UnaryAndActivationsMatchScalarFormulas) {
  const double s2 = std::sqrt(2.0), k = std::sqrt(2.0 / M_PI);
  struct Case {
    const char* name;
    std::function<D(const D&)> op;
    std::function<double(double)> ref;
    bool positive;  // domain needs x > 0
  };
  std::vector<Case> cases = {
      {"neg", [](const D& x) { return strata::neg(x); }, [](double v) { return -v; }, false},
      {"exp", [](const D& x) { return strata::exp(x); }, [](double v) { return std::exp(v); }, false},
      {"log", [](const D& x) { return strata::log(x); }, [](double v) { return std::log(v); }, true},
      {"log1p", [](const D& x) { return strata::log1p(x); }, [](double v) { return std::log1p(v); }, true},
      {"sqrt", [](const D& x) { return strata::sqrt(x); }, [](double v) { return std::sqrt(v); }, true},
      {"rsqrt", [](const D& x) { return strata::rsqrt(x); }, [](double v) { return 1 / std::sqrt(v); }, true},
      {"pow1.5", [](const D& x) { return strata::pow(x, 1.5); }, [](double v) { return std::pow(v, 1.5); }, true},
      {"abs", [](const D& x) { return strata::abs(x); }, [](double v) { return std::fabs(v); }, false},
      {"sign", [](const D& x) { return strata::sign(x); }, [](double v) { return double((v > 0) - (v < 0)); }, false},
      {"clamp", [](const D& x) { return strata::clamp(x, -0.5, 1.0); },
       [](double v) { return std::min(1.0, std::max(-0.5, v)); }, false},
      {"tanh", [](const D& x) { return strata::tanh(x); }, [](double v) { return std::tanh(v); }, false},
      {"sigmoid", [](const D& x) { return strata::sigmoid(x); }, [](double v) { return 1 / (1 + std::exp(-v)); },
       false},
      {"erf", [](const D& x) { return strata::erf(x); }, [](double v) { return std::erf(v); }, false},
      {"relu", [](const D& x) { return strata::relu(x); }, [](double v) { return v > 0 ? v : 0; }, false},
      {"gelu", [](const D& x) { return strata::gelu(x); },
       [=](double v) { return 0.5 * v * (1 + std::erf(v / s2)); }, false},
      {"gelu_tanh", [](const D& x) { return strata::gelu(x, strata::GeluApprox::tanh); },
       [=](double v) { return 0.5 * v * (1 + std::tanh(k * (v + 0.044715 * v * v * v))); }, false},
      {"silu", [](const D& x) { return strata::silu(x); }, [](double v) { return v / (1 + std::exp(-v)); }, false},
      {"softplus", [](const D& x) { return strata::softplus(x); }, [](double v) { return std::log1p(std::exp(v)); },
       false},
      {"softplus_beta2", [](const D& x) { return strata::softplus(x, 2.0); },
       [](double v) { return std::log1p(std::exp(2 * v)) / 2; }, false},
  };
  // A non-contiguous [3,4] view (every other column of [3,8]).
  D base = strata::linspace<double>(-3.1, 2.9, 24).reshape({3, 8});
  D x = base.slice(1, 0, 8, 2);
  ASSERT_FALSE(x.is_contiguous());
  D xpos = strata::exp(base).slice(1, 1, 8, 2);
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    D in = c.positive ? xpos : x;
    std::vector<double> want;
    for_each_index(in.shape(), [&](const std::vector<int64_t>& i) { want.push_back(c.ref(bget(in, i))); });
    expect_values(c.op(in), in.shape(), want, 1e-12);
  }
  // softplus is the identity above its threshold (as in PyTorch), and stays finite.
  expect_values(strata::softplus(t({30.0, 800.0}, {2})), {2}, {30.0, 800.0});
  expect_values(strata::softplus(t({15.0}, {1}), 2.0), {1}, {15.0});
}

TEST(Elementwise, ClampKeepsBoundsAndWhereAndMaskedFill) {
  expect_values(strata::clamp(t({-2, 0, 3}, {3}), 0.0, 0.0), {3}, {0, 0, 0});
  D a = t({1, 2, 3, 4, 5, 6}, {2, 3});
  D b = t({-1, -2, -3}, {3});
  strata::Tensor<bool> c = strata::gt(a, 3.5);
  expect_values(strata::where(c, a, b), {2, 3}, {-1, -2, -3, 4, 5, 6});
  strata::Tensor<bool> col = strata::from_vector(std::vector<bool>{true, false}, Shape{2, 1});
  expect_values(strata::where(col, a, b), {2, 3}, {1, 2, 3, -1, -2, -3});
  expect_values(strata::masked_fill(a, col, -9.0), {2, 3}, {-9, -9, -9, 4, 5, 6});
  strata::Tensor<bool> m = strata::from_vector(std::vector<bool>{false, true, false}, Shape{3});
  expect_values(strata::masked_fill(a, m, 0.0), {2, 3}, {1, 0, 3, 4, 0, 6});
}

// ------------------------------------------------------------------ reductions

// Reduces x over `axes` with `init`/`step`/`finish` per output, by brute force.
std::vector<double> naive_reduce(const D& x, const std::vector<int>& axes, double init,
                                 const std::function<double(double, double)>& step,
                                 const std::function<double(double, int64_t)>& finish) {
  Shape kept = x.shape();
  for (int a : axes) kept[a] = 1;
  std::vector<double> out;
  for_each_index(kept, [&](const std::vector<int64_t>& o) {
    double acc = init;
    int64_t n = 0;
    for_each_index(x.shape(), [&](const std::vector<int64_t>& i) {
      for (int d = 0; d < x.ndim(); ++d)
        if (kept[d] != 1 || x.shape()[d] == 1)
          if (i[static_cast<std::size_t>(d)] != o[static_cast<std::size_t>(d)]) return;
      acc = step(acc, bget(x, i));
      ++n;
    });
    out.push_back(finish(acc, n));
  });
  return out;
}

TEST(Reduce, SumMeanVarMaxMinLogsumexpOverAxisSets) {
  strata::Generator gen(7);
  D x = strata::randn<double>({4, 3, 2}, gen).permute({2, 1, 0});  // [2,3,4], not contiguous
  ASSERT_FALSE(x.is_contiguous());
  const double inf = std::numeric_limits<double>::infinity();
  auto plus = [](double a, double v) { return a + v; };
  std::vector<std::vector<int>> axis_sets = {{0}, {1}, {2}, {0, 2}, {1, 2}, {0, 1, 2}};
  for (const auto& axes : axis_sets) {
    std::vector<int64_t> ax(axes.begin(), axes.end());
    for (bool keepdim : {false, true}) {
      SCOPED_TRACE(testing::Message() << "axes " << ax.size() << " first " << ax[0] << " keepdim " << keepdim);
      Shape shape;
      for (int d = 0; d < 3; ++d) {
        bool r = std::find(axes.begin(), axes.end(), d) != axes.end();
        if (!r || keepdim) shape.push_back(r ? 1 : x.shape()[d]);
      }
      auto sum = naive_reduce(x, axes, 0, plus, [](double a, int64_t) { return a; });
      auto cnt = naive_reduce(x, axes, 0, plus, [](double, int64_t n) { return double(n); });
      std::vector<double> mean(sum.size()), var(sum.size()), lse;
      for (std::size_t k = 0; k < sum.size(); ++k) mean[k] = sum[k] / cnt[k];
      // variance: second pass with the mean of each output
      std::size_t slot = 0;
      Shape kept = x.shape();
      for (int a : axes) kept[a] = 1;
      for_each_index(kept, [&](const std::vector<int64_t>& o) {
        double ss = 0;
        for_each_index(x.shape(), [&](const std::vector<int64_t>& i) {
          for (int d = 0; d < 3; ++d)
            if (kept[d] != 1 && i[static_cast<std::size_t>(d)] != o[static_cast<std::size_t>(d)]) return;
          double c = bget(x, i) - mean[slot];
          ss += c * c;
        });
        var[slot] = ss / (cnt[slot] - 1);
        ++slot;
      });
      lse = naive_reduce(x, axes, 0, [](double a, double v) { return a + std::exp(v); },
                         [](double a, int64_t) { return std::log(a); });
      expect_values(strata::sum(x, ax, keepdim), shape, sum);
      expect_values(strata::mean(x, ax, keepdim), shape, mean);
      expect_values(strata::var(x, ax, keepdim), shape, var);
      expect_values(strata::max(x, ax, keepdim), shape,
                    naive_reduce(x, axes, -inf, [](double a, double v) { return std::max(a, v); },
                                 [](double a, int64_t) { return a; }));
      expect_values(strata::min(x, ax, keepdim), shape,
                    naive_reduce(x, axes, inf, [](double a, double v) { return std::min(a, v); },
                                 [](double a, int64_t) { return a; }));
      expect_values(strata::logsumexp(x, ax, keepdim), shape, lse);
    }
  }
  // no axes given: everything
  EXPECT_NEAR(strata::sum(x).item(), naive_reduce(x, {0, 1, 2}, 0, plus, [](double a, int64_t) { return a; })[0],
              1e-12);
  D y = t({1, 2, 3, 4}, {4});
  EXPECT_DOUBLE_EQ(strata::var(y, 0, false, 0).item(), 1.25);  // population variance
  EXPECT_DOUBLE_EQ(strata::var(y).item(), 5.0 / 3.0);
}

TEST(Reduce, SumOfAnEmptyTensorIsZeros) {
  strata::Tensor<float> x = strata::zeros<float>({0, 3});
  EXPECT_EQ(strata::sum(x).item(), 0.0f);  // once a division by the empty axis
  strata::Tensor<float> s0 = strata::sum(x, 0), s1 = strata::sum(x, 1);
  EXPECT_EQ(s0.shape(), strata::Shape({3}));
  EXPECT_EQ(s0.to_vector(), std::vector<float>(3, 0.0f));
  EXPECT_EQ(s1.shape(), strata::Shape({0}));
  EXPECT_EQ(strata::sum(strata::zeros<float>({2, 0, 4}), std::vector<int64_t>{0, 2}).to_vector(), std::vector<float>{});
}

TEST(Reduce, LogsumexpStaysFiniteForLargeValues) {
  D x = t({1000, 1000, -1000, 1e4, 1e4 - 1, -1e4}, {2, 3});
  D r = strata::logsumexp(x, 1);
  expect_values(r, {2}, {1000 + std::log(2.0), 1e4 + std::log1p(std::exp(-1.0))});
  D ninf = t({-INFINITY, -INFINITY}, {2});
  EXPECT_EQ(strata::logsumexp(ninf).item(), -INFINITY);
}

TEST(Reduce, ArgmaxFirstOnTiesAndMedianLowerMiddle) {
  I a = strata::argmax(t({1, 3, 3, 2}, {4}), 0);
  EXPECT_EQ(a.item(), 1);
  D m = t({5, 1, 5, 0, 7, 7, 2, 7}, {2, 4});
  EXPECT_EQ(strata::argmax(m, 1).to_vector(), (std::vector<int64_t>{0, 0}));  // ties: the first
  EXPECT_EQ(strata::argmax(m, 0).to_vector(), (std::vector<int64_t>{1, 1, 0, 1}));
  I k = strata::argmax(m, 1, true);
  EXPECT_EQ(k.shape(), (Shape{2, 1}));
  // even count: the lower of the two middle values
  expect_values(strata::median(t({4, 1, 3, 2}, {4}), 0), {}, {2});
  expect_values(strata::median(t({4, 1, 3, 2, 9, 8, 7, 6}, {2, 4}), 1), {2}, {2, 7});
  expect_values(strata::median(t({3, 1, 2}, {3}), 0), {}, {2});
  D cols = t({4, 1, 3, 2, 9, 8}, {3, 2});  // columns [4,3,9] and [1,2,8]
  expect_values(strata::median(cols, 0, true), {1, 2}, {4, 2});
}

// Large enough for several parallel chunks: chunk boundaries fall mid-row, and
// the sum runs over more than one reduction chunk. Same bits for any thread count.
TEST(Reduce, LargeInputsMatchNaiveLoopsForAnyThreadCount) {
  strata::Generator gen(5);
  D a = strata::randn<double>({129, 300}, gen).t();  // [300,129], not contiguous
  ASSERT_FALSE(a.is_contiguous());
  D b = strata::randn<double>({129}, gen);
  int saved = strata::get_num_threads();
  std::vector<std::vector<double>> runs;
  for (int n : {1, 2}) {
    strata::set_num_threads(n);
    D c = a * b + a;
    D s = strata::sum(a, {0});
    D all = strata::sum(c);
    std::vector<double> v = c.to_vector(), w = s.to_vector();
    v.insert(v.end(), w.begin(), w.end());
    v.push_back(all.item());
    runs.push_back(v);
  }
  strata::set_num_threads(saved);
  EXPECT_EQ(runs[0], runs[1]);
  std::vector<double> want, col(129, 0.0);
  double total = 0;
  for (int64_t i = 0; i < 300; ++i)
    for (int64_t j = 0; j < 129; ++j) {
      double x = a.at({i, j});
      want.push_back(x * b.at({j}) + x);
      col[static_cast<std::size_t>(j)] += x;
      total += x * b.at({j}) + x;
    }
  // The reference loop may be compiled with fused multiply-adds (-march=native), the two-op chain is not.
  for (std::size_t k = 0; k < want.size(); ++k) ASSERT_NEAR(runs[0][k], want[k], 1e-14 * (1 + std::abs(want[k]))) << k;
  for (std::size_t j = 0; j < col.size(); ++j) EXPECT_NEAR(runs[0][want.size() + j], col[j], 1e-12);
  EXPECT_NEAR(runs[0].back(), total, 1e-9);
}

// One pass over x: every element folded into the output slot of its kept
// coordinates (the reduced ones at 0). Linear in x, unlike naive_reduce.
std::vector<double> fold_over(const D& x, const std::vector<int>& axes, double init,
                              const std::function<double(double, double)>& step) {
  Shape kept = x.shape();
  for (int a : axes) kept[a] = 1;
  std::vector<double> out(static_cast<std::size_t>(kept.numel()), init);
  for_each_index(x.shape(), [&](const std::vector<int64_t>& i) {
    int64_t slot = 0;
    for (int d = 0; d < x.ndim(); ++d) slot = slot * kept[d] + (kept[d] == 1 ? 0 : i[static_cast<std::size_t>(d)]);
    auto& o = out[static_cast<std::size_t>(slot)];
    o = step(o, bget(x, i));
  });
  return out;
}

// Reductions over leading axes take the row-accumulation path (contiguous
// rows added into per-chunk accumulators); several row chunks and, at 1100
// columns, two column blocks. Views whose rows are not contiguous fall back.
TEST(Reduce, LeadingAxesMatchNaiveLoops) {
  strata::Generator gen(6);
  const double inf = std::numeric_limits<double>::infinity();
  auto plus = [](double a, double v) { return a + v; };
  struct Case {
    D x;
    std::vector<int> axes;
  };
  D big = strata::randn<double>({5, 300, 37}, gen);
  std::vector<Case> cases = {{big, {0}}, {big, {1}}, {big, {0, 1}},
                             {strata::randn<double>({100, 1100}, gen), {0}},
                             {strata::randn<double>({9, 40, 6}, gen).slice(1, 1, 40, 3), {0, 1}},  // strided rows
                             {strata::randn<double>({6, 1, 5}, gen).expand({6, 4, 5}), {0, 1}},    // broadcast
                             {strata::randn<double>({8, 6, 10}, gen).slice(2, 0, 10, 2), {0}}};   // strided cols
  for (const auto& c : cases) {
    SCOPED_TRACE(testing::Message() << "shape " << c.x.shape() << " axes " << c.axes.size() << " first " << c.axes[0]);
    std::vector<int64_t> ax(c.axes.begin(), c.axes.end());
    Shape shape = c.x.shape();
    int64_t count = 1;
    for (int a : c.axes) {
      count *= shape[a];
      shape[a] = 1;
    }
    auto want = fold_over(c.x, c.axes, 0, plus);
    expect_values(strata::sum(c.x, ax, true), shape, want);
    for (double& v : want) v /= static_cast<double>(count);
    expect_values(strata::mean(c.x, ax, true), shape, want);
    expect_values(strata::max(c.x, ax, true), shape,
                  fold_over(c.x, c.axes, -inf, [](double a, double v) { return std::max(a, v); }));
    expect_values(strata::min(c.x, ax, true), shape,
                  fold_over(c.x, c.axes, inf, [](double a, double v) { return std::min(a, v); }));
  }
  // The gradient of a broadcast bias: [B, N, C] summed to [C].
  D g = strata::randn<double>({3, 70, 9}, gen);
  expect_values(strata::sum_to(g, Shape{9}), {9}, fold_over(g, {0, 1}, 0, plus));
  expect_values(strata::sum_to(g, Shape{70, 1}).reshape({70}), {70}, fold_over(g, {0, 2}, 0, plus));
  // NaN propagates through max on this path too.
  D n = t({1, 2, NAN, 4, 5, 6}, {3, 2});
  EXPECT_TRUE(std::isnan(strata::max(n, 0).to_vector()[0]));
  EXPECT_EQ(strata::max(n, 0).to_vector()[1], 6);
}

// ------------------------------------------------------------------ views

TEST(Shape, ReshapeCopiesOnlyWhenNeeded) {
  D a = strata::arange<double>(12).reshape({3, 4});
  D r = a.reshape({2, 6});
  EXPECT_TRUE(r.storage() == a.storage());
  expect_values(r, {2, 6}, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11});
  EXPECT_EQ(a.reshape({-1, 2}).shape(), (Shape{6, 2}));
  D at = a.t();
  EXPECT_TRUE(at.storage() == a.storage());
  ASSERT_FALSE(at.is_contiguous());
  D rt = at.reshape({12});
  EXPECT_FALSE(rt.storage() == a.storage());  // a transpose cannot be flattened without a copy
  expect_values(rt, {12}, {0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11});
  // splitting one dimension of a non-contiguous view needs no copy
  D s = at.reshape({2, 2, 3});
  EXPECT_TRUE(s.storage() == a.storage());
  expect_values(s, {2, 2, 3}, {0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11});
  EXPECT_TRUE(a.contiguous().storage() == a.storage());
  D c = at.contiguous();
  EXPECT_FALSE(c.storage() == a.storage());
  EXPECT_TRUE(c.is_contiguous());
  expect_values(c, {4, 3}, {0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11});
  D cl = a.clone();
  EXPECT_FALSE(cl.storage() == a.storage());
  expect_values(cl, {3, 4}, a.to_vector());
}

TEST(Shape, PermuteTransposeSliceSelectExpandSqueeze) {
  D a = strata::arange<double>(24).reshape({2, 3, 4});
  D p = a.permute({2, 0, 1});
  EXPECT_TRUE(p.storage() == a.storage());
  ASSERT_EQ(p.shape(), (Shape{4, 2, 3}));
  for_each_index(p.shape(), [&](const std::vector<int64_t>& i) {
    EXPECT_EQ(p.at({i[0], i[1], i[2]}), a.at({i[1], i[2], i[0]}));
  });
  D tr = a.transpose(0, 2);
  ASSERT_EQ(tr.shape(), (Shape{4, 3, 2}));
  EXPECT_EQ(tr.at({3, 1, 1}), a.at({1, 1, 3}));
  EXPECT_EQ(a.transpose(-1, 0).shape(), (Shape{4, 3, 2}));

  D s = a.slice(2, 1, 4, 2);  // columns 1, 3
  EXPECT_TRUE(s.storage() == a.storage());
  expect_values(s, {2, 3, 2}, {1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23});
  expect_values(a.slice(1, -2, 3), {2, 2, 4}, {4, 5, 6, 7, 8, 9, 10, 11, 16, 17, 18, 19, 20, 21, 22, 23});
  expect_values(a.slice(2, 0, 100, 3), {2, 3, 2}, {0, 3, 4, 7, 8, 11, 12, 15, 16, 19, 20, 23});
  expect_values(a.narrow(1, 1, 1), {2, 1, 4}, {4, 5, 6, 7, 16, 17, 18, 19});

  D sel = a.select(1, -1);
  EXPECT_TRUE(sel.storage() == a.storage());
  expect_values(sel, {2, 4}, {8, 9, 10, 11, 20, 21, 22, 23});
  expect_values(a.select(0, 1).select(0, 0), {4}, {12, 13, 14, 15});

  D col = t({1, 2}, {2, 1});
  D e = col.expand({3, 2, 4});
  EXPECT_TRUE(e.storage() == col.storage());
  EXPECT_EQ(e.strides()[0], 0);
  EXPECT_EQ(e.strides()[2], 0);
  expect_values(e, {3, 2, 4}, {1, 1, 1, 1, 2, 2, 2, 2, 1, 1, 1, 1, 2, 2, 2, 2, 1, 1, 1, 1, 2, 2, 2, 2});

  D u = a.unsqueeze(1);
  EXPECT_EQ(u.shape(), (Shape{2, 1, 3, 4}));
  EXPECT_TRUE(u.storage() == a.storage());
  EXPECT_EQ(a.unsqueeze(-1).shape(), (Shape{2, 3, 4, 1}));
  EXPECT_EQ(u.squeeze().shape(), (Shape{2, 3, 4}));
  EXPECT_EQ(u.squeeze(1).shape(), (Shape{2, 3, 4}));
  EXPECT_EQ(u.squeeze(0).shape(), (Shape{2, 1, 3, 4}));  // size 2: unchanged
  EXPECT_EQ(t({5}, {1, 1}).squeeze().shape(), Shape{});
  // unsqueeze on a non-contiguous view still shares storage
  D tu = a.transpose(0, 1).unsqueeze(0);
  EXPECT_TRUE(tu.storage() == a.storage());
  EXPECT_EQ(tu.at({0, 2, 1, 3}), a.at({1, 2, 3}));
}

// ------------------------------------------------------------------ join

TEST(Join, CatAndStack) {
  D a = t({1, 2, 3, 4}, {2, 2});
  D b = t({5, 6}, {1, 2});
  expect_values(strata::cat<double>({a, b}, 0), {3, 2}, {1, 2, 3, 4, 5, 6});
  D bt = t({5, 6, 7, 8, 9, 10}, {3, 2}).t();  // [2,3], not contiguous
  ASSERT_FALSE(bt.is_contiguous());
  expect_values(strata::cat<double>({a, bt}, 1), {2, 5}, {1, 2, 5, 7, 9, 3, 4, 6, 8, 10});
  expect_values(strata::cat<double>({a, bt}, -1), {2, 5}, {1, 2, 5, 7, 9, 3, 4, 6, 8, 10});
  expect_values(strata::cat<double>({a}, 0), {2, 2}, {1, 2, 3, 4});
  expect_values(strata::cat<double>({a, D(Shape{0, 2}), b}, 0), {3, 2}, {1, 2, 3, 4, 5, 6});
  // many inputs (more than one autograd node can record)
  std::vector<D> many;
  for (int i = 0; i < 70; ++i) many.push_back(t({double(i)}, {1}));
  std::vector<double> want;
  for (int i = 0; i < 70; ++i) want.push_back(i);
  expect_values(strata::cat(many, 0), {70}, want);
  D c = t({7, 8, 9, 10}, {2, 2});
  expect_values(strata::stack<double>({a, c}, 0), {2, 2, 2}, {1, 2, 3, 4, 7, 8, 9, 10});
  expect_values(strata::stack<double>({a, c}, 1), {2, 2, 2}, {1, 2, 7, 8, 3, 4, 9, 10});
  expect_values(strata::stack<double>({a, c}, -1), {2, 2, 2}, {1, 7, 2, 8, 3, 9, 4, 10});
  I ia = idx({1, 2}, {2}), ib = idx({3, 4}, {2});
  EXPECT_EQ(strata::cat<int64_t>({ia, ib}, 0).to_vector(), (std::vector<int64_t>{1, 2, 3, 4}));
}

TEST(Join, SplitAndChunkAreViews) {
  D x = strata::arange<double>(14).reshape({2, 7});
  auto p = strata::split(x, 3, 1);
  ASSERT_EQ(p.size(), 3u);
  expect_values(p[0], {2, 3}, {0, 1, 2, 7, 8, 9});
  expect_values(p[1], {2, 3}, {3, 4, 5, 10, 11, 12});
  expect_values(p[2], {2, 1}, {6, 13});
  for (const auto& v : p) EXPECT_TRUE(v.storage() == x.storage());
  auto q = strata::split(x, std::vector<int64_t>{2, 0, 5}, -1);
  ASSERT_EQ(q.size(), 3u);
  expect_values(q[0], {2, 2}, {0, 1, 7, 8});
  EXPECT_EQ(q[1].shape(), (Shape{2, 0}));
  expect_values(q[2], {2, 5}, {2, 3, 4, 5, 6, 9, 10, 11, 12, 13});
  EXPECT_EQ(strata::split(x, 7, 1).size(), 1u);
  EXPECT_EQ(strata::split(x, 100, 1).size(), 1u);
  EXPECT_EQ(strata::split(x, 1, 0).size(), 2u);
  // torch.chunk: pieces of ceil(n / chunks), so possibly fewer than asked
  auto sizes = [](const std::vector<D>& v) {
    std::vector<int64_t> s;
    for (const auto& e : v) s.push_back(e.shape()[0]);
    return s;
  };
  EXPECT_EQ(sizes(strata::chunk(strata::arange<double>(6), 4)), (std::vector<int64_t>{2, 2, 2}));
  EXPECT_EQ(sizes(strata::chunk(strata::arange<double>(5), 3)), (std::vector<int64_t>{2, 2, 1}));
  EXPECT_EQ(sizes(strata::chunk(strata::arange<double>(6), 3)), (std::vector<int64_t>{2, 2, 2}));
  EXPECT_EQ(sizes(strata::chunk(strata::arange<double>(2), 5)), (std::vector<int64_t>{1, 1}));
  EXPECT_EQ(sizes(strata::chunk(D(Shape{0}), 3)), (std::vector<int64_t>{0, 0, 0}));
  auto c = strata::chunk(x, 2, 1);
  ASSERT_EQ(c.size(), 2u);
  expect_values(c[1], {2, 3}, {4, 5, 6, 11, 12, 13});
  EXPECT_TRUE(c[1].storage() == x.storage());
}

// ------------------------------------------------------------------ index

TEST(Index, IndexSelectAndIndexAdd) {
  D x = strata::arange<double>(12).reshape({3, 4});
  expect_values(strata::index_select(x, 0, idx({2, 0, 2}, {3})), {3, 4}, {8, 9, 10, 11, 0, 1, 2, 3, 8, 9, 10, 11});
  expect_values(strata::index_select(x, 1, idx({3, 1}, {2})), {3, 2}, {3, 1, 7, 5, 11, 9});
  D xt = x.t();  // [4,3], not contiguous
  ASSERT_FALSE(xt.is_contiguous());
  expect_values(strata::index_select(xt, 1, idx({1}, {1})), {4, 1}, {4, 5, 6, 7});
  expect_values(strata::index_select(x, 0, idx({}, {0})), {0, 4}, {});
  // repeated indices accumulate
  D src = t({1, 2, 10, 20, 100, 200}, {3, 2});
  expect_values(strata::index_add(strata::zeros<double>({2, 2}), 0, idx({1, 0, 1}, {3}), src), {2, 2},
                {10, 20, 101, 202});
  expect_values(strata::index_add(x, 1, idx({0, 0}, {2}), t({1, 1, 1, 1, 1, 1}, {3, 2})), {3, 4},
                {2, 1, 2, 3, 6, 5, 6, 7, 10, 9, 10, 11});
}

TEST(Index, GatherAndScatterAddMatchNaiveLoops) {
  strata::Generator gen(3);
  D x = strata::randn<double>({4, 3, 5}, gen).permute({1, 0, 2});  // [3,4,5], not contiguous
  ASSERT_FALSE(x.is_contiguous());
  for (int axis = 0; axis < 3; ++axis) {
    SCOPED_TRACE(axis);
    Shape is{2, 3, 4};  // smaller than x off the axis
    is[axis] = 6;       // and longer than x along it (repeats)
    I index = strata::randint<int64_t>(0, x.shape()[axis], is, gen);
    D g = strata::gather(x, axis, index);
    std::vector<double> want;
    for_each_index(is, [&](const std::vector<int64_t>& i) {
      std::vector<int64_t> j = i;
      j[static_cast<std::size_t>(axis)] = bget(index, i);
      want.push_back(bget(x, j));
    });
    expect_values(g, is, want);

    Shape ss{3, 4, 5};
    ss[axis] = 7;  // src larger than the index everywhere
    D src = strata::randn<double>(ss, gen);
    D base = strata::randn<double>(x.shape(), gen);
    D out = strata::scatter_add(base, axis, index, src);
    std::vector<double> ref = base.to_vector();
    strata::Strides cs = strata::contiguous_strides(x.shape());
    for_each_index(is, [&](const std::vector<int64_t>& i) {
      int64_t off = 0;
      for (int d = 0; d < 3; ++d)
        off += (d == axis ? bget(index, i) : i[static_cast<std::size_t>(d)]) * cs[d];
      ref[static_cast<std::size_t>(off)] += bget(src, i);
    });
    expect_values(out, x.shape(), ref);
  }
  // hand-computed, as in the torch.gather docs
  D m = t({1, 2, 3, 4}, {2, 2});
  expect_values(strata::gather(m, 1, idx({0, 0, 1, 0}, {2, 2})), {2, 2}, {1, 1, 4, 3});
  expect_values(strata::scatter_add(strata::zeros<double>({2, 3}), 1, idx({0, 0, 2, 1}, {2, 2}), m), {2, 3},
                {3, 0, 0, 0, 4, 3});
}

TEST(Index, ScatterIsDeterministicAcrossThreadCounts) {
  strata::Generator gen(11);
  D src = strata::randn<double>({512, 256}, gen);
  I rows = strata::randint<int64_t>(0, 8, {512}, gen);
  I index = strata::randint<int64_t>(0, 8, {512, 256}, gen);
  int saved = strata::get_num_threads();
  std::vector<std::vector<double>> r;
  for (int n : {1, 2, 3}) {
    strata::set_num_threads(n);
    D a = strata::index_add(strata::zeros<double>({8, 256}), 0, rows, src);
    D b = strata::scatter_add(strata::zeros<double>({8, 256}), 0, index, src);
    std::vector<double> v = a.to_vector(), w = b.to_vector();
    v.insert(v.end(), w.begin(), w.end());
    r.push_back(v);
  }
  strata::set_num_threads(saved);
  EXPECT_EQ(r[0], r[1]);
  EXPECT_EQ(r[0], r[2]);
  // and equal to a serial loop in index order
  std::vector<double> ref(8 * 256, 0.0);
  std::vector<double> s = src.to_vector();
  std::vector<int64_t> rv = rows.to_vector();
  for (int i = 0; i < 512; ++i)
    for (int j = 0; j < 256; ++j) ref[static_cast<std::size_t>(rv[i] * 256 + j)] += s[static_cast<std::size_t>(i * 256 + j)];
  EXPECT_EQ(std::vector<double>(r[0].begin(), r[0].begin() + 8 * 256), ref);
}

// ------------------------------------------------------------------ errors

TEST(Errors, MessagesNameTheOpAndShapes) {
  D a = strata::zeros<double>({2, 3}), b = strata::zeros<double>({4});
  expect_error<strata::ShapeError>([&] { strata::add(a, b); }, {"add", "[2,3]", "[4]", "cannot be broadcast"});
  expect_error<strata::ShapeError>([&] { (void)(a * b); }, {"mul", "[2,3]", "[4]"});
  expect_error<strata::ShapeError>([&] { strata::where(strata::gt(a, 0.0), a, b); }, {"where", "[4]"});
  expect_error<strata::ShapeError>([&] { strata::masked_fill(b, strata::gt(a, 0.0), 1.0); },
                                   {"masked_fill", "[2,3]", "[4]"});
  expect_error<strata::ValueError>([&] { strata::clamp(a, 1.0, 0.0); }, {"clamp", "above"});
  expect_error<strata::ShapeError>([&] { strata::sum(a, 2); }, {"sum", "axis 2", "2 dimensions"});
  expect_error<strata::ShapeError>([&] { strata::mean(a, {0, -2}); }, {"mean", "listed twice"});
  expect_error<strata::ValueError>([&] { strata::var(strata::zeros<double>({1, 3}), 0); }, {"var", "too few"});
  expect_error<strata::ShapeError>([&] { strata::max(strata::zeros<double>({0, 3})); }, {"max", "empty", "[0,3]"});
  expect_error<strata::ShapeError>([&] { strata::argmax(a, 5); }, {"argmax", "axis 5"});
  expect_error<strata::ShapeError>([&] { a.reshape({4, 2}); }, {"reshape", "[2,3]", "[4,2]"});
  expect_error<strata::ShapeError>([&] { a.t().view({6}); }, {"view", "[3,2]", "reshape()"});
  expect_error<strata::ShapeError>([&] { a.permute({0, 0}); }, {"permute", "repeats"});
  expect_error<strata::ShapeError>([&] { a.expand({3, 3}); }, {"expand", "[2,3]", "[3,3]"});
  expect_error<strata::ShapeError>([&] { a.select(1, 3); }, {"select", "index 3", "size 3"});
  expect_error<strata::ValueError>([&] { a.slice(0, 0, 2, 0); }, {"slice", "step"});
  // join
  expect_error<strata::ShapeError>([&] { strata::cat<double>({a, b}, 0); }, {"cat", "[2,3]", "[4]"});
  expect_error<strata::ShapeError>([&] { strata::cat<double>({a, strata::zeros<double>({2, 4})}, 0); },
                                   {"cat", "[2,3]", "[2,4]", "outside axis 0"});
  expect_error<strata::ValueError>([&] { strata::cat<double>({}, 0); }, {"cat", "at least one"});
  expect_error<strata::ShapeError>([&] { strata::cat<double>({a, a}, 2); }, {"cat", "axis 2"});
  expect_error<strata::ShapeError>([&] { strata::stack<double>({a, a.t()}, 0); }, {"stack", "[2,3]", "[3,2]"});
  expect_error<strata::ShapeError>([&] { strata::stack<double>({a, a}, 3); }, {"stack", "axis 3"});
  expect_error<strata::ValueError>([&] { strata::split(a, 0, 1); }, {"split", "positive", "[2,3]"});
  expect_error<strata::ShapeError>([&] { strata::split(a, std::vector<int64_t>{1, 1}, 1); },
                                   {"split", "sum to 2", "[2,3]", "size 3"});
  expect_error<strata::ValueError>([&] { strata::chunk(a, 0, 1); }, {"chunk", "positive"});
  // index
  expect_error<strata::ValueError>([&] { strata::gather(a, 1, idx({0, 3}, {1, 2})); },
                                   {"gather", "index 3", "size 3"});
  expect_error<strata::ValueError>([&] { strata::gather(a, 0, idx({-1}, {1, 1})); }, {"gather", "index -1", "size 2"});
  expect_error<strata::ShapeError>([&] { strata::gather(a, 0, idx({0}, {1})); }, {"gather", "[1]", "[2,3]"});
  expect_error<strata::ShapeError>([&] { strata::gather(a, 0, idx({0, 0, 0, 0}, {1, 4})); },
                                   {"gather", "[1,4]", "[2,3]", "outside axis 0"});
  expect_error<strata::ValueError>([&] { strata::index_select(a, 0, idx({0, 2}, {2})); },
                                   {"index_select", "index 2", "size 2"});
  expect_error<strata::ShapeError>([&] { strata::index_select(a, 0, idx({0, 1}, {1, 2})); },
                                   {"index_select", "1-D", "[1,2]"});
  expect_error<strata::ShapeError>([&] { strata::index_add(a, 1, idx({0}, {1}), a); },
                                   {"index_add", "[2,3]", "[2,1]"});
  expect_error<strata::ValueError>([&] { strata::scatter_add(a, 1, idx({5}, {1, 1}), a); },
                                   {"scatter_add", "index 5", "size 3"});
  expect_error<strata::ShapeError>([&] { strata::scatter_add(a, 1, idx({0, 0}, {1, 2}), strata::zeros<double>({1, 1})); },
                                   {"scatter_add", "[1,2]", "src", "[1,1]"});
}

}  // namespace
