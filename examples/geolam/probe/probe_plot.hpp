#pragma once
// The ablation's figure: per row, the robot regression MSE of the linear and
// the MLP probe, as the mean over the row's seeds with its Student-t 95 %
// interval (mean ± t₀.₉₇₅,ₙ₋₁ · sd / √n; a point without a bar for one seed).
//
//   std::string why;
//   if (!geolam::plot_probe_rows(rows, "ablation.png", &why)) std::cerr << "no figure: " << why << "\n";
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include <strata/train/plot.hpp>

#include "geolam/probe/paired_difference.hpp"
#include "geolam/probe/probe_results.hpp"

namespace geolam {

// The mean of the finite values and the half-width of its 95 % t-interval
// (NaN with fewer than 2 values).
inline std::pair<double, double> mean_and_t_halfwidth(const std::vector<double>& values) {
  const MeanSpread m = mean_spread(values);
  if (m.count < 2) return {m.mean, std::nan("")};
  return {m.mean, student_t_quantile(0.975, m.count - 1) * m.spread / std::sqrt(static_cast<double>(m.count))};
}

inline bool plot_probe_rows(const std::vector<ResultRow>& rows, const std::string& png, std::string* why = nullptr) {
  struct Column {
    const char* title;
    double ProbeResults::*field;
    double offset;  // side by side at each row
  };
  const std::vector<Column> columns = {{"robot linear probe", &ProbeResults::robot_linear_mse, -0.08},
                                       {"robot MLP probe", &ProbeResults::robot_mse, 0.08}};
  std::vector<strata::train::PointSeries> series;
  for (const Column& c : columns) {
    strata::train::PointSeries s{.title = c.title};
    for (std::size_t i = 0; i < rows.size(); ++i) {
      std::vector<double> v;
      for (const ProbeResults& r : rows[i].runs) v.push_back(r.*(c.field));
      const auto [mean, half] = mean_and_t_halfwidth(v);
      if (!std::isfinite(mean)) continue;
      const double h = std::isfinite(half) ? half : 0.0;
      s.x.push_back(static_cast<double>(i) + c.offset);
      s.y.push_back(mean);
      s.lo.push_back(mean - h);
      s.hi.push_back(mean + h);
    }
    if (!s.x.empty()) series.push_back(std::move(s));
  }
  strata::train::PointPlotOptions o{.title = "robot regression probe MSE (mean over seeds, 95 % t-interval)",
                                    .ylabel = "MSE, standardized targets (1: the training mean)",
                                    .lines = false,
                                    .width = 1100,
                                    .height = 600};
  for (std::size_t i = 0; i < rows.size(); ++i) o.xtics.emplace_back(static_cast<double>(i), rows[i].name);
  return strata::train::plot_points(series, png, o, why);
}

}  // namespace geolam
