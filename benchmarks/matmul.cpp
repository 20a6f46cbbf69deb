// fp32 matrix products: strata::matmul against the GEMM kernel it dispatches
// to (strata::detail::gemm, called directly on preallocated buffers) and
// against Eigen's own product (Eigen's GEMM with Eigen's threads) on the same
// shapes: squares, attention-like and transformer-layer shapes (with the
// transposed-operand products of a linear layer's backward pass), and batches of
// small products (strata::bmm against a loop of Eigen products), on 1 and 2
// threads. GFLOP/s and pct_peak (percent of the FMA peak measured by this
// binary for the same thread count). The overhead of strata::matmul over the
// kernel (tensor checks, dispatch, output allocation) is measured by
// MatmulOverGemm, which alternates the two calls in one loop so a load change
// hits both alike.
#include <strata/strata.hpp>

#include <Eigen/Core>
#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "bench_common.hpp"

namespace {

using strata::Tensor;

struct Shape3 {
  int64_t m, k, n;  // [m x k] . [k x n]
};

double flops(const Shape3& s) { return 2.0 * static_cast<double>(s.m) * static_cast<double>(s.n) * static_cast<double>(s.k); }

void bm_matmul(benchmark::State& st, Shape3 s, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>({s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>({s.k, s.n}, gen);
  { Tensor<float> warm = strata::matmul(a, b); }  // leaves the output block in the allocator's cache
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    Tensor<float> c = strata::matmul(a, b);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  strata_bench::set_flops(st, flops(s), timer.seconds(), strata_bench::fma_peak_gflops(threads));
}

void bm_gemm(benchmark::State& st, Shape3 s, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>({s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>({s.k, s.n}, gen);
  Tensor<float> c = strata::zeros<float>({s.m, s.n});  // touched once, reused every iteration
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    strata::detail::gemm<float>(false, false, s.m, s.n, s.k, 1.0f, a.data(), s.k, b.data(), s.n, 0.0f, c.data(),
                                s.n);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  strata_bench::set_flops(st, flops(s), timer.seconds(), strata_bench::fma_peak_gflops(threads));
}

// The bf16 GEMM (fp32 accumulation) on op(A)·op(B) of the shape: operands
// stored as float and rounded while packing (`stored16` false), or stored as
// bfloat16. pct_peak is of the vdpbf16ps peak (of the FMA peak where the
// build runs the rounding fallback).
void bm_gemm_bf16(benchmark::State& st, bool ta, bool tb, Shape3 s, bool stored16, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>(ta ? strata::Shape{s.k, s.m} : strata::Shape{s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>(tb ? strata::Shape{s.n, s.k} : strata::Shape{s.k, s.n}, gen);
  Tensor<strata::bfloat16> a16 = a.to<strata::bfloat16>(), b16 = b.to<strata::bfloat16>();
  Tensor<float> c = strata::zeros<float>({s.m, s.n});
  const int64_t lda = ta ? s.m : s.k, ldb = tb ? s.k : s.n;
  auto run = [&] {
    if (stored16)
      strata::detail::gemm_bf16(ta, tb, s.m, s.n, s.k, 1.0f, a16.data(), lda, b16.data(), ldb, 0.0f, c.data(), s.n);
    else
      strata::detail::gemm_bf16(ta, tb, s.m, s.n, s.k, 1.0f, a.data(), lda, b.data(), ldb, 0.0f, c.data(), s.n);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  };
  run();
  const double seconds = strata_bench::timed_loop(st, run);
  const double peak = strata_bench::dpbf16_peak_gflops(threads);
  strata_bench::set_flops(st, flops(s), seconds, peak > 0 ? peak : strata_bench::fma_peak_gflops(threads));
}

// fp32 GEMM and bf16 GEMM (float operands) alternated within one loop, so
// both see the same machine load: speedup is the median of the per-pair
// ratios fp32 time / bf16 time, speedup_best that of their fastest calls.
void bm_bf16_speedup(benchmark::State& st, bool ta, bool tb, Shape3 s, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>(ta ? strata::Shape{s.k, s.m} : strata::Shape{s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>(tb ? strata::Shape{s.n, s.k} : strata::Shape{s.k, s.n}, gen);
  Tensor<float> c = strata::zeros<float>({s.m, s.n});
  const int64_t lda = ta ? s.m : s.k, ldb = tb ? s.k : s.n;
  std::vector<double> ratios;
  double best32 = 1e300, best16 = 1e300;
  for (auto _ : st) {
    double t0 = strata_bench::now_seconds();
    strata::detail::gemm<float>(ta, tb, s.m, s.n, s.k, 1.0f, a.data(), lda, b.data(), ldb, 0.0f, c.data(), s.n);
    benchmark::ClobberMemory();
    double t1 = strata_bench::now_seconds();
    strata::detail::gemm_bf16(ta, tb, s.m, s.n, s.k, 1.0f, a.data(), lda, b.data(), ldb, 0.0f, c.data(), s.n);
    benchmark::ClobberMemory();
    double t2 = strata_bench::now_seconds();
    best32 = std::min(best32, t1 - t0);
    best16 = std::min(best16, t2 - t1);
    ratios.push_back((t1 - t0) / (t2 - t1));
  }
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
  st.counters["speedup"] = ratios[ratios.size() / 2];
  st.counters["speedup_best"] = best32 / best16;
  st.counters["bf16_pct_peak_best"] = strata_bench::dpbf16_peak_gflops(threads) > 0
                                          ? 100.0 * flops(s) / best16 / 1e9 / strata_bench::dpbf16_peak_gflops(threads)
                                          : 0.0;
}

using EigenMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Eigen's product C = A·B on row-major matrices, Eigen's threads set to
// `threads` (strata keeps them at 1 and splits GEMM itself).
void bm_eigen(benchmark::State& st, Shape3 s, int threads) {
  strata::set_num_threads(threads);
  Eigen::setNbThreads(threads);
  EigenMat a = EigenMat::Random(s.m, s.k), b = EigenMat::Random(s.k, s.n), c = EigenMat::Zero(s.m, s.n);
  c.noalias() = a * b;  // warm-up: Eigen's blocking buffers
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    c.noalias() = a * b;
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  Eigen::setNbThreads(1);
  strata_bench::set_flops(st, flops(s), timer.seconds(), strata_bench::fma_peak_gflops(threads));
}

// One GEMM of a linear layer y[rows, out] = x[rows, in]·W^T (W [out, in],
// as strata::nn::Linear): the forward product (B transposed) and the two
// backward ones, dx = dy·W and dW = dy^T·x (A transposed).
struct LinearGemm {
  bool ta, tb;
  Shape3 s;  // op(A) [m x k] . op(B) [k x n]
};

void bm_gemm_linear(benchmark::State& st, LinearGemm g, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  const Shape3& s = g.s;
  Tensor<float> a = strata::randn<float>(g.ta ? strata::Shape{s.k, s.m} : strata::Shape{s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>(g.tb ? strata::Shape{s.n, s.k} : strata::Shape{s.k, s.n}, gen);
  Tensor<float> c = strata::zeros<float>({s.m, s.n});
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    strata::detail::gemm<float>(g.ta, g.tb, s.m, s.n, s.k, 1.0f, a.data(), g.ta ? s.m : s.k, b.data(),
                                g.tb ? s.k : s.n, 0.0f, c.data(), s.n);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  strata_bench::set_flops(st, flops(s), timer.seconds(), strata_bench::fma_peak_gflops(threads));
}

// The same product by Eigen (transposed operands as Eigen transpose views).
void bm_eigen_linear(benchmark::State& st, LinearGemm g, int threads) {
  strata::set_num_threads(threads);
  Eigen::setNbThreads(threads);
  const Shape3& s = g.s;
  EigenMat a = g.ta ? EigenMat::Random(s.k, s.m) : EigenMat::Random(s.m, s.k);
  EigenMat b = g.tb ? EigenMat::Random(s.n, s.k) : EigenMat::Random(s.k, s.n);
  EigenMat c = EigenMat::Zero(s.m, s.n);
  auto run = [&] {
    if (g.ta) c.noalias() = a.transpose() * b;
    else if (g.tb) c.noalias() = a * b.transpose();
    else c.noalias() = a * b;
  };
  run();
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    run();
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  Eigen::setNbThreads(1);
  strata_bench::set_flops(st, flops(s), timer.seconds(), strata_bench::fma_peak_gflops(threads));
}

// `batch` independent products [m x k] . [k x n], as attention heads.
struct Batched {
  int64_t batch;
  Shape3 s;
};

void bm_bmm(benchmark::State& st, Batched b, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> x = strata::randn<float>({b.batch, b.s.m, b.s.k}, gen);
  Tensor<float> y = strata::randn<float>({b.batch, b.s.k, b.s.n}, gen);
  { Tensor<float> warm = strata::bmm(x, y); }
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    Tensor<float> z = strata::bmm(x, y);
    benchmark::DoNotOptimize(z.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  strata_bench::set_flops(st, static_cast<double>(b.batch) * flops(b.s), timer.seconds(),
                          strata_bench::fma_peak_gflops(threads));
}

// The same batch as a loop of Eigen products, spread over the threads by
// OpenMP (each product on one thread, as Eigen gives no batched GEMM).
void bm_eigen_batched(benchmark::State& st, Batched b, int threads) {
  strata::set_num_threads(threads);
  std::vector<EigenMat> xs, ys, zs;
  for (int64_t i = 0; i < b.batch; ++i) {
    xs.push_back(EigenMat::Random(b.s.m, b.s.k));
    ys.push_back(EigenMat::Random(b.s.k, b.s.n));
    zs.push_back(EigenMat::Zero(b.s.m, b.s.n));
  }
  auto run = [&] {
#pragma omp parallel for schedule(static) num_threads(threads)
    for (int64_t i = 0; i < b.batch; ++i) {
      auto u = static_cast<std::size_t>(i);
      zs[u].noalias() = xs[u] * ys[u];
    }
  };
  run();
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    run();
    benchmark::DoNotOptimize(zs.data());
    benchmark::ClobberMemory();
    timer.stop();
  }
  strata_bench::set_flops(st, static_cast<double>(b.batch) * flops(b.s), timer.seconds(),
                          strata_bench::fma_peak_gflops(threads));
}

// strata::matmul and the direct gemm call alternated within one loop, so
// both see the same machine load: overhead_pct compares their fastest calls
// (the estimate least disturbed by preemption), overhead_pct_median the
// median of the per-pair ratios. Time per iteration is one pair.
void bm_overhead(benchmark::State& st, Shape3 s, int threads) {
  strata::set_num_threads(threads);
  strata::Generator gen(1);
  Tensor<float> a = strata::randn<float>({s.m, s.k}, gen);
  Tensor<float> b = strata::randn<float>({s.k, s.n}, gen);
  Tensor<float> c = strata::zeros<float>({s.m, s.n});
  { Tensor<float> warm = strata::matmul(a, b); }
  std::vector<double> ratios;
  double best_matmul = 1e300, best_gemm = 1e300;
  for (auto _ : st) {
    double t0 = strata_bench::now_seconds();
    {
      Tensor<float> out = strata::matmul(a, b);
      benchmark::DoNotOptimize(out.data());
    }
    double t1 = strata_bench::now_seconds();
    strata::detail::gemm<float>(false, false, s.m, s.n, s.k, 1.0f, a.data(), s.k, b.data(), s.n, 0.0f, c.data(),
                                s.n);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
    double t2 = strata_bench::now_seconds();
    best_matmul = std::min(best_matmul, t1 - t0);
    best_gemm = std::min(best_gemm, t2 - t1);
    ratios.push_back((t1 - t0) / (t2 - t1));
  }
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
  st.counters["overhead_pct"] = 100.0 * (best_matmul / best_gemm - 1.0);
  st.counters["overhead_pct_median"] = 100.0 * (ratios[ratios.size() / 2] - 1.0);
}

std::string shape_name(const Shape3& s) {
  return strata_bench::cat(std::to_string(s.m), "x", std::to_string(s.k), "x", std::to_string(s.n));
}

// Registered in a loop so each (shape, threads) has Matmul, Gemm and Eigen adjacent.
const bool registered = [] {
  std::vector<Shape3> shapes;
  for (int64_t d : {64, 128, 256, 512, 1024, 2048}) shapes.push_back({d, d, d});
  shapes.push_back({1024, 64, 1024});  // attention scores: Q[1024x64] . K^T[64x1024]
  shapes.push_back({1024, 1024, 64});  // attention output: P[1024x1024] . V[1024x64]
  shapes.push_back({2048, 128, 384});  // transformer layer, 2048 tokens of width 128: QKV projection
  shapes.push_back({2048, 384, 128});  // ... and a projection back from 3x the width
  for (const Shape3& s : shapes) {
    for (int t : {1, 2}) {
      std::string suffix = strata_bench::cat("/", shape_name(s), "/threads:", std::to_string(t));
      benchmark::RegisterBenchmark(strata_bench::cat("Matmul", suffix).c_str(), bm_matmul, s, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("Gemm", suffix).c_str(), bm_gemm, s, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("Eigen", suffix).c_str(), bm_eigen, s, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("GemmBf16", suffix).c_str(), bm_gemm_bf16, false, false, s,
                                   false, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("GemmBf16Stored", suffix).c_str(), bm_gemm_bf16, false, false,
                                   s, true, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("Bf16OverF32", suffix).c_str(), bm_bf16_speedup, false, false,
                                   s, t)
          ->UseRealTime()
          ->MinTime(1.0)
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("MatmulOverGemm", suffix).c_str(), bm_overhead, s, t)
          ->UseRealTime()
          ->MinTime(1.0)
          ->Unit(benchmark::kMicrosecond);
    }
  }
  // Linear layers on 2048 tokens (in -> out): QKV projection, MLP up and down.
  for (auto [in, out] : {std::pair<int64_t, int64_t>{128, 384}, {128, 512}, {512, 128}}) {
    const std::pair<const char*, LinearGemm> gemms[] = {
        {"fwd", {false, true, {2048, in, out}}}, {"dx", {false, false, {2048, out, in}}}, {"dw", {true, false, {out, 2048, in}}}};
    for (const auto& [pass, g] : gemms) {
      for (int t : {1, 2}) {
        std::string suffix = strata_bench::cat("/", std::to_string(in), "to", std::to_string(out), "/", pass,
                                               "/threads:", std::to_string(t));
        benchmark::RegisterBenchmark(strata_bench::cat("GemmLinear", suffix).c_str(), bm_gemm_linear, g, t)
            ->UseRealTime()
            ->Unit(benchmark::kMicrosecond);
        benchmark::RegisterBenchmark(strata_bench::cat("EigenLinear", suffix).c_str(), bm_eigen_linear, g, t)
            ->UseRealTime()
            ->Unit(benchmark::kMicrosecond);
        benchmark::RegisterBenchmark(strata_bench::cat("GemmBf16Linear", suffix).c_str(), bm_gemm_bf16, g.ta, g.tb,
                                     g.s, false, t)
            ->UseRealTime()
            ->Unit(benchmark::kMicrosecond);
        benchmark::RegisterBenchmark(strata_bench::cat("Bf16OverF32Linear", suffix).c_str(), bm_bf16_speedup, g.ta,
                                     g.tb, g.s, t)
            ->UseRealTime()
            ->MinTime(1.0)
            ->Unit(benchmark::kMicrosecond);
      }
    }
  }
  // Attention-like batches whose single products are too small to split.
  const Batched batches[] = {{64, {64, 64, 64}}, {32, {128, 64, 128}}, {16, {256, 64, 256}}, {16, {256, 256, 64}}};
  for (const Batched& b : batches) {
    for (int t : {1, 2}) {
      std::string suffix =
          strata_bench::cat("/", std::to_string(b.batch), "x", shape_name(b.s), "/threads:", std::to_string(t));
      benchmark::RegisterBenchmark(strata_bench::cat("Bmm", suffix).c_str(), bm_bmm, b, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(strata_bench::cat("EigenBatched", suffix).c_str(), bm_eigen_batched, b, t)
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
    }
  }
  return true;
}();

}  // namespace

STRATA_BENCH_MAIN(.fma = true, .triad = false, .dpbf16 = true)
