// The fused linear (ops/linalg.hpp: one node, the bias under the GEMM)
// against matmul + add: values and every gradient, with every input or only
// some needing one, in float and double.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include <strata/strata.hpp>

namespace {

// |got - want| <= tol * max(1, |want|) everywhere, reporting the worst element.
template <class T>
void expect_close(const strata::Tensor<T>& got, const strata::Tensor<T>& want, double tol, const std::string& what) {
  ASSERT_TRUE(got.defined()) << what;
  ASSERT_EQ(got.shape(), want.shape()) << what;
  std::vector<T> g = got.to_vector(), w = want.to_vector();
  double worst = 0;
  std::size_t at = 0;
  for (std::size_t k = 0; k < g.size(); ++k) {
    double err = std::fabs(static_cast<double>(g[k]) - static_cast<double>(w[k])) /
                 std::max(1.0, std::fabs(static_cast<double>(w[k])));
    if (!(err <= worst)) worst = err, at = k;  // NaN counts as worst
  }
  EXPECT_LE(worst, tol) << what << ": element " << at;
}

// The fused linear (one node, bias under the GEMM) against matmul + add, the
// values and the gradients, with every input or only some needing one.
template <class T>
void check_linear_matches_matmul_add(double tol) {
  strata::Generator gen(31);
  struct Case {
    std::vector<int64_t> x;  // x's shape, [..., in]
    int64_t out;
    bool bias;
    bool transposed = false;  // x a transposed view of its last two dims
  };
  // Small shapes; ones GEMM splits over threads (and whose bias fill runs in
  // parallel); x read transposed in place; empty rows or in_features.
  std::vector<Case> cases = {{{4}, 3, true},          {{5, 4}, 3, false},         {{2, 3, 4}, 5, true},
                             {{300, 70}, 130, true},  {{3, 100, 64}, 384, false}, {{3, 100, 64}, 96, true},
                             {{300, 70}, 130, true, true}, {{2, 50, 33}, 17, true, true}, {{0, 4}, 3, true},
                             {{2, 0}, 3, true}};
  for (const Case& c : cases) {
    strata::Shape xs(c.x);
    std::string name = xs.str() + " -> " + std::to_string(c.out) + (c.bias ? " with bias" : "") +
                       (c.transposed ? " (x transposed)" : "");
    SCOPED_TRACE(name);
    strata::Tensor<T> x0;
    if (c.transposed) {
      strata::Shape ts = xs;
      std::swap(ts[ts.ndim() - 1], ts[ts.ndim() - 2]);
      x0 = strata::randn<T>(ts, gen).transpose(-1, -2);
      ASSERT_FALSE(x0.is_contiguous());
    } else {
      x0 = strata::randn<T>(xs, gen);
    }
    const int64_t in = xs[xs.ndim() - 1];
    strata::Tensor<T> w0 = strata::randn<T>({c.out, in}, gen);
    strata::Tensor<T> b0 = c.bias ? strata::randn<T>({c.out}, gen) : strata::Tensor<T>();
    strata::Shape ys = xs;
    ys[ys.ndim() - 1] = c.out;
    strata::Tensor<T> r = strata::randn<T>(ys, gen);  // the backward seed
    // needs: x, w, b
    for (std::array<bool, 3> need : {std::array<bool, 3>{true, true, true}, {true, false, false}, {false, true, true},
                                     {false, false, true}}) {
      if (!c.bias && !need[0] && !need[1]) continue;
      auto leaf = [](const strata::Tensor<T>& t, bool grad) {
        if (!t.defined()) return t;
        strata::Tensor<T> l = t.detach();
        if (grad) l.requires_grad_();
        return l;
      };
      strata::Tensor<T> x = leaf(x0, need[0]), w = leaf(w0, need[1]), b = leaf(b0, need[2]);
      strata::Tensor<T> xr = leaf(x0, need[0]), wr = leaf(w0, need[1]), br = leaf(b0, need[2]);
      strata::Tensor<T> y = strata::linear(x, w, b);
      strata::Tensor<T> yr = strata::matmul(xr, wr.t());
      if (c.bias) yr = strata::add(yr, br);
      expect_close(y, yr, tol, "output");
      y.backward(r);
      yr.backward(r);
      if (need[0]) expect_close(x.grad(), xr.grad(), tol, "dx");
      else EXPECT_FALSE(x.grad().defined());
      if (need[1]) expect_close(w.grad(), wr.grad(), tol, "dw");
      else EXPECT_FALSE(w.grad().defined());
      if (c.bias && need[2]) expect_close(b.grad(), br.grad(), tol, "db");
    }
  }
}

}  // namespace

TEST(Linalg, FusedLinearMatchesMatmulPlusAdd) {
  check_linear_matches_matmul_add<double>(1e-12);
  check_linear_matches_matmul_add<float>(2e-5);
}

