#pragma once
/// @file
/// Plots for a training run: loss curves from a metrics file (JSONL or CSV, as
/// MetricsLogger writes them) to PNG through gnuplot, when gnuplot is
/// installed; results as points with error bars (plot_points); and
/// (image.hpp) PNG images and image grids of tensors.
///
/// @code
///   std::string why;
///   if (!strata::train::plot_metrics("run/metrics.jsonl", "run/loss.png", {}, &why))
///     std::cerr << "no plot: " << why << "\n";
///   // success against data size, with 95 % intervals:
///   strata::train::plot_points({{.title = "baseline", .x = {250, 500}, .y = {42, 50}, .lo = {29, 37}, .hi = {56, 63}}},
///                              "success.png", {.xlabel = "layouts", .ylabel = "success %", .log_x = true});
/// @endcode
///
/// A missing or failing gnuplot returns false with the reason: a plot is never
/// worth failing a training run for.
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "image.hpp"
#include "metrics.hpp"

namespace strata::train {

struct PlotOptions {
  std::vector<std::string> keys{};  // numeric keys to plot; empty = every numeric key but x and "epoch"
  std::string x = "step";
  std::string title{};
  bool log_y = false;
  int width = 960, height = 540;
  std::string gnuplot = "gnuplot";  // program name or path
};

namespace detail {
// gnuplot single-quoted string: a quote is written twice.
inline std::string gnuplot_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("''") : std::string(1, c);
  return out + "'";
}
inline std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}
// Runs a command, returns (exit status, combined output).
inline std::pair<int, std::string> run_command(const std::string& cmd) {
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (p == nullptr) return {-1, "popen failed"};
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof buf, p) != nullptr) out += buf;
  int status = ::pclose(p);
  int code = status == -1 ? -1 : (WIFEXITED(status) ? WEXITSTATUS(status) : 128);
  return {code, out};
}
inline std::string number(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

// Writes the data sets (one block per set, selected with `index i`) and a
// script of `preamble` then "plot" with clause(data file, i) per set, and runs
// gnuplot: the antialiased pngcairo terminal first, the libgd png terminal as
// the fallback. `who` begins the messages.
inline bool run_gnuplot(const std::vector<std::vector<std::vector<double>>>& sets, const std::string& preamble,
                        const std::function<std::string(const std::string&, std::size_t)>& clause,
                        const std::string& png_path, const std::string& title, int width, int height,
                        const std::string& gnuplot, const std::string& who, std::string* message) {
  auto fail = [&](const std::string& why) {
    if (message) *message = who + ": " + why;
    return false;
  };
  namespace fs = std::filesystem;
  static std::atomic<int> counter{0};
  std::error_code ec;
  fs::path dir = fs::temp_directory_path(ec);
  if (ec) dir = ".";
  const std::string stem = "strata_plot_" + std::to_string(::getpid()) + "_" + std::to_string(counter.fetch_add(1));
  const fs::path data = dir / (stem + ".dat"), script = dir / (stem + ".gp");
  struct Cleanup {
    fs::path a, b;
    ~Cleanup() {
      std::error_code e;
      fs::remove(a, e);
      fs::remove(b, e);
    }
  } cleanup{data, script};
  {
    std::ofstream d(data);
    if (!d) return fail("cannot write the temporary file " + data.string());
    d.precision(17);
    for (const auto& rows : sets) {
      for (const auto& row : rows) {
        for (std::size_t j = 0; j < row.size(); ++j) d << (j ? " " : "") << row[j];
        d << '\n';
      }
      d << "\n\n";  // gnuplot: a new data set
    }
  }
  auto write_script = [&](const std::string& terminal) {
    std::ofstream s(script);
    s << "set terminal " << terminal << " size " << width << "," << height << "\n";
    s << "set output " << gnuplot_quote(png_path) << "\n";
    if (!title.empty()) s << "set title " << gnuplot_quote(title) << " noenhanced\n";
    s << "set key noenhanced\nset grid\n" << preamble << "plot ";
    for (std::size_t i = 0; i < sets.size(); ++i) s << (i ? ", \\\n     " : "") << clause(data.string(), i);
    s << "\nset output\n";
    return static_cast<bool>(s);
  };
  std::string last;
  for (const char* terminal : {"pngcairo", "png"}) {
    if (!write_script(terminal)) return fail("cannot write the temporary file " + script.string());
    std::error_code rm;
    fs::remove(png_path, rm);
    auto [code, out] = run_command(shell_quote(gnuplot) + " " + shell_quote(script.string()));
    if (code == 127) return fail("gnuplot not found ('" + gnuplot + "'); install gnuplot-nox");
    if (code == 0 && fs::exists(png_path, rm) && fs::file_size(png_path, rm) > 0) return true;
    last = "gnuplot (" + std::string(terminal) + ") exited with status " + std::to_string(code) +
           (out.empty() ? "" : ": " + out);
  }
  return fail(last);
}
}  // namespace detail

/// Plots the curves of a metrics file into a PNG through gnuplot, one line per (split, key), as in
/// "train loss" and "eval loss". Returns false
/// (and sets *message) when there is nothing to plot or gnuplot is missing or fails.
inline bool plot_metrics(const std::string& metrics_path, const std::string& png_path, const PlotOptions& o = {},
                         std::string* message = nullptr) {
  auto fail = [&](const std::string& why) {
    if (message) *message = why;
    return false;
  };
  std::vector<MetricRow> rows;
  try {
    rows = read_metrics(metrics_path);
  } catch (const Error& e) {
    return fail(e.what());
  }
  // series name -> (x, y) points, in the order series first appear
  std::vector<std::pair<std::string, std::vector<std::pair<double, double>>>> series;
  std::map<std::string, std::size_t> index;
  for (const auto& row : rows) {
    const MetricValue* xv = nullptr;
    std::string split;
    for (const auto& [k, v] : row) {
      if (k == o.x && v.is_number()) xv = &v;
      if (k == "split" && v.is_string()) split = v.string();
    }
    if (xv == nullptr) continue;
    for (const auto& [k, v] : row) {
      if (k == o.x || k == "split" || !v.is_number() || !std::isfinite(v.number())) continue;
      bool wanted = o.keys.empty() ? k != "epoch" : false;
      for (const auto& want : o.keys) wanted = wanted || want == k;
      if (!wanted) continue;
      std::string name = split.empty() ? k : split + " " + k;
      auto it = index.find(name);
      if (it == index.end()) {
        it = index.emplace(name, series.size()).first;
        series.emplace_back(name, std::vector<std::pair<double, double>>{});
      }
      series[it->second].second.emplace_back(xv->number(), v.number());
    }
  }
  if (series.empty()) return fail("plot_metrics: '" + metrics_path + "' has no numeric series to plot");

  std::vector<std::vector<std::vector<double>>> sets;
  for (const auto& [name, pts] : series) {
    std::vector<std::vector<double>> points;
    for (const auto& [x, y] : pts) points.push_back({x, y});
    sets.push_back(std::move(points));
  }
  std::string preamble = "set xlabel " + detail::gnuplot_quote(o.x) + " noenhanced\n";
  if (o.log_y) preamble += "set logscale y\n";
  return detail::run_gnuplot(
      sets, preamble,
      [&](const std::string& data, std::size_t i) {
        return detail::gnuplot_quote(data) + " index " + std::to_string(i) + " using 1:2 with lines lw 2 title " +
               detail::gnuplot_quote(series[i].first);
      },
      png_path, o.title, o.width, o.height, o.gnuplot, "plot_metrics", message);
}

/// One series of plot_points: points (x[i], y[i]), with the interval
/// [lo[i], hi[i]] drawn as an error bar when lo and hi are given.
struct PointSeries {
  std::string title{};
  std::vector<double> x{}, y{}, lo{}, hi{};
};

struct PointPlotOptions {
  std::string title{}, xlabel{}, ylabel{};
  bool log_x = false;
  bool lines = true;                                    // join each series' points; false: points only
  double y_min = std::nan(""), y_max = std::nan("");    // the y range; NaN: gnuplot's choice
  std::vector<std::pair<double, std::string>> xtics{};  // labelled ticks (e.g. table rows); empty: numeric
  int width = 960, height = 540;
  std::string gnuplot = "gnuplot";
};

/// Plots series of points joined by lines, with error bars where a series
/// has intervals, into a PNG through gnuplot. Returns false (and sets
/// *message) when a series is malformed or gnuplot is missing or fails.
inline bool plot_points(const std::vector<PointSeries>& series, const std::string& png_path,
                        const PointPlotOptions& o = {}, std::string* message = nullptr) {
  std::vector<std::vector<std::vector<double>>> sets;
  for (const PointSeries& s : series) {
    const bool bars = !s.lo.empty() || !s.hi.empty();
    if (s.x.empty() || s.x.size() != s.y.size() || (bars && (s.lo.size() != s.x.size() || s.hi.size() != s.x.size()))) {
      if (message) *message = "plot_points: series '" + s.title + "' needs as many x as y values (and lo, hi, if any)";
      return false;
    }
    std::vector<std::vector<double>> rows;
    for (std::size_t i = 0; i < s.x.size(); ++i)
      rows.push_back(bars ? std::vector<double>{s.x[i], s.y[i], s.lo[i], s.hi[i]} : std::vector<double>{s.x[i], s.y[i]});
    sets.push_back(std::move(rows));
  }
  if (sets.empty()) {
    if (message) *message = "plot_points: no series to plot";
    return false;
  }
  std::string preamble;
  if (!o.xlabel.empty()) preamble += "set xlabel " + detail::gnuplot_quote(o.xlabel) + " noenhanced\n";
  if (!o.ylabel.empty()) preamble += "set ylabel " + detail::gnuplot_quote(o.ylabel) + " noenhanced\n";
  if (o.log_x) preamble += "set logscale x 2\n";
  if (std::isfinite(o.y_min) || std::isfinite(o.y_max))
    preamble += "set yrange [" + (std::isfinite(o.y_min) ? detail::number(o.y_min) : std::string("*")) + ":" +
                (std::isfinite(o.y_max) ? detail::number(o.y_max) : std::string("*")) + "]\n";
  if (!o.xtics.empty()) {
    preamble += "set xtics (";
    for (std::size_t i = 0; i < o.xtics.size(); ++i)
      preamble += (i ? ", " : "") + detail::gnuplot_quote(o.xtics[i].second) + " " + detail::number(o.xtics[i].first);
    preamble += ") rotate by -30 noenhanced\n";
    preamble += "set xrange [" + detail::number(o.xtics.front().first - 0.5) + ":" +
                detail::number(o.xtics.back().first + 0.5) + "]\n";
  }
  return detail::run_gnuplot(
      sets, preamble,
      [&](const std::string& data, std::size_t i) {
        const bool bars = sets[i].front().size() == 4;
        const std::string src = detail::gnuplot_quote(data) + " index " + std::to_string(i);
        const std::string title = detail::gnuplot_quote(series[i].title);
        if (!bars) return src + " using 1:2 with " + (o.lines ? "linespoints" : "points") + " lw 2 pt 7 title " + title;
        return src + " using 1:2:3:4 with " + (o.lines ? "yerrorlines" : "yerrorbars") + " lw 2 pt 7 title " + title;
      },
      png_path, o.title, o.width, o.height, o.gnuplot, "plot_points", message);
}

}  // namespace strata::train
