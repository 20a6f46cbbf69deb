// The synthetic teacher's speed: clips/s for a 32x32 query grid on a human
// clip (table, 4 objects, the 7-part hand; camera and object motion as the
// clip has them), exact and with the default error model, on 1 and 2
// threads. A clip costs one ray per query at t, one visibility ray per query
// at t+k, and (degraded) the seeded noise. The teacher must not be what a
// trainer waits for on 2 cores: compare clips/s with the trainer's clips per
// second. clips/s is wall clock; clips/cpu_s divides by the process's CPU
// time (OpenMP workers included), which a loaded shared machine distorts less.
// Also the teacher file round trip (serialize + parse + validate).
#include <time.h>

#include <vector>

#include "bench_common.hpp"
#include "geolam/data/endpoints.hpp"
#include "geolam/teacher/clips.hpp"
#include "geolam/teacher/synthetic_teacher.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/world/human.hpp"

namespace {

constexpr int64_t kClips = 64;

double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

const std::vector<geolam::SceneState>& bench_states() {
  static const std::vector<geolam::SceneState> s = [] {
    geolam::HumanClipConfig cfg;
    cfg.scene.min_objects = cfg.scene.max_objects = 4;
    return geolam::make_human_clip(cfg, 1).states;
  }();
  return s;
}

const std::vector<geolam::Clip>& bench_clips() {
  static const std::vector<geolam::Clip> c =
      geolam::sample_clips(static_cast<int64_t>(bench_states().size()), geolam::paper_strides(), kClips, 0, 0);
  return c;
}

geolam::TeacherConfig bench_config(bool exact) {
  geolam::TeacherConfig c = exact ? geolam::TeacherConfig::exact() : geolam::TeacherConfig{};
  c.grid_h = c.grid_w = 32;
  return c;
}

// args: exact (1) or degraded (0), threads
void BM_SyntheticTeacher(benchmark::State& st) {
  const geolam::TeacherConfig cfg = bench_config(st.range(0) != 0);
  strata::set_num_threads(static_cast<int>(st.range(1)));
  const auto& states = bench_states();
  const auto& clips = bench_clips();
  { geolam::TeacherOutputs warm = geolam::synthetic_teacher(states, clips, cfg, 1); }
  strata_bench::WallTimer timer;
  double cpu = 0;
  for (auto _ : st) {
    timer.start();
    const double c0 = process_cpu_seconds();
    geolam::TeacherOutputs o = geolam::synthetic_teacher(states, clips, cfg, 1);
    benchmark::DoNotOptimize(o.points.data());
    cpu += process_cpu_seconds() - c0;
    timer.stop();
  }
  const double n = static_cast<double>(clips.size()) * static_cast<double>(st.iterations());
  st.counters["clips/s"] = n / timer.seconds();
  st.counters["clips/cpu_s"] = n / cpu;
  st.counters["us/query"] = 1e6 * timer.seconds() / (n * 32 * 32);
  st.counters["bodies"] = static_cast<double>(states.front().bodies.size());
}

// Save + load of the 64 clips' outputs in memory (one teacher file's worth).
void BM_TeacherFileRoundTrip(benchmark::State& st) {
  strata::set_num_threads(2);
  const geolam::TeacherOutputs o = geolam::synthetic_teacher(bench_states(), bench_clips(), bench_config(false), 1);
  const geolam::TeacherFileInfo info;
  strata_bench::WallTimer timer;
  double bytes = 0;
  for (auto _ : st) {
    timer.start();
    std::string file = geolam::serialize_teacher(o, info);
    bytes = static_cast<double>(file.size());
    geolam::TeacherFile back = geolam::parse_teacher(std::move(file));
    benchmark::DoNotOptimize(back.outputs.points.data());
    timer.stop();
  }
  st.counters["clips/s"] = static_cast<double>(o.clips()) * static_cast<double>(st.iterations()) / timer.seconds();
  st.counters["MB/s"] = bytes * static_cast<double>(st.iterations()) / timer.seconds() / 1e6;
}

void teacher_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"exact", "threads"});
  for (int exact : {1, 0})
    for (int threads : {1, 2}) b->Args({exact, threads});
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK(BM_SyntheticTeacher)->Apply(teacher_args);
BENCHMARK(BM_TeacherFileRoundTrip)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace

STRATA_BENCH_MAIN()
