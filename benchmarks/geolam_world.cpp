// The synthetic world's speed: frames/s of the ray-casting renderer at the
// model resolutions (64x64, 96x96, 224x224) on 1 and 2 threads, with and without
// shadow rays, on a human-clip frame (table, objects and the 7-part hand);
// and the cost of generating a human clip (scripting + scene states), alone
// and with all its frames rendered at 96x96 (what a dataset writer pays).
// The data side must outrun a trainer on 2 cores: compare frames/s with the
// trainer's frames per second.
#include <string>

#include "bench_common.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/frame_size.hpp"
#include "geolam/world/render.hpp"

namespace {

// A busy frame: the hand over the objects, mid-clip.
const geolam::SceneState& bench_scene() {
  static const geolam::SceneState s = [] {
    geolam::HumanClipConfig cfg;
    cfg.scene.min_objects = cfg.scene.max_objects = 4;
    return make_human_clip(cfg, 1).states[12];
  }();
  return s;
}

// args: size, threads, shadows, supersample
void BM_Render(benchmark::State& st) {
  const int size = static_cast<int>(st.range(0));
  strata::set_num_threads(static_cast<int>(st.range(1)));
  geolam::RenderOptions opt;
  opt.shadows = st.range(2) != 0;
  opt.supersample = static_cast<int>(st.range(3));
  const geolam::SceneState& scene = bench_scene();
  { geolam::Frame warm = geolam::render(scene, size, size, opt); }
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    geolam::Frame f = geolam::render(scene, size, size, opt);
    benchmark::DoNotOptimize(f.rgb.data());
    timer.stop();
  }
  const double per_frame = timer.seconds() / static_cast<double>(st.iterations());
  st.counters["frames/s"] = 1.0 / per_frame;
  st.counters["ns/pixel"] = 1e9 * per_frame / (size * size);
  st.counters["bodies"] = static_cast<double>(scene.bodies.size());
}

// arg: render size (0 = no rendering); 2 threads for rendering.
void BM_HumanClip(benchmark::State& st) {
  const int size = static_cast<int>(st.range(0));
  strata::set_num_threads(2);
  const geolam::HumanClipConfig cfg;
  uint64_t seed = 0;
  strata_bench::WallTimer timer;
  for (auto _ : st) {
    timer.start();
    geolam::HumanClip clip = geolam::make_human_clip(cfg, seed++);
    if (size > 0)
      for (const geolam::SceneState& s : clip.states) {
        geolam::Frame f = geolam::render(s, size, size);
        benchmark::DoNotOptimize(f.rgb.data());
      }
    benchmark::DoNotOptimize(clip.states.data());
    timer.stop();
  }
  const double per_clip = timer.seconds() / static_cast<double>(st.iterations());
  st.counters["clips/s"] = 1.0 / per_clip;
  st.counters["frames/s"] = cfg.frames / per_clip;
}

// Medians over repetitions: other work shares this machine.
void render_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"size", "threads", "shadows", "supersample"});
  for (int size : {64, geolam::kFrameSize, 224})
    for (int threads : {1, 2}) b->Args({size, threads, 1, 2});
  b->Args({64, 1, 0, 2})->Args({224, 1, 0, 2});
  for (int size : {64, geolam::kFrameSize}) b->Args({size, 1, 1, 1});  // what supersampling costs
  b->Repetitions(5)->ReportAggregatesOnly(true)->UseRealTime()->Unit(benchmark::kMicrosecond);
}

BENCHMARK(BM_Render)->Apply(render_args);
BENCHMARK(BM_HumanClip)
    ->ArgName("render")
    ->Arg(0)
    ->Arg(geolam::kFrameSize)
    ->Repetitions(5)
    ->ReportAggregatesOnly(true)
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);

}  // namespace

STRATA_BENCH_MAIN()
