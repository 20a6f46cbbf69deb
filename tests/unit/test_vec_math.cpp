// The vector math under the fused kernels (ops/vec_math.hpp): erf and exp on
// every lane type this build has, against double precision, and the fused
// GELUs (erf form and tanh approximation) built on them.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <strata/strata.hpp>

namespace {

using strata::Shape;

// Units in the last place of the float nearest r (denormal spacing near 0).
double float_ulp(double r) {
  float f = std::fabs(static_cast<float>(r));
  if (!(f < std::numeric_limits<float>::max())) return std::numeric_limits<double>::infinity();
  return std::max<double>(std::nextafter(f, INFINITY) - f, std::numeric_limits<float>::denorm_min());
}

// Every 2^15-th positive float (256 per binade, up to inf), its negative, and
// a dense grid over [lo, hi]; the worst error in ulps of f against ref.
template <class V, class F, class R>
double worst_ulps(F f, R ref, double lo, double hi) {
  std::vector<float> xs;
  for (uint32_t b = 0; b < 0x7f800000u; b += 1u << 15) {
    float x = std::bit_cast<float>(b);
    if (x >= lo && x <= hi) xs.push_back(x);
    if (-x >= lo && -x <= hi) xs.push_back(-x);
  }
  for (int i = 0; i <= 30000; ++i) xs.push_back(static_cast<float>(lo + (hi - lo) * i / 30000.0));
  std::vector<float> ys(xs.size());
  strata::detail::vec::apply<V>(xs.data(), ys.data(), static_cast<int64_t>(xs.size()), f);
  double worst = 0;
  for (std::size_t i = 0; i < xs.size(); ++i) {
    double r = ref(static_cast<double>(xs[i]));
    worst = std::max(worst, std::fabs(ys[i] - r) / float_ulp(r));
  }
  return worst;
}

// One float through lane type V (the other lanes zero).
template <class V, class F>
float one(F f, float x) {
  float y;
  strata::detail::vec::apply<V>(&x, &y, 1, f);
  return y;
}

template <class V>
void check_vec_math(const char* lanes) {
  SCOPED_TRACE(lanes);
  namespace vec = strata::detail::vec;
  auto erf = [](auto v) { return vec::erf(v); };
  auto exp = [](auto v) { return vec::exp(v); };
  // Measured at 0.9 (erf) and 1.02 (exp) ulps; std::erff itself is at 0.8.
  EXPECT_LE((worst_ulps<V>(erf, [](double x) { return std::erf(x); }, -12.0, 12.0)), 2.0);
  EXPECT_LE((worst_ulps<V>(exp, [](double x) { return std::exp(x); }, -110.0, 95.0)), 2.0);
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_EQ(one<V>(erf, inf), 1.0f);
  EXPECT_EQ(one<V>(erf, -inf), -1.0f);
  EXPECT_TRUE(std::signbit(one<V>(erf, -0.0f)));
  EXPECT_NEAR(one<V>(erf, 1e-40f), 1.1283791670955126 * 1e-40, 1.5e-45);  // a denormal
  EXPECT_TRUE(std::isnan(one<V>(erf, NAN)));
  EXPECT_EQ(one<V>(exp, -inf), 0.0f);
  EXPECT_EQ(one<V>(exp, inf), inf);
  EXPECT_EQ(one<V>(exp, 89.0f), inf);
  EXPECT_EQ(one<V>(exp, -200.0f), 0.0f);
  EXPECT_GT(one<V>(exp, -100.0f), 0.0f);  // gradual underflow, not flushed
  EXPECT_TRUE(std::isnan(one<V>(exp, NAN)));
}

TEST(VecMath, ErfAndExpAreWithinTwoUlpsOnEveryLaneType) {
  check_vec_math<strata::detail::vec::VecF1>("portable");
#if defined(__AVX2__) && defined(__FMA__)
  check_vec_math<strata::detail::vec::VecF8>("avx2");
#endif
#if defined(__AVX512F__)
  check_vec_math<strata::detail::vec::VecF16>("avx512");
#endif
}

// The fused float GELU (this build's lanes) against the formula in double,
// forward and backward, over lengths with vector tails, large |x| and a
// non-contiguous input. The erf form's 1 + erf(x/√2) cancels for negative x,
// in float as in the formula: the bound is a few ulps of 1 times |x|.
TEST(VecMath, FusedGeluMatchesTheErfFormula) {
  strata::Generator gen(8);
  auto xs = strata::cat<float>({strata::randn<float>({1000}, gen) * 3.0f, strata::linspace<float>(-12, 12, 37)}, 0);
  auto x = xs.requires_grad_();
  auto dy = strata::randn<float>(x.shape(), gen);
  auto y = strata::gelu(x);
  y.backward(dy);
  std::vector<float> xv = x.to_vector(), yv = y.to_vector(), gv = x.grad().to_vector(), dv = dy.to_vector();
  for (std::size_t i = 0; i < xv.size(); ++i) {
    double v = xv[i], cdf = 0.5 * (1 + std::erf(v / std::sqrt(2.0)));
    double pdf = std::exp(-0.5 * v * v) / std::sqrt(2 * M_PI);
    EXPECT_NEAR(yv[i], v * cdf, 4e-7 * (std::fabs(v) + 1e-30)) << "gelu(" << v << ")";
    EXPECT_NEAR(gv[i], dv[i] * (cdf + v * pdf), 4e-7 * std::fabs(dv[i]) * (1 + std::fabs(v))) << "gelu'(" << v << ")";
  }
  auto xt = strata::randn<float>({40, 3}, gen).t();  // [3, 40], not contiguous
  ASSERT_FALSE(xt.is_contiguous());
  std::vector<float> a = strata::gelu(xt).to_vector(), b = strata::gelu(xt.contiguous()).to_vector();
  EXPECT_EQ(a, b);
  EXPECT_TRUE(std::isnan(strata::gelu(strata::from_vector<float>({NAN}, Shape{1})).item()));
}

// The fused float tanh GELU, x·σ(2u) = ½x(1 + tanh u), u = √(2/π)(x +
// 0.044715x³), against the formula in double, forward and backward. exp(−2u)
// in float carries the rounding of its argument, |2u|·ε relative: the bound is
// a few ulps times (1 + |2u|) of each term. Far out the result is x (or 0) and
// the gradient dy (or 0), NaN stays NaN.
TEST(VecMath, FusedTanhGeluMatchesTheTanhFormula) {
  strata::Generator gen(9);
  auto xs = strata::cat<float>({strata::randn<float>({1000}, gen) * 3.0f, strata::linspace<float>(-12, 12, 37)}, 0);
  auto x = xs.requires_grad_();
  auto dy = strata::randn<float>(x.shape(), gen);
  auto y = strata::gelu(x, strata::GeluApprox::tanh);
  y.backward(dy);
  std::vector<float> xv = x.to_vector(), yv = y.to_vector(), gv = x.grad().to_vector(), dv = dy.to_vector();
  const double k = std::sqrt(2 / M_PI), c = 0.044715;
  for (std::size_t i = 0; i < xv.size(); ++i) {
    // ½(1 + tanh u) = σ(2u) and ½(1 − tanh² u) = 2σ(2u)(1 − σ(2u)), in the
    // forms that do not cancel in double either (1 + tanh u does, for u < −5).
    const double v = xv[i], u = k * (v + c * v * v * v), e = std::exp(-2 * u), sg = 1 / (1 + e);
    const double cond = 1 + 2 * std::fabs(u);
    const double want = v * sg, cdf_term = sg, pdf_term = v * 2 * sg * sg * e * k * (1 + 3 * c * v * v);
    EXPECT_NEAR(yv[i], want, 1e-6 * cond * std::fabs(want) + 1e-37) << "gelu_tanh(" << v << ")";
    // (1e-35 absolute: the gradient is set to 0 below x ≈ -9.5, where it is under 1e-34.)
    EXPECT_NEAR(gv[i], dv[i] * (cdf_term + pdf_term),
                1e-6 * cond * std::fabs(dv[i]) * (std::fabs(cdf_term) + std::fabs(pdf_term)) + 1e-35)
        << "gelu_tanh'(" << v << ")";
  }
  auto ends = strata::from_vector<float>({-30.0f, -12.0f, 12.0f, 30.0f, NAN}, Shape{5}).requires_grad_();
  auto ye = strata::gelu(ends, strata::GeluApprox::tanh);
  ye.backward(strata::ones<float>(ye.shape()));
  const std::vector<float> yev = ye.to_vector(), gev = ends.grad().to_vector();
  EXPECT_EQ(yev[0], 0.0f);
  EXPECT_EQ(yev[2], 12.0f);
  EXPECT_EQ(yev[3], 30.0f);
  EXPECT_EQ(gev[0], 0.0f);
  EXPECT_EQ(gev[1], 0.0f);
  EXPECT_EQ(gev[2], 1.0f);
  EXPECT_EQ(gev[3], 1.0f);
  EXPECT_TRUE(std::isnan(yev[4]));
  EXPECT_TRUE(std::isnan(gev[4]));
}

}  // namespace
