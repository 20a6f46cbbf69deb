#pragma once
// Paired comparisons between the rows of the ablation table. Every row is
// trained and probed with the same seeds, so the runs of two rows pair up by
// seed: seed s of row A and seed s of row B share the data order, the
// initialization stream and the probes' own seeds. The difference of the
// pair, d_s = A_s − B_s, removes what the seed does to both; its mean over
// the n common seeds comes with the Student-t 95 % interval
//   mean(d) ± t_{0.975, n−1} · sd(d) / √n,
// which resolves a gap smaller than either row's own spread across seeds. An
// interval that excludes zero says the two rows differ at that level; one
// that contains it says the seeds cannot tell them apart, whatever the means.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "geolam/probe/probe_results.hpp"

namespace geolam {

struct PairedDifference {
  double mean = std::nan(""), lo = std::nan(""), hi = std::nan("");  // of A − B; lo, hi: the 95 % t-interval
  int pairs = 0;                                                       // seeds with a finite value in both rows
  bool excludes_zero() const { return pairs >= 2 && (lo > 0 || hi < 0); }
};

// The p-quantile of Student's t with df degrees of freedom (df >= 1, 0 < p < 1).
double student_t_quantile(double p, int df);

// Pairs a[i] with b[i] (same seed), skipping pairs with a non-finite side.
PairedDifference paired_difference(const std::vector<double>& a, const std::vector<double>& b);

// One comparison of the table: row `a` against row `b` (names as in ResultRow).
struct RowComparison {
  std::string a, b;
};

// The paired differences of every comparison on the regression columns
// (robot and human MSE of the MLP probe, robot and human MSE of the linear
// probe) and on the paired-confounder ratio, as a Markdown table; comparisons
// whose rows are missing are left out.
std::string markdown_paired(const std::vector<ResultRow>& rows, const std::vector<RowComparison>& comparisons);
nlohmann::json paired_to_json(const std::vector<ResultRow>& rows, const std::vector<RowComparison>& comparisons);

// ---------------------------------------------------------------- inline definitions

namespace paired_detail {

// The regularized incomplete beta function I_x(a, b), from its continued
// fraction (evaluated by the modified Lentz method), on the side of x where
// the fraction converges quickly and by symmetry on the other.
inline double incomplete_beta(double x, double a, double b) {
  if (x <= 0) return 0;
  if (x >= 1) return 1;
  const double log_front = std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) + a * std::log(x) + b * std::log1p(-x);
  if (x > (a + 1) / (a + b + 2)) return 1.0 - incomplete_beta(1.0 - x, b, a);
  constexpr double tiny = 1e-300, eps = 1e-15;
  double c = 1.0, d = 1.0 - (a + b) * x / (a + 1);
  if (std::abs(d) < tiny) d = tiny;
  d = 1.0 / d;
  double f = d;
  for (int m = 1; m <= 400; ++m) {
    // The even step, then the odd one, of the fraction's coefficients.
    const double even = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m));
    d = 1.0 + even * d;
    if (std::abs(d) < tiny) d = tiny;
    c = 1.0 + even / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    f *= d * c;
    const double odd = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1));
    d = 1.0 + odd * d;
    if (std::abs(d) < tiny) d = tiny;
    c = 1.0 + odd / c;
    if (std::abs(c) < tiny) c = tiny;
    d = 1.0 / d;
    const double step = d * c;
    f *= step;
    if (std::abs(step - 1.0) < eps) break;
  }
  return std::exp(log_front) * f / a;
}

// P(T <= t) for Student's t with df degrees of freedom.
inline double student_t_cdf(double t, int df) {
  const double nu = df;
  const double tail = 0.5 * incomplete_beta(nu / (nu + t * t), 0.5 * nu, 0.5);  // P(T > |t|)
  return t >= 0 ? 1.0 - tail : tail;
}

struct Column {
  const char* title;
  double ProbeResults::*field;
};
inline const std::vector<Column>& columns() {
  static const std::vector<Column> c = {{"Robot MSE", &ProbeResults::robot_mse},
                                        {"Human MSE", &ProbeResults::human_mse},
                                        {"Robot linear MSE", &ProbeResults::robot_linear_mse},
                                        {"Human linear MSE", &ProbeResults::human_linear_mse},
                                        {"Confounder ratio", &ProbeResults::confounder_mean}};
  return c;
}

// The two rows' values of one column, paired by seed (seeds of both rows only).
inline std::pair<std::vector<double>, std::vector<double>> paired_values(const ResultRow& a, const ResultRow& b,
                                                                         double ProbeResults::*field) {
  std::map<uint64_t, double> of_b;
  for (const ProbeResults& r : b.runs) of_b[r.seed] = r.*field;
  std::vector<double> x, y;
  for (const ProbeResults& r : a.runs) {
    const auto it = of_b.find(r.seed);
    if (it == of_b.end()) continue;
    x.push_back(r.*field);
    y.push_back(it->second);
  }
  return {x, y};
}

inline const ResultRow* find_row(const std::vector<ResultRow>& rows, const std::string& name) {
  for (const ResultRow& r : rows)
    if (r.name == name) return &r;
  return nullptr;
}

inline std::string signed_fixed(double v) {
  if (!std::isfinite(v)) return "–";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%+.3f", v);
  return buf;
}

}  // namespace paired_detail

inline double student_t_quantile(double p, int df) {
  if (!(p > 0 && p < 1)) throw std::invalid_argument("student_t_quantile: p must be in (0, 1)");
  if (df < 1) throw std::invalid_argument("student_t_quantile: df must be >= 1, got " + std::to_string(df));
  if (p < 0.5) return -student_t_quantile(1.0 - p, df);
  // Bisection on the CDF, which is increasing: 200 halvings of [0, 1e6]
  // reach double precision long before the loop ends.
  double lo = 0, hi = 1e6;
  for (int i = 0; i < 200 && hi - lo > 1e-13 * std::max(1.0, lo); ++i) {
    const double mid = 0.5 * (lo + hi);
    (paired_detail::student_t_cdf(mid, df) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

inline PairedDifference paired_difference(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size())
    throw std::invalid_argument("paired_difference: " + std::to_string(a.size()) + " values against " +
                                std::to_string(b.size()));
  std::vector<double> d;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::isfinite(a[i]) && std::isfinite(b[i])) d.push_back(a[i] - b[i]);
  PairedDifference out;
  out.pairs = static_cast<int>(d.size());
  if (d.empty()) return out;
  double s = 0;
  for (double v : d) s += v;
  out.mean = s / static_cast<double>(d.size());
  if (d.size() < 2) return out;  // no spread, no interval
  double ss = 0;
  for (double v : d) ss += (v - out.mean) * (v - out.mean);
  const double n = static_cast<double>(d.size());
  const double half = student_t_quantile(0.975, out.pairs - 1) * std::sqrt(ss / (n - 1)) / std::sqrt(n);
  out.lo = out.mean - half;
  out.hi = out.mean + half;
  return out;
}

inline std::string markdown_paired(const std::vector<ResultRow>& rows, const std::vector<RowComparison>& comparisons) {
  namespace detail = paired_detail;
  std::string out = "| Comparison (A − B) |", rule = "|---|";
  for (const detail::Column& c : detail::columns()) {
    out.append(" ").append(c.title).append(" |");
    rule.append("---|");
  }
  out.append(" Seeds |\n").append(rule).append("---:|\n");
  for (const RowComparison& cmp : comparisons) {
    const ResultRow* a = detail::find_row(rows, cmp.a);
    const ResultRow* b = detail::find_row(rows, cmp.b);
    if (a == nullptr || b == nullptr) continue;
    out.append("| ").append(cmp.a).append(" − ").append(cmp.b).append(" |");
    int seeds = 0;
    for (const detail::Column& c : detail::columns()) {
      const auto [x, y] = detail::paired_values(*a, *b, c.field);
      const PairedDifference d = paired_difference(x, y);
      seeds = std::max(seeds, d.pairs);
      out.append(" ").append(detail::signed_fixed(d.mean));
      if (std::isfinite(d.lo))
        out.append(" [").append(detail::signed_fixed(d.lo)).append(", ").append(detail::signed_fixed(d.hi)).append("]");
      if (d.excludes_zero()) out.append(" *");
      out.append(" |");
    }
    out.append(" ").append(std::to_string(seeds)).append(" |\n");
  }
  out.append("\nMean of the per-seed differences A − B with its 95 % t-interval; * marks an interval that excludes 0 "
             "(an MSE difference below 0: A's probe errs less; a confounder-ratio difference below 0: a changed "
             "confounder moves A's code less).\n");
  return out;
}

inline nlohmann::json paired_to_json(const std::vector<ResultRow>& rows, const std::vector<RowComparison>& comparisons) {
  namespace detail = paired_detail;
  auto number = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); };
  nlohmann::json out = nlohmann::json::array();
  for (const RowComparison& cmp : comparisons) {
    const ResultRow* a = detail::find_row(rows, cmp.a);
    const ResultRow* b = detail::find_row(rows, cmp.b);
    if (a == nullptr || b == nullptr) continue;
    nlohmann::json j = {{"a", cmp.a}, {"b", cmp.b}};
    for (const detail::Column& c : detail::columns()) {
      const auto [x, y] = detail::paired_values(*a, *b, c.field);
      const PairedDifference d = paired_difference(x, y);
      j[c.title] = {{"mean", number(d.mean)}, {"ci95", {number(d.lo), number(d.hi)}}, {"pairs", d.pairs},
                    {"excludes_zero", d.excludes_zero()}};
    }
    out.push_back(j);
  }
  return out;
}

}  // namespace geolam
