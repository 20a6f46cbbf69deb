#pragma once
/// @file
/// Schedules: values as functions of the step (0-based: value(s) is used by
/// the optimizer step that follows s earlier steps), and the stateful wrappers
/// that advance them:
/// @verbatim
///   LRScheduler     sets each group's lr to base_lr * schedule(step), as torch's LambdaLR
///   ScheduledValue  a scalar that follows a schedule (a loss weight, a temperature)
/// @endverbatim
/// The learning-rate schedules return factors of the base lr.
///
/// @code
///   optim::LRScheduler sched(opt, optim::CosineWarmup(500, 10000, 0.1));
///   optim::ScheduledValue w_geo(optim::PiecewiseLinear::ramp(2000, 4000));  // GeoLAM: 0, then ramp to 1
///   for (...) { loss = l_pix + w_geo.value() * l_geo; ...; opt.step(); sched.step(); w_geo.step(); }
/// @endcode
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "optimizer.hpp"

namespace strata::optim {

using Schedule = std::function<double(int64_t step)>;

namespace schedule_detail {
inline void check_step(int64_t s, const char* name) {
  check<ValueError>(s >= 0, name, ": the step must be non-negative, got ", s);
}
}  // namespace schedule_detail

class Constant {
 public:
  explicit Constant(double value = 1.0) : value_(value) {}
  double operator()(int64_t s) const {
    schedule_detail::check_step(s, "Constant");
    return value_;
  }

 private:
  double value_;
};

/// start_factor at step 0, rising linearly to 1 at step warmup_steps, then 1
/// (torch's LinearLR with end_factor 1).
class LinearWarmup {
 public:
  explicit LinearWarmup(int64_t warmup_steps, double start_factor = 0.0)
      : warmup_(warmup_steps), start_(start_factor) {
    check<ValueError>(warmup_steps >= 0, "LinearWarmup: warmup_steps must be non-negative, got ", warmup_steps);
  }
  double operator()(int64_t s) const {
    schedule_detail::check_step(s, "LinearWarmup");
    if (s >= warmup_) return 1.0;
    return start_ + (1.0 - start_) * static_cast<double>(s) / static_cast<double>(warmup_);
  }

 private:
  int64_t warmup_;
  double start_;
};

/// Linear warmup to 1 over warmup_steps, then a half cosine from 1 down to
/// min_factor at total_steps, then min_factor.
class CosineWarmup {
 public:
  CosineWarmup(int64_t warmup_steps, int64_t total_steps, double min_factor = 0.0, double start_factor = 0.0)
      : warmup_(warmup_steps, start_factor), w_(warmup_steps), total_(total_steps), min_(min_factor) {
    check<ValueError>(total_steps > warmup_steps, "CosineWarmup: total_steps (", total_steps,
                      ") must exceed warmup_steps (", warmup_steps, ")");
  }
  double operator()(int64_t s) const {
    schedule_detail::check_step(s, "CosineWarmup");
    if (s < w_) return warmup_(s);
    if (s >= total_) return min_;
    double progress = static_cast<double>(s - w_) / static_cast<double>(total_ - w_);
    return min_ + (1.0 - min_) * 0.5 * (1.0 + std::cos(std::numbers::pi * progress));
  }

 private:
  LinearWarmup warmup_;
  int64_t w_, total_;
  double min_;
};

/// gamma^floor(step / step_size), as torch's StepLR.
class StepDecay {
 public:
  StepDecay(int64_t step_size, double gamma) : size_(step_size), gamma_(gamma) {
    check<ValueError>(step_size > 0, "StepDecay: step_size must be positive, got ", step_size);
  }
  double operator()(int64_t s) const {
    schedule_detail::check_step(s, "StepDecay");
    return std::pow(gamma_, static_cast<double>(s / size_));
  }

 private:
  int64_t size_;
  double gamma_;
};

/// Linear between points (step, value), constant before the first and after
/// the last. Steps must not decrease; two points at one step make a jump (the
/// later value holds from that step on).
class PiecewiseLinear {
 public:
  explicit PiecewiseLinear(std::vector<std::pair<int64_t, double>> points) : pts_(std::move(points)) {
    check<ValueError>(!pts_.empty(), "PiecewiseLinear: no points given");
    for (std::size_t i = 1; i < pts_.size(); ++i)
      check<ValueError>(pts_[i].first >= pts_[i - 1].first, "PiecewiseLinear: steps must not decrease, got ",
                        pts_[i - 1].first, " then ", pts_[i].first);
  }
  /// `from` up to step `start`, linearly to `to` at step `end`, then `to`
  /// (GeoLAM's loss-weight ramp: from 0, held for `start` steps, to 1).
  static PiecewiseLinear ramp(int64_t start, int64_t end, double from = 0.0, double to = 1.0) {
    check<ValueError>(start >= 0 && end >= start, "PiecewiseLinear::ramp: expected 0 <= start <= end, got ",
                      start, " and ", end);
    return PiecewiseLinear({{start, from}, {end, to}});
  }
  double operator()(int64_t s) const {
    schedule_detail::check_step(s, "PiecewiseLinear");
    std::size_t k = 0;
    while (k < pts_.size() && pts_[k].first <= s) ++k;  // first point after s
    if (k == 0) return pts_.front().second;
    if (k == pts_.size()) return pts_.back().second;
    auto [s0, v0] = pts_[k - 1];
    auto [s1, v1] = pts_[k];
    return v0 + (v1 - v0) * static_cast<double>(s - s0) / static_cast<double>(s1 - s0);
  }
  const std::vector<std::pair<int64_t, double>>& points() const { return pts_; }

 private:
  std::vector<std::pair<int64_t, double>> pts_;
};

/// What a checkpoint needs to resume a schedule.
struct ScheduleState {
  int64_t step = 0;
  std::vector<double> base_lrs;  // LRScheduler only
};

template <class T>
class LRScheduler {
 public:
  /// Takes each group's current lr as its base lr and applies step 0. The
  /// optimizer must outlive the scheduler.
  LRScheduler(Optimizer<T>& opt, Schedule factor) : opt_(&opt), factor_(std::move(factor)) {
    check<ValueError>(static_cast<bool>(factor_), "LRScheduler: empty schedule");
    for (const auto& g : opt_->param_groups()) base_.push_back(g.lr);
    apply();
  }
  void step() {
    ++step_;
    apply();
  }
  int64_t step_count() const { return step_; }
  double factor() const { return factor_(step_); }
  const std::vector<double>& base_lrs() const { return base_; }
  std::vector<double> last_lr() const {
    std::vector<double> out;
    for (const auto& g : opt_->param_groups()) out.push_back(g.lr);
    return out;
  }

  ScheduleState state_dict() const { return {step_, base_}; }
  void load_state_dict(const ScheduleState& st) {
    check<ValueError>(st.step >= 0, "LRScheduler.load_state_dict: negative step ", st.step);
    check<ValueError>(st.base_lrs.size() == opt_->param_groups().size(), "LRScheduler.load_state_dict: ",
                      st.base_lrs.size(), " base lrs for ", opt_->param_groups().size(), " parameter groups");
    step_ = st.step;
    base_ = st.base_lrs;
    apply();
  }

 private:
  void apply() {
    auto& groups = opt_->param_groups();
    check<ValueError>(groups.size() == base_.size(), "LRScheduler: the optimizer has ", groups.size(),
                      " parameter groups, the scheduler was made for ", base_.size());
    double f = factor_(step_);
    for (std::size_t i = 0; i < groups.size(); ++i) groups[i].lr = base_[i] * f;
  }

  Optimizer<T>* opt_;
  Schedule factor_;
  std::vector<double> base_;
  int64_t step_ = 0;
};

class ScheduledValue {
 public:
  explicit ScheduledValue(Schedule s) : s_(std::move(s)) {
    check<ValueError>(static_cast<bool>(s_), "ScheduledValue: empty schedule");
  }
  double value() const { return s_(step_); }
  void step() { ++step_; }
  int64_t step_count() const { return step_; }
  ScheduleState state_dict() const { return {step_, {}}; }
  void load_state_dict(const ScheduleState& st) {
    check<ValueError>(st.step >= 0, "ScheduledValue.load_state_dict: negative step ", st.step);
    step_ = st.step;
  }

 private:
  Schedule s_;
  int64_t step_ = 0;
};

}  // namespace strata::optim
