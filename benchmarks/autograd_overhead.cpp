// Per-op cost of the autograd machinery: a chain of 1000 ops on tiny [4, 4]
// float tensors (alternating add and mul with a constant tensor), then sum
// and backward. The arithmetic is 16 flops per op, so the time is almost all
// bookkeeping: node allocation, graph recording, the engine's traversal and
// gradient accumulation. Reported as ns per op of the chain.
#include <strata/strata.hpp>

#include "bench_common.hpp"

namespace {

using strata::Tensor;
using strata_bench::kChainOps;

Tensor<float> strata_chain(const Tensor<float>& x, const Tensor<float>& c) {
  return strata_bench::op_chain(
      x, c, kChainOps, [](const Tensor<float>& a, const Tensor<float>& b) { return strata::add(a, b); },
      [](const Tensor<float>& a, const Tensor<float>& b) { return strata::mul(a, b); });
}

void set_ns_per_op(benchmark::State& st, double seconds) {
  st.counters["ns_per_op"] = seconds * 1e9 / (static_cast<double>(st.iterations()) * kChainOps);
}

// Forward (recording the graph) + sum + backward.
void BM_StrataChain_ForwardBackward(benchmark::State& st) {
  strata::set_num_threads(1);
  strata::Generator gen(1);
  Tensor<float> x = strata::randn<float>({4, 4}, gen).requires_grad_();
  Tensor<float> c = strata::full<float>({4, 4}, -1.0f);
  // The chain's gradient is the product of 500 factors of -1: all ones.
  strata::sum(strata_chain(x, c)).backward();
  for (float g : x.grad().to_vector())
    if (g != 1.0f) st.SkipWithError("strata chain: wrong gradient");
  x.zero_grad();
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      Tensor<float> s = strata::sum(strata_chain(x, c));
      s.backward();
      benchmark::DoNotOptimize(x.grad().data());
      x.zero_grad();  // every iteration starts from the same state
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

// Forward only, recording the graph (no backward): the recording share.
void BM_StrataChain_ForwardRecording(benchmark::State& st) {
  strata::set_num_threads(1);
  strata::Generator gen(1);
  Tensor<float> x = strata::randn<float>({4, 4}, gen).requires_grad_();
  Tensor<float> c = strata::full<float>({4, 4}, -1.0f);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {  // the graph is freed inside the timed scope, as a training step frees it
      Tensor<float> s = strata::sum(strata_chain(x, c));
      benchmark::DoNotOptimize(s.data());
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

// Forward only under NoGradGuard: the cost of the ops themselves.
void BM_StrataChain_NoGradForward(benchmark::State& st) {
  strata::set_num_threads(1);
  strata::Generator gen(1);
  Tensor<float> x = strata::randn<float>({4, 4}, gen).requires_grad_();
  Tensor<float> c = strata::full<float>({4, 4}, -1.0f);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      strata::NoGradGuard no_grad;
      Tensor<float> s = strata::sum(strata_chain(x, c));
      benchmark::DoNotOptimize(s.data());
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

BENCHMARK(BM_StrataChain_ForwardBackward)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StrataChain_ForwardRecording)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StrataChain_NoGradForward)->UseRealTime()->Unit(benchmark::kMicrosecond);

}  // namespace

STRATA_BENCH_MAIN()
