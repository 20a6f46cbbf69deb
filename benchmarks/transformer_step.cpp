// One training step of a small encoder (transformer_step_model.hpp: 4
// pre-norm layers, d = 128, 4 heads, MLP 512, batch 16, sequence 128, MSE,
// AdamW) in Strata, fp32, 2 threads; transformer_step_torch.cpp runs the same
// model in LibTorch. Time is per step (zero_grad, forward, loss, backward,
// optimizer update), after warm-up steps that also create AdamW's state.
// threads:2 is the configuration the targets name; threads:1 is there
// because its CPU time stays meaningful on a loaded machine (one thread has
// no barrier to wait at for a preempted partner).
//
// TransformerStep/strata/bf16 runs the same step under bf16 autocast
// (ops/autocast.hpp: the projections and MLP in bf16 with fp32 accumulation;
// attention, norms, loss and AdamW in fp32).
//
// Counters: ms_per_step, extra_MiB (peak tensor memory of a step beyond the
// parameters, optimizer state and data: activations, gradients, scratch).
// Before the first measurement of each thread count the binary prints the
// profiler's breakdown of a few steps (core/profiler.hpp; times are inclusive, so a composite
// entry contains the entries of the ops it calls).
#include <strata/strata.hpp>

#include <cmath>
#include <iostream>
#include <string>

#include "bench_common.hpp"
#include "transformer_step_model.hpp"

namespace {

namespace step = strata_bench::step;

void print_profile_once(int threads, const step::Encoder& model, strata::optim::AdamW<float>& opt,
                        const strata::Tensor<float>& x, const strata::Tensor<float>& target) {
  static bool printed[3] = {false, false, false};
  if (threads < 1 || threads > 2 || printed[threads] || strata_bench::rss_mode()) return;
  printed[threads] = true;
  constexpr int kSteps = 5;
  strata::profiler::Session session;
  const double t0 = strata_bench::now_seconds();
  for (int i = 0; i < kSteps; ++i) step::train_step(model, opt, x, target);
  const double ms = (strata_bench::now_seconds() - t0) * 1e3 / kSteps;
  std::cout << "transformer_step: profiler breakdown of " << kSteps << " steps on " << threads << " thread(s) (" << ms
            << " ms per step while profiling; times are totals over the steps, inclusive):\n";
  strata::profiler::print(std::cout);
  std::cout << std::flush;
}

void bm_transformer_step(benchmark::State& st, int threads, strata::Precision precision) {
  strata::set_num_threads(threads);
  const strata::AutocastGuard autocast(precision);
  strata::Generator gen(1);
  step::Encoder model(gen);
  strata::optim::AdamWOptions o;
  o.lr = step::kLr;
  strata::optim::AdamW<float> opt(model.parameters(), o);
  const strata::Tensor<float> x = strata::randn<float>({step::kBatch, step::kSeq, step::kDim}, gen);
  const strata::Tensor<float> target = strata::randn<float>({step::kBatch, step::kSeq, step::kDim}, gen);
  float first = 0, last = 0;
  for (int i = 0; i < step::kWarmupSteps; ++i) {
    last = step::train_step(model, opt, x, target);
    if (i == 0) first = last;
  }
  // A step that trains: the loss is finite and AdamW has lowered it.
  if (!std::isfinite(last) || !(last < first)) {
    st.SkipWithError("transformer_step: the loss did not decrease during warm-up");
    return;
  }
  if (precision == strata::Precision::fp32) print_profile_once(threads, model, opt, x, target);
  const double extra_mib = strata_bench::strata_extra_mib([&] { step::train_step(model, opt, x, target); });
  const double seconds =
      strata_bench::timed_loop(st, [&] { benchmark::DoNotOptimize(step::train_step(model, opt, x, target)); });
  st.counters["ms_per_step"] = seconds * 1e3 / static_cast<double>(st.iterations());
  st.counters["extra_MiB"] = extra_mib;
  st.counters["params"] = static_cast<double>(model.num_parameters());
}

int register_all() {
  for (int threads : {step::kThreads, 1})
    benchmark::RegisterBenchmark(strata_bench::cat("TransformerStep/strata/threads:", std::to_string(threads)).c_str(),
                                 [threads](benchmark::State& st) {
                                   bm_transformer_step(st, threads, strata::Precision::fp32);
                                 })
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
  benchmark::RegisterBenchmark(
      strata_bench::cat("TransformerStep/strata/bf16/threads:", std::to_string(step::kThreads)).c_str(),
      [](benchmark::State& st) { bm_transformer_step(st, step::kThreads, strata::Precision::bf16); })
      ->UseRealTime()
      ->Unit(benchmark::kMillisecond);
  return 0;
}
const int registered = register_all();

}  // namespace

STRATA_BENCH_MAIN()
