#pragma once
/// @file
/// Scoped profiler: per-op (and per-module) forward and backward wall time and
/// call counts, plus the allocator's peak. Off by default; when off, a scope
/// costs one relaxed atomic load. Times are inclusive: a composite op's time
/// contains the ops it calls, which are listed too.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <mutex>
#include <ostream>
#include <string>
#include <vector>

#include "allocator.hpp"

namespace strata::profiler {

/// Which pass a time was spent in.
enum class Phase { forward, backward };

/// The totals of one op (or module) in one phase.
struct Entry {
  /// The op or module.
  std::string name;
  /// The pass.
  Phase phase;
  /// The number of timed calls.
  int64_t calls = 0;
  /// Their total wall time, in milliseconds.
  double total_ms = 0;
};

/// The process-wide table of totals that every Scope adds to.
class Registry {
 public:
  /// The one registry, never destroyed.
  static Registry& instance() {
    static Registry* r = new Registry;
    return *r;
  }
  /// Whether the profiler is on.
  bool enabled() const { return enabled_.load(std::memory_order_relaxed); }
  /// Turns the profiler on or off.
  void set_enabled(bool on) { enabled_.store(on); }
  /// Adds one call of `ms` milliseconds to the totals of `name` in `phase`.
  void add(const std::string& name, Phase phase, double ms) {
    std::lock_guard<std::mutex> lock(mu_);
    auto& e = entries_[{name, phase}];
    e.name = name;
    e.phase = phase;
    ++e.calls;
    e.total_ms += ms;
  }
  /// Empties the totals and restarts the allocator's peak.
  void reset() {
    std::lock_guard<std::mutex> lock(mu_);
    entries_.clear();
    reset_peak_memory();
  }
  /// The totals, sorted by total time, largest first.
  std::vector<Entry> entries() const {
    std::lock_guard<std::mutex> lock(mu_);
    std::vector<Entry> out;
    for (auto& [k, e] : entries_) out.push_back(e);
    std::sort(out.begin(), out.end(), [](const Entry& a, const Entry& b) { return a.total_ms > b.total_ms; });
    return out;
  }

 private:
  std::atomic<bool> enabled_{false};
  mutable std::mutex mu_;
  std::map<std::pair<std::string, Phase>, Entry> entries_;
};

/// Whether the profiler is on.
inline bool enabled() { return Registry::instance().enabled(); }
/// The totals, sorted by total time, largest first.
inline std::vector<Entry> entries() { return Registry::instance().entries(); }
/// Empties the totals and restarts the allocator's peak.
inline void reset() { Registry::instance().reset(); }

/// Times the enclosing block under `name` when the profiler is on.
class Scope {
 public:
  /// Starts timing under `name` in `phase` if the profiler is on.
  explicit Scope(const char* name, Phase phase = Phase::forward) {
    if (!enabled()) return;
    active_ = true;
    name_ = name;
    phase_ = phase;
    start_ = std::chrono::steady_clock::now();
  }
  /// The same for a name built at run time, kept only when the profiler is on.
  Scope(std::string name, Phase phase) : Scope("", phase) {
    if (active_) name_ = std::move(name);
  }
  /// Adds the time since construction to the totals, if the profiler was on then.
  ~Scope() {
    if (!active_) return;
    double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start_).count();
    Registry::instance().add(name_, phase_, ms);
  }
  Scope(const Scope&) = delete;
  Scope& operator=(const Scope&) = delete;

 private:
  bool active_ = false;
  std::string name_;
  Phase phase_ = Phase::forward;
  std::chrono::steady_clock::time_point start_;
};

/// Turns the profiler on for its lifetime and starts from empty counters.
class Session {
 public:
  /// Empties the totals and turns the profiler on.
  Session() {
    reset();
    Registry::instance().set_enabled(true);
  }
  /// Turns the profiler off; the totals stay readable.
  ~Session() { Registry::instance().set_enabled(false); }
  Session(const Session&) = delete;
  Session& operator=(const Session&) = delete;
};

/// Prints the totals as a table (op, phase, calls, total and per-call ms), then the allocator's MiB.
inline void print(std::ostream& os) {
  char line[160];
  std::snprintf(line, sizeof line, "%-32s %-9s %10s %12s %12s\n", "op", "phase", "calls", "total ms", "ms/call");
  os << line;
  for (const auto& e : entries()) {
    std::snprintf(line, sizeof line, "%-32s %-9s %10lld %12.3f %12.5f\n", e.name.c_str(),
                  e.phase == Phase::forward ? "forward" : "backward", static_cast<long long>(e.calls), e.total_ms,
                  e.total_ms / static_cast<double>(e.calls));
    os << line;
  }
  auto st = memory_stats();
  std::snprintf(line, sizeof line, "allocator: peak %.3f MiB, current %.3f MiB, cached %.3f MiB\n",
                static_cast<double>(st.peak_bytes) / 1048576.0, static_cast<double>(st.current_bytes) / 1048576.0,
                static_cast<double>(st.cached_bytes) / 1048576.0);
  os << line;
}

}  // namespace strata::profiler
