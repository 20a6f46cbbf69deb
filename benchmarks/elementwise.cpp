// Elementwise throughput against the machine's memory bandwidth: a row
// broadcast add and a three-op chain on arrays far larger than the LLC, on 1
// and 2 threads, as GB/s and as a percentage of the STREAM-like triad
// measured in the same binary.
#include <strata/strata.hpp>

#include "bench_common.hpp"

namespace {

using strata::Tensor;

// Elements per array: 16 Mi floats = 64 MiB, 8x the 8 MiB LLC.
constexpr int64_t kRows = 4096;
constexpr int64_t kCols = 4096;
constexpr int64_t kElems = kRows * kCols;
constexpr double kF = sizeof(float);

// Outputs are fresh tensors; after the untimed warm-up call the caching
// allocator hands back the block the previous output freed, so no page is
// first-touched inside the timed loop.
template <class Fn>
double timed_loop(benchmark::State& st, Fn&& fn) {
  { Tensor<float> warm = fn(); }  // first touch happens here, untimed
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    Tensor<float> out = fn();
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  return timer.seconds();
}

// a: [4096, 4096], b: [4096] -> [4096, 4096]; bytes = read a + read b + write out.
void BM_BroadcastAdd(benchmark::State& st) {
  int threads = static_cast<int>(st.range(0));
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>({kRows, kCols}, gen);
  Tensor<float> b = strata::randn<float>({kCols}, gen);
  double secs = timed_loop(st, [&] { return strata::add(a, b); });
  strata_bench::set_bytes(st, kF * (2.0 * kElems + kCols), secs, strata_bench::triad_gbps(threads));
}

// a, b: [4096, 4096] -> [4096, 4096]; the op closest to the triad itself.
void BM_Add(benchmark::State& st) {
  int threads = static_cast<int>(st.range(0));
  strata::set_num_threads(threads);
  strata::Generator gen(2);
  Tensor<float> a = strata::randn<float>({kRows, kCols}, gen);
  Tensor<float> b = strata::randn<float>({kRows, kCols}, gen);
  double secs = timed_loop(st, [&] { return strata::add(a, b); });
  strata_bench::set_bytes(st, kF * 3.0 * kElems, secs, strata_bench::triad_gbps(threads));
}

// exp(x) * y + z, all [16 Mi]. GB/s counts the bytes a fused kernel would
// need (read x, y, z, write out: 16 B per element), so it shows what the
// unfused ops cost against the ideal; pass_GB/s counts what the three
// separate passes actually move (2 + 3 + 3 accesses: 32 B per element).
void BM_ExpMulAdd(benchmark::State& st) {
  int threads = static_cast<int>(st.range(0));
  strata::set_num_threads(threads);
  strata::Generator gen(3);
  Tensor<float> x = strata::rand<float>({kElems}, gen);
  Tensor<float> y = strata::randn<float>({kElems}, gen);
  Tensor<float> z = strata::randn<float>({kElems}, gen);
  double secs = timed_loop(st, [&] { return strata::add(strata::mul(strata::exp(x), y), z); });
  strata_bench::set_bytes(st, kF * 4.0 * kElems, secs, strata_bench::triad_gbps(threads));
  st.counters["pass_GB/s"] = kF * 8.0 * kElems * static_cast<double>(st.iterations()) / secs / 1e9;
}

// exp(x), [16 Mi]: read x + write out. Shows whether the chain above is held
// back by memory or by the exp itself.
void BM_Exp(benchmark::State& st) {
  int threads = static_cast<int>(st.range(0));
  strata::set_num_threads(threads);
  strata::Generator gen(4);
  Tensor<float> x = strata::rand<float>({kElems}, gen);
  double secs = timed_loop(st, [&] { return strata::exp(x); });
  strata_bench::set_bytes(st, kF * 2.0 * kElems, secs, strata_bench::triad_gbps(threads));
}

void thread_args(benchmark::internal::Benchmark* b) {
  b->ArgName("threads")->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK(BM_BroadcastAdd)->Apply(thread_args);
BENCHMARK(BM_Add)->Apply(thread_args);
BENCHMARK(BM_ExpMulAdd)->Apply(thread_args);
BENCHMARK(BM_Exp)->Apply(thread_args);

}  // namespace

STRATA_BENCH_MAIN(.triad = true)
