#pragma once
/// @file
/// Plots for a training run: loss curves from a metrics file (JSONL or CSV, as
/// MetricsLogger writes them) to PNG through gnuplot, when gnuplot is
/// installed; and (image.hpp) PNG images and image grids of tensors.
///
/// @code
///   std::string why;
///   if (!strata::train::plot_metrics("run/metrics.jsonl", "run/loss.png", {}, &why))
///     std::cerr << "no plot: " << why << "\n";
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
#include <map>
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

  namespace fs = std::filesystem;
  static std::atomic<int> counter{0};
  std::error_code ec;
  fs::path dir = fs::temp_directory_path(ec);
  if (ec) dir = ".";
  const std::string stem =
      "strata_plot_" + std::to_string(::getpid()) + "_" + std::to_string(counter.fetch_add(1));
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
    if (!d) return fail("plot_metrics: cannot write the temporary file " + data.string());
    d.precision(17);
    for (const auto& [name, pts] : series) {
      for (const auto& [x, y] : pts) d << x << ' ' << y << '\n';
      d << "\n\n";  // gnuplot: a new data set, selected with `index i`
    }
  }
  auto write_script = [&](const std::string& terminal) {
    std::ofstream s(script);
    s << "set terminal " << terminal << " size " << o.width << "," << o.height << "\n";
    s << "set output " << detail::gnuplot_quote(png_path) << "\n";
    if (!o.title.empty()) s << "set title " << detail::gnuplot_quote(o.title) << " noenhanced\n";
    s << "set xlabel " << detail::gnuplot_quote(o.x) << " noenhanced\n";
    s << "set key noenhanced\nset grid\n";
    if (o.log_y) s << "set logscale y\n";
    s << "plot ";
    for (std::size_t i = 0; i < series.size(); ++i) {
      s << (i ? ", \\\n     " : "") << detail::gnuplot_quote(data.string()) << " index " << i
        << " using 1:2 with lines lw 2 title " << detail::gnuplot_quote(series[i].first);
    }
    s << "\nset output\n";
    return static_cast<bool>(s);
  };
  std::string last;
  // pngcairo draws antialiased lines; the libgd "png" terminal is the fallback.
  for (const char* terminal : {"pngcairo", "png"}) {
    if (!write_script(terminal)) return fail("plot_metrics: cannot write the temporary file " + script.string());
    std::error_code rm;
    fs::remove(png_path, rm);
    auto [code, out] = detail::run_command(detail::shell_quote(o.gnuplot) + " " + detail::shell_quote(script.string()));
    if (code == 127) return fail("plot_metrics: gnuplot not found ('" + o.gnuplot + "'); install gnuplot-nox");
    if (code == 0 && fs::exists(png_path, rm) && fs::file_size(png_path, rm) > 0) return true;
    last = "gnuplot (" + std::string(terminal) + ") exited with status " + std::to_string(code) +
           (out.empty() ? "" : ": " + out);
  }
  return fail("plot_metrics: " + last);
}

}  // namespace strata::train
