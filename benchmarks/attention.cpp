// fp32 scaled_dot_product_attention, B=1, H=8, N=M in {128..4096}, D in
// {32, 64, 128}, masks none / causal / group (block-causal over 8 frames),
// forward and forward+backward, reference (N <= 2048) vs flash, 2 threads.
//
// GFLOP/s counts the dense work whatever the mask: 4·N·M·D per head forward,
// backward 2.5x that (forward+backward = 3.5x), so a mask that lets flash skip
// tiles shows up as a higher rate. tile_fraction is the share of tiles flash
// computed, and GFLOP/s_computed the rate over the work actually done.
// pct_peak is GFLOP/s over the 2-thread FMA peak measured by this binary.
// extra_MiB is the peak of tensor memory one call allocates beyond its
// inputs (output, saved tensors, gradients, scratch): O(N) for flash,
// O(N²) for reference.
//
// AttentionBf16OverF32/<pass>/N:<n>/D:<d>: flash in fp32 and under bf16
// autocast (tile products in bf16, fp32 accumulation and softmax) alternated
// in one loop: speedup is the median of the per-pair ratios, bf16_GFLOP/s the
// bf16 calls' rate and bf16_pct_peak that over the vdpbf16ps peak.
#include <strata/strata.hpp>

#include <algorithm>

#include <string>
#include <utility>
#include <vector>

#include "bench_common.hpp"

namespace {

using strata::Tensor;

enum class Mask { none, causal, group };
const char* mask_name(Mask m) { return m == Mask::none ? "none" : m == Mask::causal ? "causal" : "group"; }

constexpr int kThreads = 2;
constexpr int64_t kB = 1, kH = 8;

strata::AttentionOptions<float> options(Mask m, int64_t n, strata::AttentionImpl impl) {
  strata::AttentionOptions<float> o;
  o.impl = impl;
  if (m == Mask::causal) o.causal = true;
  if (m == Mask::group) {
    const int64_t frames = 8;
    strata::GroupMask g;
    g.query_group_sizes.assign(frames, n / frames);
    g.key_group_sizes.assign(frames, n / frames);
    g.allowed = Tensor<bool>(strata::Shape{frames, frames});
    for (int64_t i = 0; i < frames; ++i)
      for (int64_t j = 0; j < frames; ++j) g.allowed.set({i, j}, j <= i);
    o.group = g;
  }
  return o;
}

// Random q, k, v [B, H, n, d] (leaves needing a gradient when `backward`)
// and the backward's seed g.
struct Inputs {
  Tensor<float> q, k, v, g;
};
Inputs random_inputs(int64_t n, int64_t d, bool backward) {
  strata::Generator gen(1);
  Inputs in;
  for (Tensor<float>* t : {&in.q, &in.k, &in.v, &in.g}) *t = strata::randn<float>({kB, kH, n, d}, gen);
  if (backward)
    for (Tensor<float>* t : {&in.q, &in.k, &in.v}) t->requires_grad_();
  return in;
}

void bm_attention(benchmark::State& st, strata::AttentionImpl impl, Mask mask, bool backward, int64_t n, int64_t d) {
  strata::set_num_threads(kThreads);
  Inputs in = random_inputs(n, d, backward);
  Tensor<float>&q = in.q, &k = in.k, &v = in.v, &g = in.g;
  strata::AttentionOptions<float> opt = options(mask, n, impl);
  strata::AttentionStats stats;
  auto once = [&] {
    Tensor<float> out = strata::scaled_dot_product_attention(q, k, v, opt, &stats);
    if (backward) {
      out.backward(g);
      q.zero_grad();
      k.zero_grad();
      v.zero_grad();
    }
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  };
  // Warm-up (the allocator's cache then holds every block), measuring the
  // peak of tensor memory the call needs beyond its inputs.
  const double extra_mib = strata_bench::strata_extra_mib(once);
  const double seconds = strata_bench::timed_loop(st, once);
  double fwd = 4.0 * static_cast<double>(kB * kH) * static_cast<double>(n) * static_cast<double>(n) *
               static_cast<double>(d);
  double flops = backward ? 3.5 * fwd : fwd;
  strata_bench::set_flops(st, flops, seconds, strata_bench::fma_peak_gflops(kThreads));
  st.counters["extra_MiB"] = extra_mib;
  if (stats.ran == strata::AttentionImpl::flash && stats.tiles_computed > 0) {
    double frac = static_cast<double>(stats.tiles_computed) /
                  static_cast<double>(stats.tiles_computed + stats.tiles_skipped);
    st.counters["tile_fraction"] = frac;
    st.counters["GFLOP/s_computed"] = st.counters["GFLOP/s"] * frac;
  }
}

void bm_bf16_speedup(benchmark::State& st, bool backward, int64_t n, int64_t d) {
  strata::set_num_threads(kThreads);
  Inputs in = random_inputs(n, d, backward);
  Tensor<float>&q = in.q, &k = in.k, &v = in.v, &g = in.g;
  auto once = [&](strata::Precision p) {
    const strata::AutocastGuard autocast(p);
    Tensor<float> out = strata::scaled_dot_product_attention(q, k, v);
    if (backward) {
      out.backward(g);
      q.zero_grad(), k.zero_grad(), v.zero_grad();
    }
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  };
  once(strata::Precision::fp32);
  once(strata::Precision::bf16);
  std::vector<double> ratios;
  double best16 = 1e300;
  for (auto _ : st) {
    const double t0 = strata_bench::now_seconds();
    once(strata::Precision::fp32);
    const double t1 = strata_bench::now_seconds();
    once(strata::Precision::bf16);
    const double t2 = strata_bench::now_seconds();
    ratios.push_back((t1 - t0) / (t2 - t1));
    best16 = std::min(best16, t2 - t1);
  }
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
  const double fwd = 4.0 * static_cast<double>(kB * kH) * static_cast<double>(n) * static_cast<double>(n) *
                     static_cast<double>(d);
  const double gflops = (backward ? 3.5 * fwd : fwd) / best16 / 1e9;
  st.counters["speedup"] = ratios[ratios.size() / 2];
  st.counters["bf16_GFLOP/s"] = gflops;
  if (const double peak = strata_bench::dpbf16_peak_gflops(kThreads); peak > 0)
    st.counters["bf16_pct_peak"] = 100.0 * gflops / peak;
}

int register_all() {
  for (bool bwd : {false, true})
    for (auto [n, d] : {std::pair<int64_t, int64_t>{1024, 64}, {128, 32}, {256, 32}, {1024, 32}}) {
      std::string name = std::string("AttentionBf16OverF32/") + (bwd ? "fwd_bwd" : "fwd") +
                         "/none/N:" + std::to_string(n) + "/D:" + std::to_string(d);
      benchmark::RegisterBenchmark(name.c_str(), [=](benchmark::State& st) { bm_bf16_speedup(st, bwd, n, d); })
          ->UseRealTime()
          ->MinTime(1.0)
          ->Unit(benchmark::kMillisecond);
    }
  for (strata::AttentionImpl impl : {strata::AttentionImpl::flash, strata::AttentionImpl::reference})
    for (bool bwd : {false, true})
      for (Mask mask : {Mask::none, Mask::causal, Mask::group})
        for (int64_t d : {32, 64, 128})
          for (int64_t n : {128, 256, 512, 1024, 2048, 4096}) {
            if (impl == strata::AttentionImpl::reference && n > 2048) continue;
            std::string name = std::string("Attention/") + strata::attention_impl_name(impl) + "/" +
                               (bwd ? "fwd_bwd" : "fwd") + "/" + mask_name(mask) + "/N:" + std::to_string(n) +
                               "/D:" + std::to_string(d);
            benchmark::RegisterBenchmark(name.c_str(),
                                         [=](benchmark::State& st) { bm_attention(st, impl, mask, bwd, n, d); })
                ->UseRealTime()
                ->Unit(benchmark::kMillisecond);
          }
  return 0;
}
const int registered = register_all();

}  // namespace

STRATA_BENCH_MAIN(.fma = true, .triad = false, .dpbf16 = true)
