#pragma once
// Shared by the benchmarks: the machine's measured limits (FMA peak and a
// STREAM-like triad bandwidth), so every result can be read as a fraction of
// what this machine can do rather than as a bare number, and a main() that
// records those limits in the JSON context.
//
// Both limits are measured, not taken from a data sheet: the machine is a
// shared VM whose clock and neighbours we do not control.
#include <benchmark/benchmark.h>
#include <omp.h>

#if defined(__AVX512F__) || (defined(__FMA__) && defined(__AVX2__))
#include <immintrin.h>
#endif

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <string>

#include <sys/resource.h>

#include <strata/core/allocator.hpp>

namespace strata_bench {

// Concatenation by appending: GCC 12 at -O3 gives a false -Wrestrict for
// `"literal" + std::string&&` (GCC bug 105329).
template <class... Parts>
std::string cat(const Parts&... parts) {
  std::string s;
  (s += ... += parts);
  return s;
}

inline double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

namespace detail {

// Independent accumulators: more than FMA latency x FMA ports (5 x 2 on Zen,
// 4 x 2 on Intel), so the loop is throughput-bound, not latency-bound.
inline constexpr int kAccumulators = 12;
// The widest FMA the kernels of this build may use (they compile for the same
// -march): the peak must be of that width, or an AVX-512 kernel would be
// measured against half of what the machine does.
#if defined(__AVX512F__)
inline constexpr int kLanes = 16;  // floats per 512-bit register
inline constexpr const char* kFmaIsa = "avx512";
#elif defined(__FMA__) && defined(__AVX2__)
inline constexpr int kLanes = 8;  // floats per 256-bit register
inline constexpr const char* kFmaIsa = "avx2";
#else
inline constexpr int kLanes = 8;
inline constexpr const char* kFmaIsa = "portable";
#endif

// `iters` rounds of kAccumulators x kLanes fused multiply-adds (2 flops each);
// returns a value derived from every accumulator so none is optimized away.
inline float fma_kernel(int64_t iters, float mul, float add) {
#if defined(__AVX512F__)
  // As the AVX2 loop below, one 512-bit register per accumulator.
  __m512 a0 = _mm512_set1_ps(0), a1 = _mm512_set1_ps(1), a2 = _mm512_set1_ps(2), a3 = _mm512_set1_ps(3);
  __m512 a4 = _mm512_set1_ps(4), a5 = _mm512_set1_ps(5), a6 = _mm512_set1_ps(6), a7 = _mm512_set1_ps(7);
  __m512 a8 = _mm512_set1_ps(8), a9 = _mm512_set1_ps(9), a10 = _mm512_set1_ps(10), a11 = _mm512_set1_ps(11);
  static_assert(kAccumulators == 12, "fma_kernel: one named register per accumulator");
  const __m512 b = _mm512_set1_ps(mul);
  const __m512 c = _mm512_set1_ps(add);
  for (int64_t i = 0; i < iters; ++i) {
    a0 = _mm512_fmadd_ps(a0, b, c);
    a1 = _mm512_fmadd_ps(a1, b, c);
    a2 = _mm512_fmadd_ps(a2, b, c);
    a3 = _mm512_fmadd_ps(a3, b, c);
    a4 = _mm512_fmadd_ps(a4, b, c);
    a5 = _mm512_fmadd_ps(a5, b, c);
    a6 = _mm512_fmadd_ps(a6, b, c);
    a7 = _mm512_fmadd_ps(a7, b, c);
    a8 = _mm512_fmadd_ps(a8, b, c);
    a9 = _mm512_fmadd_ps(a9, b, c);
    a10 = _mm512_fmadd_ps(a10, b, c);
    a11 = _mm512_fmadd_ps(a11, b, c);
  }
  __m512 s = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(a0, a1), _mm512_add_ps(a2, a3)),
                           _mm512_add_ps(_mm512_add_ps(a4, a5), _mm512_add_ps(a6, a7)));
  s = _mm512_add_ps(s, _mm512_add_ps(_mm512_add_ps(a8, a9), _mm512_add_ps(a10, a11)));
  // A store and a scalar sum, not _mm512_reduce_add_ps: GCC 12's header
  // version of that trips -Wuninitialized (_mm256_undefined_pd).
  alignas(64) float out[kLanes];
  _mm512_store_ps(out, s);
  float r = 0;
  for (float v : out) r += v;
  return r;
#elif defined(__FMA__) && defined(__AVX2__)
  // Named registers, not an array: at -O2 GCC keeps an array of __m256 in
  // memory, and the store-to-load latency would hide the FMA throughput.
  __m256 a0 = _mm256_set1_ps(0), a1 = _mm256_set1_ps(1), a2 = _mm256_set1_ps(2), a3 = _mm256_set1_ps(3);
  __m256 a4 = _mm256_set1_ps(4), a5 = _mm256_set1_ps(5), a6 = _mm256_set1_ps(6), a7 = _mm256_set1_ps(7);
  __m256 a8 = _mm256_set1_ps(8), a9 = _mm256_set1_ps(9), a10 = _mm256_set1_ps(10), a11 = _mm256_set1_ps(11);
  static_assert(kAccumulators == 12, "fma_kernel: one named register per accumulator");
  const __m256 b = _mm256_set1_ps(mul);
  const __m256 c = _mm256_set1_ps(add);
  for (int64_t i = 0; i < iters; ++i) {
    a0 = _mm256_fmadd_ps(a0, b, c);
    a1 = _mm256_fmadd_ps(a1, b, c);
    a2 = _mm256_fmadd_ps(a2, b, c);
    a3 = _mm256_fmadd_ps(a3, b, c);
    a4 = _mm256_fmadd_ps(a4, b, c);
    a5 = _mm256_fmadd_ps(a5, b, c);
    a6 = _mm256_fmadd_ps(a6, b, c);
    a7 = _mm256_fmadd_ps(a7, b, c);
    a8 = _mm256_fmadd_ps(a8, b, c);
    a9 = _mm256_fmadd_ps(a9, b, c);
    a10 = _mm256_fmadd_ps(a10, b, c);
    a11 = _mm256_fmadd_ps(a11, b, c);
  }
  __m256 s = _mm256_add_ps(_mm256_add_ps(_mm256_add_ps(a0, a1), _mm256_add_ps(a2, a3)),
                           _mm256_add_ps(_mm256_add_ps(a4, a5), _mm256_add_ps(a6, a7)));
  s = _mm256_add_ps(s, _mm256_add_ps(_mm256_add_ps(a8, a9), _mm256_add_ps(a10, a11)));
  alignas(32) float out[kLanes];
  _mm256_store_ps(out, s);
  float r = 0;
  for (float v : out) r += v;
  return r;
#else
  // Portable fallback: the compiler vectorizes this as far as the target allows.
  float acc[kAccumulators * kLanes];
  for (int j = 0; j < kAccumulators * kLanes; ++j) acc[j] = static_cast<float>(j);
  for (int64_t i = 0; i < iters; ++i) {
#pragma GCC unroll 96
    for (int j = 0; j < kAccumulators * kLanes; ++j) acc[j] = acc[j] * mul + add;
  }
  float r = 0;
  for (float v : acc) r += v;
  return r;
#endif
}

inline constexpr double kFlopsPerIter = 2.0 * kAccumulators * kLanes;

#if defined(__AVX512BF16__)
inline constexpr bool kHaveDpbf16 = true;
// As fma_kernel with `vdpbf16ps`: each instruction adds two bf16 products
// into each fp32 lane (4 flops per lane). The accumulators grow by
// 2·mul·add per round, far from overflow in any run here.
inline float dpbf16_kernel(int64_t iters, float mul, float add) {
  const __m512bh b = _mm512_cvtne2ps_pbh(_mm512_set1_ps(mul), _mm512_set1_ps(mul));
  const __m512bh c = _mm512_cvtne2ps_pbh(_mm512_set1_ps(add), _mm512_set1_ps(add));
  __m512 a0 = _mm512_set1_ps(0), a1 = _mm512_set1_ps(1), a2 = _mm512_set1_ps(2), a3 = _mm512_set1_ps(3);
  __m512 a4 = _mm512_set1_ps(4), a5 = _mm512_set1_ps(5), a6 = _mm512_set1_ps(6), a7 = _mm512_set1_ps(7);
  __m512 a8 = _mm512_set1_ps(8), a9 = _mm512_set1_ps(9), a10 = _mm512_set1_ps(10), a11 = _mm512_set1_ps(11);
  static_assert(kAccumulators == 12, "dpbf16_kernel: one named register per accumulator");
  for (int64_t i = 0; i < iters; ++i) {
    a0 = _mm512_dpbf16_ps(a0, b, c);
    a1 = _mm512_dpbf16_ps(a1, b, c);
    a2 = _mm512_dpbf16_ps(a2, b, c);
    a3 = _mm512_dpbf16_ps(a3, b, c);
    a4 = _mm512_dpbf16_ps(a4, b, c);
    a5 = _mm512_dpbf16_ps(a5, b, c);
    a6 = _mm512_dpbf16_ps(a6, b, c);
    a7 = _mm512_dpbf16_ps(a7, b, c);
    a8 = _mm512_dpbf16_ps(a8, b, c);
    a9 = _mm512_dpbf16_ps(a9, b, c);
    a10 = _mm512_dpbf16_ps(a10, b, c);
    a11 = _mm512_dpbf16_ps(a11, b, c);
  }
  __m512 s = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(a0, a1), _mm512_add_ps(a2, a3)),
                           _mm512_add_ps(_mm512_add_ps(a4, a5), _mm512_add_ps(a6, a7)));
  s = _mm512_add_ps(s, _mm512_add_ps(_mm512_add_ps(a8, a9), _mm512_add_ps(a10, a11)));
  alignas(64) float out[16];
  _mm512_store_ps(out, s);
  float r = 0;
  for (float v : out) r += v;
  return r;
}
inline constexpr double kDpbf16FlopsPerIter = 4.0 * kAccumulators * 16;
#else
inline constexpr bool kHaveDpbf16 = false;
#endif

// GFLOP/s of `threads` threads each running `iters` rounds of `kernel` at once.
template <class Kernel>
inline double rate_run(Kernel kernel, double flops_per_iter, int threads, int64_t iters) {
  // mul < 1 keeps the accumulators bounded (they converge to add/(1-mul)), away from Inf and denormals.
  volatile float mul = 0.999999f, add = 1e-3f;
  float m = mul, a = add;
  volatile float sink = 0;
  double t0 = now_seconds();
#pragma omp parallel num_threads(threads)
  {
    float r = kernel(iters, m, a);
#pragma omp critical
    sink = sink + r;
  }
  double dt = now_seconds() - t0;
  return flops_per_iter * static_cast<double>(iters) * threads / dt / 1e9;
}

inline double fma_run(int threads, int64_t iters) { return rate_run(fma_kernel, kFlopsPerIter, threads, iters); }

// Peak GFLOP/s of `threads` threads running `kernel`. All threads run it at
// once for ~0.5 s, cut into ~1 ms runs that each thread times on its own;
// each thread's best run counts and the peak is their sum. Timing per
// thread, not across a barrier, matters on a shared machine: a run that was
// not preempted is easy to find for one thread, but for two threads at once
// it may not come for seconds. A peak is a best case by definition.
template <class Kernel>
inline double peak_gflops(Kernel kernel, double flops_per_iter, int threads) {
  rate_run(kernel, flops_per_iter, threads, int64_t{1} << 20);  // warm-up: wake the cores, spin up the OpenMP pool
  // Calibrate: iterations for ~1 ms on one thread (shorter than a scheduler
  // time slice, so some runs fall between preemptions even on a busy machine).
  int64_t iters = 1 << 10;
  for (;;) {
    double t0 = now_seconds();
    rate_run(kernel, flops_per_iter, 1, iters);
    double dt = now_seconds() - t0;
    if (dt > 5e-4) {
      iters = std::max<int64_t>(1, static_cast<int64_t>(static_cast<double>(iters) * 1e-3 / dt));
      break;
    }
    iters *= 2;
  }
  volatile float vmul = 0.999999f, vadd = 1e-3f;
  const float mul = vmul, add = vadd;
  double total = 0;
  volatile float sink = 0;
  const double stop = now_seconds() + 0.5;
#pragma omp parallel num_threads(threads)
  {
    double best = 0;
    float r = 0;
    do {
      double t0 = now_seconds();
      r += kernel(iters, mul, add);
      double dt = now_seconds() - t0;
      best = std::max(best, flops_per_iter * static_cast<double>(iters) / dt / 1e9);
    } while (now_seconds() < stop);
#pragma omp critical
    {
      total += best;
      sink = sink + r;
    }
  }
  return total;
}

}  // namespace detail

// Measured FMA peak of `threads` threads (GFLOP/s, fp32), as
// detail::peak_gflops measures it. Cached per thread count.
inline double fma_peak_gflops(int threads) {
  static std::map<int, double> cache;
  auto it = cache.find(threads);
  if (it == cache.end()) it = cache.emplace(threads, detail::peak_gflops(detail::fma_kernel, detail::kFlopsPerIter, threads)).first;
  return it->second;
}

// Measured `vdpbf16ps` peak of `threads` threads (GFLOP/s, a bf16 product
// and its fp32 add counted as 2 flops); 0 where the build has no AVX512-BF16.
// Cached per thread count.
inline double dpbf16_peak_gflops(int threads) {
#if defined(__AVX512BF16__)
  static std::map<int, double> cache;
  auto it = cache.find(threads);
  if (it == cache.end())
    it = cache.emplace(threads, detail::peak_gflops(detail::dpbf16_kernel, detail::kDpbf16FlopsPerIter, threads)).first;
  return it->second;
#else
  (void)threads;
  return 0;
#endif
}

namespace detail {

// Triad working set: three float arrays of 16 Mi elements (64 MiB each), 8x
// an 8 MiB LLC, so nothing survives in cache between passes.
inline constexpr int64_t kTriadElems = int64_t{16} << 20;

struct FreeDeleter {
  void operator()(float* p) const { std::free(p); }
};
using Buffer = std::unique_ptr<float[], FreeDeleter>;
inline Buffer alloc_floats(int64_t n) {
  void* p = nullptr;
  if (posix_memalign(&p, 64, static_cast<std::size_t>(n) * sizeof(float)) != 0) std::abort();
  return Buffer(static_cast<float*>(p));
}

}  // namespace detail

// STREAM-like triad a[i] = b[i] + s*c[i] on `threads` threads (GB/s,
// 1 GB = 1e9 B), counting 3 x 4 bytes per element as STREAM does: the
// write-allocate read of `a` is not counted (strata's own ops pay it too, with
// ordinary stores, so the ratio compares like with like). Best pass of >= 1 s;
// the arrays are first touched by the same static schedule that runs the
// triad, so pages sit where they are used. Cached per thread count.
inline double triad_gbps(int threads) {
  static std::map<int, double> cache;
  auto it = cache.find(threads);
  if (it != cache.end()) return it->second;
  const int64_t n = detail::kTriadElems;
  auto a = detail::alloc_floats(n), b = detail::alloc_floats(n), c = detail::alloc_floats(n);
  float* pa = a.get();
  float* pb = b.get();
  float* pc = c.get();
#pragma omp parallel for schedule(static) num_threads(threads)
  for (int64_t i = 0; i < n; ++i) {
    pa[i] = 0.0f;
    pb[i] = 1.0f;
    pc[i] = 2.0f;
  }
  volatile float vs = 3.0f;
  const float s = vs;
  double best = 0;
  // At least 20 passes and 1 s: on a shared machine the best pass needs a
  // quiet moment of the memory system, not only of our cores.
  double start = now_seconds();
  for (int r = 0; r < 20 || now_seconds() < start + 1.0; ++r) {
    double t0 = now_seconds();
    // simd: vectorized even at -O2, where GCC would not add the alias checks.
#pragma omp parallel for simd schedule(static) num_threads(threads)
    for (int64_t i = 0; i < n; ++i) pa[i] = pb[i] + s * pc[i];
    double dt = now_seconds() - t0;
    benchmark::DoNotOptimize(pa);
    benchmark::ClobberMemory();
    best = std::max(best, 3.0 * sizeof(float) * static_cast<double>(n) / dt / 1e9);
  }
  cache[threads] = best;
  return best;
}

// Which limits a benchmark binary measures up front (and writes to the JSON
// "context" as fma_peak_gflops_<n>t / triad_gbps_<n>t).
struct Limits {
  bool fma = false;
  bool triad = false;
  bool dpbf16 = false;  // the vdpbf16ps peak too, where the build has AVX512-BF16
};

inline void measure_limits(Limits which) {
  if (which.fma) {
    benchmark::AddCustomContext("fma_peak_isa", detail::kFmaIsa);
    std::fprintf(stderr, "strata_bench: FMA peak measured with %s registers\n", detail::kFmaIsa);
  }
  for (int t : {1, 2}) {
    if (which.fma) {
      double p = fma_peak_gflops(t);
      benchmark::AddCustomContext(cat("fma_peak_gflops_", std::to_string(t), "t"), std::to_string(p));
      std::fprintf(stderr, "strata_bench: measured FMA peak, %d thread(s): %.1f GFLOP/s\n", t, p);
    }
    if (which.dpbf16 && detail::kHaveDpbf16) {
      double p = dpbf16_peak_gflops(t);
      benchmark::AddCustomContext(cat("dpbf16_peak_gflops_", std::to_string(t), "t"), std::to_string(p));
      std::fprintf(stderr, "strata_bench: measured vdpbf16ps peak, %d thread(s): %.1f GFLOP/s\n", t, p);
    }
    if (which.triad) {
      double g = triad_gbps(t);
      benchmark::AddCustomContext(cat("triad_gbps_", std::to_string(t), "t"), std::to_string(g));
      std::fprintf(stderr, "strata_bench: measured triad bandwidth, %d thread(s): %.1f GB/s\n", t, g);
    }
  }
}

// Benchmarks that re-measure the limits each repetition, so the report shows
// their spread beside the results they normalize.
inline void register_limit_benchmarks(Limits which) {
  for (int t : {1, 2}) {
    if (which.fma)
      benchmark::RegisterBenchmark(cat("Machine/FmaPeak/threads:", std::to_string(t)).c_str(),
                                   [t](benchmark::State& st) {
                                     // The mean over the loop, preemptions included (unlike
                                     // fma_peak_gflops, the best case): how far the machine's
                                     // load pulls a result below the peak.
                                     const int64_t iters = int64_t{1} << 20;
                                     double secs = 0;
                                     for (auto _ : st) {
                                       double t0 = now_seconds();
                                       detail::fma_run(t, iters);
                                       secs += now_seconds() - t0;
                                     }
                                     st.counters["GFLOP/s"] = detail::kFlopsPerIter * static_cast<double>(iters) * t *
                                                              static_cast<double>(st.iterations()) / secs / 1e9;
                                   })
          ->Iterations(32)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    if (which.triad)
      benchmark::RegisterBenchmark(cat("Machine/Triad/threads:", std::to_string(t)).c_str(),
                                   [t](benchmark::State& st) {
                                     // A fresh measurement, not the cached one.
                                     const int64_t n = detail::kTriadElems;
                                     auto a = detail::alloc_floats(n), b = detail::alloc_floats(n),
                                          c = detail::alloc_floats(n);
                                     float* pa = a.get();
                                     float* pb = b.get();
                                     float* pc = c.get();
#pragma omp parallel for schedule(static) num_threads(t)
                                     for (int64_t i = 0; i < n; ++i) {
                                       pa[i] = 0.0f;
                                       pb[i] = 1.0f;
                                       pc[i] = 2.0f;
                                     }
                                     double secs = 0;
                                     int64_t passes = 0;
                                     for (auto _ : st) {
                                       double t0 = now_seconds();
#pragma omp parallel for simd schedule(static) num_threads(t)
                                       for (int64_t i = 0; i < n; ++i) pa[i] = pb[i] + 3.0f * pc[i];
                                       secs += now_seconds() - t0;
                                       ++passes;
                                       benchmark::DoNotOptimize(pa);
                                       benchmark::ClobberMemory();
                                     }
                                     st.counters["GB/s"] =
                                         3.0 * sizeof(float) * static_cast<double>(n * passes) / secs / 1e9;
                                   })
          ->Iterations(10)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
  }
}

// Times the body of a benchmark loop with a steady clock, so rate counters
// are computed from wall time (OpenMP work runs on threads the CPU-time clock
// of the main thread does not see).
class WallTimer {
 public:
  void start() { t0_ = now_seconds(); }
  void stop() { total_ += now_seconds() - t0_; }
  double seconds() const { return total_; }

 private:
  double t0_ = 0, total_ = 0;
};

// The benchmark loop when an iteration is exactly one call of `body`: times
// only the body, returns the seconds timed.
template <class F>
double timed_loop(benchmark::State& st, F&& body) {
  WallTimer timer;
  for (auto _ : st) {
    timer.start();
    body();
    timer.stop();
  }
  return timer.seconds();
}

// Runs `fn` once (a warm-up, after which the allocator's cache holds every
// block) and returns the peak of Strata tensor memory it needed beyond what
// was live before it, in MiB: the extra_MiB counter.
template <class F>
double strata_extra_mib(F&& fn) {
  strata::reset_peak_memory();
  const std::size_t base = strata::memory_stats().current_bytes;
  fn();
  return static_cast<double>(strata::memory_stats().peak_bytes - base) / (1024.0 * 1024.0);
}

// Sets GFLOP/s and, when `peak` > 0, pct_peak from flops done per iteration.
inline void set_flops(benchmark::State& st, double flops_per_iter, double seconds, double peak) {
  double g = flops_per_iter * static_cast<double>(st.iterations()) / seconds / 1e9;
  st.counters["GFLOP/s"] = g;
  if (peak > 0) st.counters["pct_peak"] = 100.0 * g / peak;
}

// Sets GB/s and, when `triad` > 0, pct_of_triad from bytes moved per iteration.
inline void set_bytes(benchmark::State& st, double bytes_per_iter, double seconds, double triad) {
  double g = bytes_per_iter * static_cast<double>(st.iterations()) / seconds / 1e9;
  st.counters["GB/s"] = g;
  if (triad > 0) st.counters["pct_of_triad"] = 100.0 * g / triad;
}

}  // namespace strata_bench

namespace strata_bench {

// The autograd-overhead chain, written once for every library so the peers
// run the identical op sequence: n ops alternating y + c and y * c. With c a
// constant tensor of -1 both passes stay bounded: the forward cycles through
// y -> 1 - y -> -y -> y ... and every backward factor is -1, so neither
// overflows nor decays into denormals (which would time the FPU's slow path).
inline constexpr int kChainOps = 1000;
template <class T, class Add, class Mul>
T op_chain(T y, const T& c, int n, Add add, Mul mul) {
  for (int i = 0; i < n; ++i) y = (i % 2 == 0) ? add(y, c) : mul(y, c);
  return y;
}

}  // namespace strata_bench

namespace strata_bench {

// A field of /proc/self/status in MiB ("VmHWM" = peak resident set size,
// "VmRSS" = current); -1 where the file is not there (not Linux).
inline double proc_status_mib(const char* field) {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (f == nullptr) return -1;
  char line[256];
  double kib = -1;
  const std::size_t len = std::strlen(field);
  while (std::fgets(line, sizeof line, f) != nullptr)
    if (std::strncmp(line, field, len) == 0 && line[len] == ':') {
      kib = std::strtod(line + len + 1, nullptr);
      break;
    }
  std::fclose(f);
  return kib < 0 ? -1 : kib / 1024.0;
}

// --rss: peak resident memory of this process, for one case per process
// (scripts/bench_rss runs each case alone with --benchmark_filter). Printed
// after the run as the resident size before any benchmark ran (libraries
// loaded, limits measured) and the peak (VmHWM, and getrusage's ru_maxrss).
// True in a --rss run: peers skip their start-up cross-checks then, so the
// peak is the benchmarked case's.
inline bool& rss_mode() {
  static bool on = false;
  return on;
}

inline bool take_rss_flag(int& argc, char** argv) {
  bool found = false;
  int out = 1;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--rss") == 0) found = true;
    else argv[out++] = argv[i];
  }
  argc = out;
  return found;
}

inline void print_rss(double start_mib) {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  std::printf("rss: start-up %.1f MiB, peak (VmHWM) %.1f MiB, ru_maxrss %.1f MiB\n", start_mib,
              proc_status_mib("VmHWM"), static_cast<double>(ru.ru_maxrss) / 1024.0);
}

// main() of a benchmark binary: measures the requested limits first (before
// any benchmark, so none of them is disturbed), runs `setup` (a peer's
// start-up report), registers the Machine/* benchmarks (not with --rss, whose
// peak should be the selected case's alone), then runs.
inline int run_main(int argc, char** argv, Limits limits, void (*setup)() = nullptr) {
  rss_mode() = take_rss_flag(argc, argv);
  const bool rss = rss_mode();
  ::benchmark::Initialize(&argc, argv);
  if (::benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  measure_limits(limits);
  if (setup != nullptr) setup();
  if (!rss) register_limit_benchmarks(limits);
  const double start_mib = proc_status_mib("VmRSS");
  ::benchmark::RunSpecifiedBenchmarks();
  ::benchmark::Shutdown();
  if (rss) print_rss(start_mib);
  return 0;
}

}  // namespace strata_bench

#define STRATA_BENCH_MAIN(...) \
  int main(int argc, char** argv) { return ::strata_bench::run_main(argc, argv, ::strata_bench::Limits{__VA_ARGS__}); }
