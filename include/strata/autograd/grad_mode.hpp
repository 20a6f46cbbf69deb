#pragma once
/// @file
/// Grad mode (is the graph being recorded?) and anomaly mode (does every op
/// check its results for NaN/Inf?). Grad mode is per thread, as in PyTorch.
#include <atomic>

namespace strata {

namespace detail {
inline bool& grad_enabled_flag() {
  thread_local bool on = true;
  return on;
}
inline std::atomic<bool>& anomaly_flag() {
  static std::atomic<bool> on{false};
  return on;
}
}  // namespace detail

inline bool is_grad_enabled() { return detail::grad_enabled_flag(); }
inline void set_grad_enabled(bool on) { detail::grad_enabled_flag() = on; }

/// Scoped: no graph is recorded while it lives (evaluation, optimizer updates).
class NoGradGuard {
 public:
  NoGradGuard() : prev_(is_grad_enabled()) { set_grad_enabled(false); }
  ~NoGradGuard() { set_grad_enabled(prev_); }
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool prev_;
};

class GradModeGuard {
 public:
  explicit GradModeGuard(bool on) : prev_(is_grad_enabled()) { set_grad_enabled(on); }
  ~GradModeGuard() { set_grad_enabled(prev_); }
  GradModeGuard(const GradModeGuard&) = delete;
  GradModeGuard& operator=(const GradModeGuard&) = delete;

 private:
  bool prev_;
};

inline bool is_anomaly_enabled() { return detail::anomaly_flag().load(std::memory_order_relaxed); }
inline void set_detect_anomaly(bool on) { detail::anomaly_flag().store(on); }

/// Scoped anomaly detection: the first op whose forward or backward yields a
/// NaN or Inf throws an error naming it.
class DetectAnomalyGuard {
 public:
  DetectAnomalyGuard() : prev_(is_anomaly_enabled()) { set_detect_anomaly(true); }
  ~DetectAnomalyGuard() { set_detect_anomaly(prev_); }
  DetectAnomalyGuard(const DetectAnomalyGuard&) = delete;
  DetectAnomalyGuard& operator=(const DetectAnomalyGuard&) = delete;

 private:
  bool prev_;
};

}  // namespace strata
