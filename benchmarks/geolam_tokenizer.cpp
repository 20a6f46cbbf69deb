// The geometry-motion tokenizer (examples/geolam/tokenizer/): clips/s for a
// 32x32 query grid and 4x4 regions, batches of 1 and 64 clips, 1 and 2
// threads. Beside the whole of tokenize(): its parts — the input check
// (teacher validate()), the per-query cues, and the sparse region pooling
// (strata::sparse_mm of S [16, 1024] with the [B, 1024, 8] cue batch) — so a
// slowdown can be placed. The teacher outputs are random but valid (unit
// normals, a tenth of the queries unreliable), built once outside the loop.
#include <strata/strata.hpp>

#include <cmath>
#include <string>
#include <vector>

#include "bench_common.hpp"
#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/tokenizer/tokenizer.hpp"

namespace {

constexpr int64_t kGrid = 32;

geolam::TeacherOutputs random_teacher(int64_t B) {
  const int64_t Q = kGrid * kGrid;
  strata::Generator gen(42);
  geolam::TeacherOutputs o;
  o.grid_h = o.grid_w = kGrid;
  o.query_uv = geolam::query_grid(kGrid, kGrid);
  o.points = strata::rand<float>({B, Q, 2, 3}, gen) * 0.5f + 0.5f;  // depth (z) in [0.5, 1]
  o.uv = strata::rand<float>({B, Q, 2, 2}, gen);
  o.normals = strata::randn<float>({B, Q, 2, 3}, gen);
  o.visibility = strata::rand<float>({B, Q, 2}, gen);
  o.confidence = strata::rand<float>({B, Q, 2}, gen);
  float* n = o.normals.data();
  float* v = o.visibility.data();
  for (int64_t i = 0; i < B * Q * 2; ++i) {
    float* p = n + 3 * i;
    const float len = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    for (int a = 0; a < 3; ++a) p[a] /= len;
    if (i % 20 == 7) v[i] = 0.0f;  // a tenth of the queries hidden at one endpoint
  }
  o.t = strata::zeros<int64_t>({B});
  o.k = strata::ones<int64_t>({B});
  o.episode = strata::zeros<int64_t>({B});
  return o;
}

void set_clips(benchmark::State& st, int64_t B, double seconds) {
  st.counters["clips/s"] = static_cast<double>(B) * static_cast<double>(st.iterations()) / seconds;
}

void bm_tokenize(benchmark::State& st, int64_t B, int threads) {
  strata::set_num_threads(threads);
  const geolam::TeacherOutputs o = random_teacher(B);
  const geolam::TokenizerConfig cfg;
  { auto warm = geolam::tokenize(o, cfg); }  // fills the region-pooling cache
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    geolam::GeometryTokens m = geolam::tokenize(o, cfg);
    benchmark::DoNotOptimize(m.tokens.data());
    timer.stop();
  }
  set_clips(st, B, timer.seconds());
}

void bm_validate(benchmark::State& st, int64_t B) {
  const geolam::TeacherOutputs o = random_teacher(B);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    geolam::validate(o, "bench");
    timer.stop();
  }
  set_clips(st, B, timer.seconds());
}

void bm_cues(benchmark::State& st, int64_t B) {
  const geolam::TeacherOutputs o = random_teacher(B);
  const geolam::TokenizerConfig cfg;
  const int64_t Q = kGrid * kGrid;
  std::vector<double> x(static_cast<std::size_t>(Q * geolam::kPoolColumns));
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    for (int64_t b = 0; b < B; ++b) {
      geolam::ClipInput in{Q,
                           o.points.data() + b * Q * 6,
                           o.normals.data() + b * Q * 6,
                           o.uv.data() + b * Q * 4,
                           o.visibility.data() + b * Q * 2,
                           o.confidence.data() + b * Q * 2};
      auto s = geolam::clip_cues(in, cfg, x.data());
      benchmark::DoNotOptimize(s);
    }
    benchmark::DoNotOptimize(x.data());
    timer.stop();
  }
  set_clips(st, B, timer.seconds());
}

void bm_pool(benchmark::State& st, int64_t B, int threads) {
  strata::set_num_threads(threads);
  const geolam::TeacherOutputs o = random_teacher(1);
  auto pooling = geolam::region_pooling(o.query_uv, 4, 4);
  strata::Generator gen(3);
  const strata::Tensor<double> x = strata::rand<double>({B, kGrid * kGrid, geolam::kPoolColumns}, gen);
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    strata::Tensor<double> y = pooling->sum(x);
    benchmark::DoNotOptimize(y.data());
    timer.stop();
  }
  set_clips(st, B, timer.seconds());
}

const int kRegistered = [] {
  using strata_bench::cat;
  for (int64_t B : {int64_t{1}, int64_t{64}}) {
    const std::string b = std::to_string(B);
    for (int t : {1, 2}) {
      const std::string th = std::to_string(t);
      benchmark::RegisterBenchmark(cat("Tokenize/grid:32x32/batch:", b, "/threads:", th).c_str(),
                                   [B, t](benchmark::State& st) { bm_tokenize(st, B, t); })
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
      benchmark::RegisterBenchmark(cat("TokenizePool/grid:32x32/batch:", b, "/threads:", th).c_str(),
                                   [B, t](benchmark::State& st) { bm_pool(st, B, t); })
          ->UseRealTime()
          ->Unit(benchmark::kMicrosecond);
    }
    benchmark::RegisterBenchmark(cat("TokenizeValidate/grid:32x32/batch:", b, "/threads:1").c_str(),
                                 [B](benchmark::State& st) { bm_validate(st, B); })
        ->UseRealTime()
        ->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark(cat("TokenizeCues/grid:32x32/batch:", b, "/threads:1").c_str(),
                                 [B](benchmark::State& st) { bm_cues(st, B); })
        ->UseRealTime()
        ->Unit(benchmark::kMicrosecond);
  }
  return 0;
}();

}  // namespace

STRATA_BENCH_MAIN()
