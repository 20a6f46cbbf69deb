// The latent-action model's training step (examples/geolam/lam/), at the
// tiny and small presets with their default batch (16 and 32 clips), on 2
// threads:
//   LamTrainStep/<preset>    the trainer's whole step (lam_train_step: full
//                            objective with L_geo on, backward, clipping,
//                            AdamW): clips/s, and extra_MiB, the peak of
//                            Strata tensor memory one step needs
//   LamStepParts/<preset>    the same step cut into its parts, timed one
//                            after the other (ms per step): gfm (frozen shallow
//                            features of both endpoints), idm (state encoder,
//                            IDM, bottleneck), fdm (FDM, residual heads), decoder
//                            (frozen deep propagator + RGB decoder), geo (h_geo
//                            and L_geo), backward, optimizer (clip + AdamW)
//   LamTrainStep/<preset>/bf16   the whole step under bf16 autocast
//                            (ops/autocast.hpp: linear and matmul in bf16)
//   LamBf16OverF32/<preset>  fp32 and bf16 steps alternated in one loop:
//                            speedup (median of the per-pair ratios), and
//                            from a profiled pass of each, the share of the
//                            fp32 step in GEMM kernels and in attention, and
//                            amdahl_gemm: the speedup if only the GEMM time
//                            changed as measured (the bound with fp32 attention)
// The GFM and LAM are randomly initialized (speed does not depend on the
// weights); images and tokens are random, fixed before the loop.
#include <strata/strata.hpp>

#include <algorithm>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "geolam/gfm/geometric_model.hpp"
#include "geolam/lam/lam_trainer.hpp"

namespace {

struct Setup {
  std::shared_ptr<geolam::GeometricModel<float>> gfm;
  std::unique_ptr<geolam::LatentActionModel<float>> model;
  std::unique_ptr<strata::optim::AdamW<float>> optimizer;
  geolam::LamBatch<float> batch;
  int64_t clips = 0;
};

Setup make_setup(const std::string& preset) {
  Setup s;
  strata::Generator gen(1);
  s.gfm = std::make_shared<geolam::GeometricModel<float>>(geolam::gfm_preset(preset), gen);
  s.gfm->freeze();
  const geolam::LamConfig cfg = geolam::lam_preset(preset);
  s.model = std::make_unique<geolam::LatentActionModel<float>>(cfg, s.gfm, gen);
  const geolam::LamTrainOptions o = geolam::lam_train_preset(preset);
  s.optimizer = std::make_unique<strata::optim::AdamW<float>>(
      strata::optim::param_groups_no_decay(s.model->trainable_named_parameters(), o.weight_decay),
      strata::optim::AdamWOptions{.lr = o.lr});
  s.clips = o.batch;
  const int64_t S = s.gfm->config().image_size, R = cfg.regions();
  s.batch.image_t = strata::rand<float>({s.clips, 3, S, S}, gen);
  s.batch.image_tk = strata::rand<float>({s.clips, 3, S, S}, gen);
  s.batch.tokens = strata::rand<float>({s.clips, R, cfg.token_channels}, gen);
  s.batch.valid = strata::ones<float>({s.clips, R});
  return s;
}

void step(Setup& s, strata::Precision precision = strata::Precision::fp32) {
  const strata::AutocastGuard autocast(precision);
  geolam::lam_train_step(*s.model, *s.optimizer, s.batch, geolam::LamObjective::full, 1.0, 1.0, 1.0);
}

void bm_step(benchmark::State& st, const std::string& preset, strata::Precision precision) {
  strata::set_num_threads(2);
  Setup s = make_setup(preset);
  const double mib = strata_bench::strata_extra_mib([&] { step(s, precision); });
  const double seconds = strata_bench::timed_loop(st, [&] { step(s, precision); });
  st.counters["clips/s"] = static_cast<double>(s.clips * st.iterations()) / seconds;
  st.counters["extra_MiB"] = mib;
}

// The forward of LatentActionModel::losses (full objective), part by part
// through the model's public methods, then backward and the update.
void bm_parts(benchmark::State& st, const std::string& preset) {
  strata::set_num_threads(2);
  Setup s = make_setup(preset);
  const geolam::LatentActionModel<float>& m = *s.model;
  enum { kGfm, kIdm, kFdm, kDecoder, kGeo, kBackward, kOptimizer, kParts };
  const char* names[kParts] = {"gfm_ms", "idm_ms", "fdm_ms", "decoder_ms", "geo_ms", "backward_ms", "optimizer_ms"};
  double ms[kParts] = {};
  using Clock = std::chrono::steady_clock;
  auto t = Clock::now();
  auto lap = [&](int part) {
    const auto now = Clock::now();
    ms[part] += std::chrono::duration<double, std::milli>(now - t).count();
    t = now;
  };
  for (auto _ : st) {
    t = Clock::now();
    auto f_t = m.features(s.batch.image_t);
    auto f_tk = m.features(s.batch.image_tk);
    lap(kGfm);
    auto s_t = m.state(f_t), s_tk = m.state(f_tk);
    auto code = m.encode_states(s_t, s_tk);
    auto z = m.lift(code);
    lap(kIdm);
    auto f_hat = m.predict_features(f_t, s_t, z);
    lap(kFdm);
    auto pixel = strata::mse_loss(m.decode(f_hat), s.batch.image_tk);
    lap(kDecoder);
    auto geo = m.geometry_loss(m.predict_geometry(z), s.batch.tokens, s.batch.valid);
    auto total = strata::add(pixel, geo);
    benchmark::DoNotOptimize(total.item());
    lap(kGeo);
    s.optimizer->zero_grad();
    total.backward();
    lap(kBackward);
    strata::optim::clip_grad_norm_(m.parameters(), 1.0);
    s.optimizer->step();
    lap(kOptimizer);
  }
  double sum = 0;
  for (int p = 0; p < kParts; ++p) {
    st.counters[names[p]] = ms[p] / static_cast<double>(st.iterations());
    sum += ms[p];
  }
  st.counters["clips/s"] = static_cast<double>(s.clips * st.iterations()) / (sum / 1e3);
}

// Milliseconds per step in the profiler's "gemm" scopes, in attention
// (forward and backward), and in all, over `steps` steps at `precision`.
struct StepProfile {
  double gemm_ms = 0, attention_ms = 0, step_ms = 0;
};
StepProfile profile_steps(Setup& s, strata::Precision precision, int steps) {
  const auto t0 = std::chrono::steady_clock::now();
  strata::profiler::Session session;
  for (int i = 0; i < steps; ++i) step(s, precision);
  StepProfile p;
  p.step_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / steps;
  for (const strata::profiler::Entry& e : strata::profiler::entries()) {
    if (e.name == "gemm") p.gemm_ms += e.total_ms / steps;
    // The flash passes: the forward's scope and the backward nodes' (both ops).
    const bool flash_backward = e.name.rfind("scaled_dot_product_attention(flash", 0) == 0 &&
                                e.name.size() > 9 && e.name.compare(e.name.size() - 9, 9, " backward") == 0;
    if (e.name == "attention_flash" || e.name == "attention_reference" || flash_backward)
      p.attention_ms += e.total_ms / steps;
  }
  return p;
}

void bm_bf16_speedup(benchmark::State& st, const std::string& preset) {
  strata::set_num_threads(2);
  Setup s = make_setup(preset);
  step(s);
  step(s, strata::Precision::bf16);
  std::vector<double> ratios;
  using Clock = std::chrono::steady_clock;
  for (auto _ : st) {
    const auto t0 = Clock::now();
    step(s);
    const auto t1 = Clock::now();
    step(s, strata::Precision::bf16);
    const auto t2 = Clock::now();
    ratios.push_back(std::chrono::duration<double>(t1 - t0).count() / std::chrono::duration<double>(t2 - t1).count());
  }
  std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
  st.counters["speedup"] = ratios[ratios.size() / 2];
  const StepProfile f32 = profile_steps(s, strata::Precision::fp32, 5);
  const StepProfile b16 = profile_steps(s, strata::Precision::bf16, 5);
  st.counters["gemm_share_pct"] = 100.0 * f32.gemm_ms / f32.step_ms;
  st.counters["attention_share_pct"] = 100.0 * f32.attention_ms / f32.step_ms;
  st.counters["gemm_speedup"] = f32.gemm_ms / b16.gemm_ms;
  st.counters["amdahl_gemm"] = f32.step_ms / (f32.step_ms - f32.gemm_ms + b16.gemm_ms);
}

const int kRegistered = [] {
  using strata_bench::cat;
  for (const char* preset : {"tiny", "small"}) {
    const std::string p = preset;
    benchmark::RegisterBenchmark(cat("LamTrainStep/", p, "/threads:2").c_str(),
                                 [p](benchmark::State& st) { bm_step(st, p, strata::Precision::fp32); })
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(cat("LamTrainStep/", p, "/bf16/threads:2").c_str(),
                                 [p](benchmark::State& st) { bm_step(st, p, strata::Precision::bf16); })
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(cat("LamBf16OverF32/", p, "/threads:2").c_str(),
                                 [p](benchmark::State& st) { bm_bf16_speedup(st, p); })
        ->UseRealTime()
        ->MinTime(2.0)
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark(cat("LamStepParts/", p, "/threads:2").c_str(),
                                 [p](benchmark::State& st) { bm_parts(st, p); })
        ->UseRealTime()
        ->Unit(benchmark::kMillisecond);
  }
  return 0;
}();

}  // namespace

STRATA_BENCH_MAIN()
