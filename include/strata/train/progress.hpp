#pragma once
/// @file
/// A progress bar for long loops, on stderr by default:
///
/// @verbatim
///   train  420/1000 [========>           ]  42% 12.3 it/s ETA 00:47 loss=0.1234 lr=0.0003
/// @endverbatim
///
/// On a terminal it redraws one line in place (\r, at most every
/// min_redraw_seconds); otherwise (a log file, CI) it prints one plain line
/// every `every` steps and one at the end, so logs stay readable.
///
/// @code
///   strata::train::Progress bar(steps, {.desc = "train"});
///   for (...) { ...; bar.update(1, {{"loss", l}}); }
///   bar.finish();  // also done by the destructor
/// @endcode
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <iostream>
#include <optional>
#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "../core/error.hpp"

namespace strata::train {

struct ProgressOptions {
  std::string desc{};                  // printed first
  int64_t every = 100;                 // non-terminal: one line per this many steps
  int64_t initial = 0;                 // first step (a resumed run); the rate counts only steps from here
  int bar_width = 24;                  // terminal only; 0 = no bar
  double min_redraw_seconds = 0.1;     // terminal only: redraws are throttled to this
  std::ostream* out = nullptr;         // default std::cerr
  std::optional<bool> tty{};           // default: isatty(fileno(stderr)) when out is std::cerr
  std::function<double()> clock{};     // seconds; default steady_clock (tests inject one)
};

namespace detail {
inline std::string format_duration(double s) {
  if (!std::isfinite(s) || s < 0) return "--:--";
  auto t = static_cast<int64_t>(s + 0.5);
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%lld:%02lld:%02lld", static_cast<long long>(t / 3600),
                  static_cast<long long>(t / 60 % 60), static_cast<long long>(t % 60));
  else
    std::snprintf(buf, sizeof buf, "%02lld:%02lld", static_cast<long long>(t / 60), static_cast<long long>(t % 60));
  return buf;
}
inline std::string format_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}
}  // namespace detail

class Progress {
 public:
  using Metrics = std::vector<std::pair<std::string, double>>;

  explicit Progress(int64_t total, ProgressOptions options = {}) : total_(total), opt_(std::move(options)) {
    check<ValueError>(total >= 0, "Progress: total must be >= 0, got ", total);
    check<ValueError>(opt_.every > 0, "Progress: every must be positive, got ", opt_.every);
    step_ = last_printed_ = opt_.initial;
    if (opt_.out == nullptr) opt_.out = &std::cerr;
    if (!opt_.tty) opt_.tty = opt_.out == &std::cerr && ::isatty(::fileno(stderr)) != 0;
    if (!opt_.clock) {
      opt_.clock = [] {
        using namespace std::chrono;
        return duration<double>(steady_clock::now().time_since_epoch()).count();
      };
    }
    start_ = opt_.clock();
    last_draw_ = start_ - opt_.min_redraw_seconds;  // the first update draws
  }
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;
  ~Progress() {
    try {
      finish();
    } catch (...) {  // a destructor must not throw; the stream is the caller's
    }
  }

  /// Advances by n steps and records the latest metrics (keys keep their first order).
  void update(int64_t n = 1, const Metrics& metrics = {}) { set_step(step_ + n, metrics); }
  void set_step(int64_t step, const Metrics& metrics = {}) {
    if (finished_) return;
    step_ = step;
    for (const auto& [k, v] : metrics) set_metric(k, v);
    double now = opt_.clock();
    if (*opt_.tty) {
      if (now - last_draw_ >= opt_.min_redraw_seconds || step_ == total_) draw(now);
    } else if (step_ / opt_.every != last_printed_ / opt_.every) {  // crossed a multiple of `every`
      draw(now);
    }
  }
  void set_metric(const std::string& key, double value) {
    for (auto& [k, v] : metrics_)
      if (k == key) {
        v = value;
        return;
      }
    metrics_.emplace_back(key, value);
  }
  /// Final line (terminal: ends the redrawn line with a newline). Idempotent.
  void finish() {
    if (finished_) return;
    finished_ = true;
    if (*opt_.tty) {
      draw(opt_.clock());
      *opt_.out << '\n';
    } else if (last_printed_ != step_ || step_ == opt_.initial) {
      draw(opt_.clock());
    }
    opt_.out->flush();
  }

  /// The status line without control characters.
  std::string line(double now) const {
    std::string s = opt_.desc.empty() ? "" : opt_.desc + " ";
    s += std::to_string(step_) + "/" + std::to_string(total_);
    const double frac = total_ > 0 ? std::min(1.0, static_cast<double>(step_) / static_cast<double>(total_)) : 1.0;
    if (*opt_.tty && opt_.bar_width > 0) {
      const auto filled = static_cast<int>(frac * opt_.bar_width);
      s += " [";
      for (int i = 0; i < opt_.bar_width; ++i) s += i < filled ? '=' : (i == filled ? '>' : ' ');
      s += "]";
    }
    char pct[16];
    std::snprintf(pct, sizeof pct, " %3d%%", static_cast<int>(frac * 100.0));
    s += pct;
    const double elapsed = now - start_;
    const double rate = elapsed > 0 ? static_cast<double>(step_ - opt_.initial) / elapsed : 0.0;
    char r[32];
    std::snprintf(r, sizeof r, rate >= 100 ? " %.0f it/s" : " %.3g it/s", rate);
    s += r;
    const double eta = rate > 0 ? static_cast<double>(total_ - step_) / rate : NAN;
    s += " ETA " + detail::format_duration(step_ >= total_ ? 0.0 : eta);
    for (const auto& [k, v] : metrics_) s += " " + k + "=" + detail::format_number(v);
    return s;
  }

  int64_t step() const { return step_; }
  int64_t total() const { return total_; }

 private:
  void draw(double now) {
    std::string s = line(now);
    if (*opt_.tty) {
      // \r returns to the line start; ESC[K clears what a longer previous line left.
      *opt_.out << '\r' << s << "\x1b[K";
      opt_.out->flush();
    } else {
      *opt_.out << s << '\n';
      opt_.out->flush();
    }
    last_draw_ = now;
    last_printed_ = step_;
  }

  int64_t total_;
  ProgressOptions opt_;
  int64_t step_ = 0;
  int64_t last_printed_ = 0;
  double start_ = 0, last_draw_ = 0;
  bool finished_ = false;
  Metrics metrics_;
};

}  // namespace strata::train
