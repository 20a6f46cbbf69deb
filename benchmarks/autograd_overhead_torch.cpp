// The autograd-overhead chain of autograd_overhead.cpp (1000 alternating
// add/mul ops on [4, 4] floats, sum, backward) in LibTorch and in Strata,
// side by side in one binary so their ratio comes from one run on one
// machine state. Both single-threaded. Reported as ns per op of the chain.
#include <torch/torch.h>

#include <strata/strata.hpp>

#include "bench_common.hpp"

namespace {

using strata_bench::kChainOps;

void set_ns_per_op(benchmark::State& st, double seconds) {
  st.counters["ns_per_op"] = seconds * 1e9 / (static_cast<double>(st.iterations()) * kChainOps);
}

void single_thread() {
  at::set_num_threads(1);
  strata::set_num_threads(1);
}

torch::Tensor torch_chain(const torch::Tensor& x, const torch::Tensor& c) {
  return strata_bench::op_chain(
      x, c, kChainOps, [](const torch::Tensor& a, const torch::Tensor& b) { return torch::add(a, b); },
      [](const torch::Tensor& a, const torch::Tensor& b) { return torch::mul(a, b); });
}

strata::Tensor<float> strata_chain(const strata::Tensor<float>& x, const strata::Tensor<float>& c) {
  return strata_bench::op_chain(
      x, c, kChainOps,
      [](const strata::Tensor<float>& a, const strata::Tensor<float>& b) { return strata::add(a, b); },
      [](const strata::Tensor<float>& a, const strata::Tensor<float>& b) { return strata::mul(a, b); });
}

void BM_Torch_ForwardBackward(benchmark::State& st) {
  single_thread();
  torch::manual_seed(1);
  torch::Tensor x = torch::randn({4, 4}, torch::requires_grad());
  torch::Tensor c = torch::full({4, 4}, -1.0f);
  torch_chain(x, c).sum().backward();
  if (!x.grad().eq(1.0f).all().item<bool>()) st.SkipWithError("torch chain: wrong gradient");
  x.mutable_grad().reset();
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      torch::Tensor s = torch_chain(x, c).sum();
      s.backward();
      benchmark::DoNotOptimize(x.grad().data_ptr());
      x.mutable_grad().reset();  // like strata's zero_grad (set to none)
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

void BM_Strata_ForwardBackward(benchmark::State& st) {
  single_thread();
  strata::Generator gen(1);
  strata::Tensor<float> x = strata::randn<float>({4, 4}, gen).requires_grad_();
  strata::Tensor<float> c = strata::full<float>({4, 4}, -1.0f);
  // The chain's gradient is the product of 500 factors of -1: all ones.
  strata::sum(strata_chain(x, c)).backward();
  for (float g : x.grad().to_vector())
    if (g != 1.0f) st.SkipWithError("strata chain: wrong gradient");
  x.zero_grad();
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      strata::Tensor<float> s = strata::sum(strata_chain(x, c));
      s.backward();
      benchmark::DoNotOptimize(x.grad().data());
      x.zero_grad();
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

void BM_Torch_NoGradForward(benchmark::State& st) {
  single_thread();
  torch::manual_seed(1);
  torch::Tensor x = torch::randn({4, 4}, torch::requires_grad());
  torch::Tensor c = torch::full({4, 4}, -1.0f);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      torch::NoGradGuard no_grad;
      torch::Tensor s = torch_chain(x, c).sum();
      benchmark::DoNotOptimize(s.data_ptr());
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

void BM_Strata_NoGradForward(benchmark::State& st) {
  single_thread();
  strata::Generator gen(1);
  strata::Tensor<float> x = strata::randn<float>({4, 4}, gen).requires_grad_();
  strata::Tensor<float> c = strata::full<float>({4, 4}, -1.0f);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    {
      strata::NoGradGuard no_grad;
      strata::Tensor<float> s = strata::sum(strata_chain(x, c));
      benchmark::DoNotOptimize(s.data());
    }
    timer.stop();
  }
  set_ns_per_op(st, timer.seconds());
}

// Interleaved (torch, strata, torch, strata) so a load change on the shared
// machine hits both sides of each ratio alike.
BENCHMARK(BM_Torch_ForwardBackward)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Strata_ForwardBackward)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Torch_NoGradForward)->UseRealTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Strata_NoGradForward)->UseRealTime()->Unit(benchmark::kMicrosecond);

}  // namespace

STRATA_BENCH_MAIN()
