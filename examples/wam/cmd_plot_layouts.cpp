// geolam_wam plot-layouts: success against the number of layouts. Reads
// the comparison folders (compare.json) of one learned row trained on
// demonstrations of N layouts, and the perception ceiling's results
// (ceiling --out) with its probe fitted on N layouts, and draws the in-domain
// success of both with their Wilson 95 % intervals, one point per N.
//
//   geolam_wam plot-layouts --row fast-wam --compare 250=sweep_250 500=sweep_500
//                           --ceiling 250=ceiling_250.json 500=ceiling_500.json --out layouts.png
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/io/json_file.hpp>
#include <strata/train/plot.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"

namespace {

namespace fs = std::filesystem;

struct PlotLayoutsArgs {
  std::string row = "fast-wam", domain = "id", out;
  std::vector<std::string> compare, ceiling;
};

// One point: N layouts and the success with its interval, in percent.
struct Point {
  int64_t layouts = 0;
  double rate = 0, lo = 0, hi = 0;
  int64_t successes = 0, trials = 0;
};

// "N=path" -> (N, path)
std::pair<int64_t, std::string> split_point(const std::string& spec, const char* flag) {
  const std::size_t eq = spec.find('=');
  int64_t n = 0;
  try {
    if (eq != std::string::npos) n = std::stoll(spec.substr(0, eq));
  } catch (const std::exception&) {
    n = 0;
  }
  if (eq == std::string::npos || n < 1)
    throw std::invalid_argument(std::string(flag) + ": expected LAYOUTS=PATH with LAYOUTS >= 1, got '" + spec + "'");
  return {n, spec.substr(eq + 1)};
}

Point point_from(int64_t layouts, const nlohmann::json& d, const std::string& where) {
  for (const char* key : {"successes", "trials", "ci95_lo", "ci95_hi"})
    if (!d.contains(key)) throw std::runtime_error(where + ": no \"" + key + "\"");
  Point p;
  p.layouts = layouts;
  p.successes = d["successes"].get<int64_t>();
  p.trials = d["trials"].get<int64_t>();
  p.rate = 100.0 * static_cast<double>(p.successes) / static_cast<double>(std::max<int64_t>(1, p.trials));
  p.lo = 100.0 * d["ci95_lo"].get<double>();
  p.hi = 100.0 * d["ci95_hi"].get<double>();
  return p;
}

// The learned row's point from a comparison folder (or its compare.json).
Point compare_point(const std::string& spec, const PlotLayoutsArgs& a) {
  const auto [n, path] = split_point(spec, "--compare");
  const std::string file = fs::is_directory(path) ? (fs::path(path) / "compare.json").string() : path;
  const nlohmann::json j = strata::io::read_json_file(file);
  for (const nlohmann::json& r : j.value("rows", nlohmann::json::array()))
    if (r.value("row", "") == a.row) {
      if (!r.contains(a.domain)) throw std::runtime_error(file + ": row '" + a.row + "' has no domain '" + a.domain + "'");
      return point_from(n, r[a.domain], file);
    }
  throw std::runtime_error(file + ": no row '" + a.row + "'");
}

Point ceiling_point(const std::string& spec, const PlotLayoutsArgs& a) {
  const auto [n, path] = split_point(spec, "--ceiling");
  const nlohmann::json j = strata::io::read_json_file(path);
  if (!j.contains("domains") || !j["domains"].contains(a.domain))
    throw std::runtime_error(path + ": no results for domain '" + a.domain + "' (written by geolam_wam ceiling --out?)");
  if (j.value("layouts", int64_t{0}) != n)
    throw std::runtime_error(path + ": its probe was fitted on " + std::to_string(j.value("layouts", int64_t{0})) +
                             " layouts, not " + std::to_string(n));
  return point_from(n, j["domains"][a.domain], path);
}

strata::train::PointSeries series(const std::string& title, std::vector<Point> points) {
  std::sort(points.begin(), points.end(), [](const Point& x, const Point& y) { return x.layouts < y.layouts; });
  strata::train::PointSeries s{.title = title};
  for (const Point& p : points) {
    s.x.push_back(static_cast<double>(p.layouts));
    s.y.push_back(p.rate);
    s.lo.push_back(p.lo);
    s.hi.push_back(p.hi);
  }
  return s;
}

void run_plot_layouts(const PlotLayoutsArgs& a) {
  if (a.compare.empty() && a.ceiling.empty()) throw std::invalid_argument("give --compare and/or --ceiling points");
  geolam::check_output_file(a.out, "--out");
  std::vector<Point> learned, ceiling;
  for (const std::string& s : a.compare) learned.push_back(compare_point(s, a));
  for (const std::string& s : a.ceiling) ceiling.push_back(ceiling_point(s, a));
  std::printf("| layouts | row | %s success | Wilson 95 %% |\n|---:|---|---|---|\n", a.domain.c_str());
  auto print = [](const std::vector<Point>& ps, const std::string& name) {
    for (const Point& p : ps)
      std::printf("| %lld | %s | %lld/%lld (%.0f %%) | [%.0f, %.0f] %% |\n", static_cast<long long>(p.layouts),
                  name.c_str(), static_cast<long long>(p.successes), static_cast<long long>(p.trials), p.rate, p.lo,
                  p.hi);
  };
  print(learned, a.row);
  print(ceiling, "perception ceiling");
  std::vector<strata::train::PointSeries> all;
  if (!learned.empty()) all.push_back(series(a.row + " (learned from N demonstrations)", learned));
  if (!ceiling.empty()) all.push_back(series("perception ceiling (probe fitted on N layouts)", ceiling));
  std::string why;
  if (!strata::train::plot_points(all, a.out,
                                  {.title = "success against the number of layouts (" + a.domain + ", Wilson 95 %)",
                                   .xlabel = "layouts",
                                   .ylabel = "success %",
                                   .log_x = true,
                                   .y_min = 0,
                                   .y_max = 100},
                                  &why))
    throw std::runtime_error(why);
  std::printf("\nwrote %s\n", a.out.c_str());
}

const geolam::cli::RegisterCommand register_plot_layouts{90, [](CLI::App& app) {
  auto args = std::make_shared<PlotLayoutsArgs>();
  CLI::App* sub = app.add_subcommand(
      "plot-layouts", "Plot success against the number of layouts: a learned row's comparisons and the perception "
                      "ceiling's results, with Wilson intervals (needs gnuplot)");
  sub->add_option("--compare", args->compare, "LAYOUTS=FOLDER: a comparison folder (or its compare.json) per size");
  sub->add_option("--ceiling", args->ceiling, "LAYOUTS=FILE: a ceiling --out results file per size");
  sub->add_option("--row", args->row, "The comparison row to plot")->capture_default_str();
  sub->add_option("--domain", args->domain, "id or ood")->check(CLI::IsMember({"id", "ood"}))->capture_default_str();
  sub->add_option("--out", args->out, "PNG to write")->required();
  sub->callback([args] { run_plot_layouts(*args); });
}};

}  // namespace
