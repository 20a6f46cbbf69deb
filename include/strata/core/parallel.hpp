#pragma once
/// @file
/// Threads. One setting drives every pool the library touches (OpenMP, Eigen,
/// OpenBLAS when linked). Work is cut into chunks whose boundaries depend on
/// the problem size only, never on the thread count, so results are bitwise
/// the same for any number of threads.
#include <omp.h>

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <fstream>
#include <set>
#include <string>
#include <thread>
#include <utility>

#include "error.hpp"

/// OpenBLAS's thread setter, declared weak: null unless OpenBLAS is linked.
extern "C" void openblas_set_num_threads(int) __attribute__((weak));

namespace strata {

namespace detail {
// Physical cores from /proc/cpuinfo (hyper-threads share a core id).
inline int physical_cores() {
  std::ifstream in("/proc/cpuinfo");
  std::set<std::pair<int, int>> cores;
  std::string line;
  int phys = 0;
  while (std::getline(in, line)) {
    auto value = [&] { return std::atoi(line.substr(line.find(':') + 1).c_str()); };
    if (line.rfind("physical id", 0) == 0) phys = value();
    else if (line.rfind("core id", 0) == 0) cores.insert({phys, value()});
  }
  int n = static_cast<int>(cores.size());
  if (n == 0) n = static_cast<int>(std::thread::hardware_concurrency());
  return std::max(1, n);
}
struct ThreadState {
  int n;
  ThreadState() : n(physical_cores()) { apply(); }
  void apply() const {
    omp_set_num_threads(n);
    // Eigen's own GEMM threading changes its k-blocking with the thread count,
    // which changes rounding; Strata splits GEMM over M/N blocks itself and
    // runs Eigen single-threaded inside each block.
    Eigen::setNbThreads(1);
    if (openblas_set_num_threads) openblas_set_num_threads(n);
  }
};
inline ThreadState& thread_state() {
  static ThreadState s;
  return s;
}
}  // namespace detail

/// Sets the number of threads of OpenMP and OpenBLAS (Eigen stays single-threaded); raises below 1.
inline void set_num_threads(int n) {
  check<ValueError>(n >= 1, "set_num_threads: expected at least 1 thread, got ", n);
  auto& s = detail::thread_state();
  s.n = n;
  s.apply();
}
/// The number of threads parallel work runs on (by default the physical cores).
inline int get_num_threads() { return detail::thread_state().n; }

/// Below this many elements an op runs on the calling thread.
inline constexpr int64_t kParallelThreshold = 32768;

/// Runs fn(lo, hi) over [0, n) in chunks of `grain` (the last may be shorter).
/// fn must not throw: validate before calling.
template <class Fn>
void parallel_for(int64_t n, int64_t grain, Fn&& fn) {
  if (n <= 0) return;
  grain = std::max<int64_t>(grain, 1);
  int64_t chunks = (n + grain - 1) / grain;
  if (chunks == 1 || get_num_threads() == 1 || omp_in_parallel()) {
    for (int64_t c = 0; c < chunks; ++c) fn(c * grain, std::min(n, (c + 1) * grain));
    return;
  }
#pragma omp parallel for schedule(static) num_threads(get_num_threads())
  for (int64_t c = 0; c < chunks; ++c) fn(c * grain, std::min(n, (c + 1) * grain));
}

/// Grain for elementwise work: serial below the threshold.
inline int64_t elementwise_grain(int64_t n) {
  if (n < kParallelThreshold) return std::max<int64_t>(n, 1);
  return std::max<int64_t>(kParallelThreshold / 2, n / (4 * get_num_threads()));
}

}  // namespace strata
