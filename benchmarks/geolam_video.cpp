// Video decoding speed (geolam::VideoReader): frames/s for a whole pass over
// imageio's cockatoo.mp4 (280 frames of 1280x720 h264, yuv444p, 3 keyframes),
// out at the native size and resized to the model resolutions 224x224 and
// 64x64 (centre crop + area resize), with 1 and 2 decoder threads. "DecodeOnly"
// decodes without converting (VideoReader::skip), to show the share of
// swscale. frames/s is wall clock; frames/cpu_s counts the process's CPU time
// (decoder threads included), the cost a trainer's cores pay. The data side must outrun a trainer on 2 cores: compare frames/s
// with the trainer's frames per second (batch x 2 endpoints / step time).
// Skipped (nothing registered) when python3-imageio is not installed.
#include <sys/resource.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include "bench_common.hpp"
#include "geolam/data/video.hpp"

namespace {

std::string find_cockatoo() {
  for (const char* d : {"/usr/lib/python3/dist-packages/imageio/resources/images",
                        "/usr/local/lib/python3/dist-packages/imageio/resources/images"}) {
    const std::filesystem::path p = std::filesystem::path(d) / "cockatoo.mp4";
    if (std::filesystem::is_regular_file(p)) return p.string();
  }
  return "";
}

// CPU seconds of the whole process, FFmpeg's decoder threads included.
double process_cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  auto sec = [](const timeval& t) { return static_cast<double>(t.tv_sec) + 1e-6 * static_cast<double>(t.tv_usec); };
  return sec(u.ru_utime) + sec(u.ru_stime);
}

// size 0 = native; convert = false decodes only.
void bm_decode(benchmark::State& st, const std::string& path, int size, int threads, bool convert) {
  geolam::VideoReaderOptions opt;
  opt.width = opt.height = size;
  opt.threads = threads;
  int64_t frames = 0;
  double seconds = 0, cpu = 0;
  for (auto _ : st) {
    const double t0 = strata_bench::now_seconds(), c0 = process_cpu_seconds();
    geolam::VideoReader reader(path, opt);  // opening is part of a pass
    strata::Tensor<uint8_t> rgb;
    if (convert)
      while (reader.next(rgb)) benchmark::DoNotOptimize(rgb.data());
    else
      while (reader.skip()) {
      }
    frames += reader.frames_decoded();
    seconds += strata_bench::now_seconds() - t0;
    cpu += process_cpu_seconds() - c0;
  }
  st.counters["frames/s"] = static_cast<double>(frames) / seconds;
  // Frames per CPU-second (all threads): the cost, which a busy shared machine
  // disturbs far less than the wall-clock rate.
  st.counters["frames/cpu_s"] = static_cast<double>(frames) / cpu;
  st.counters["frames"] = static_cast<double>(frames) / static_cast<double>(st.iterations());
}

const bool registered = [] {
  const std::string path = find_cockatoo();
  if (path.empty()) {
    std::fprintf(stderr, "geolam_video: cockatoo.mp4 not found (install python3-imageio); nothing to measure\n");
    return false;
  }
  for (int threads : {1, 2}) {
    const std::string t = strata_bench::cat("/threads:", std::to_string(threads));
    auto reg = [&](const std::string& name, int size, bool convert) {
      benchmark::RegisterBenchmark(strata_bench::cat("VideoDecode/cockatoo/", name, t).c_str(), bm_decode, path, size,
                                   threads, convert)
          ->Iterations(2)
          ->UseRealTime()
          ->Unit(benchmark::kMillisecond);
    };
    reg("DecodeOnly", 0, false);
    reg("native", 0, true);
    reg("224x224", 224, true);
    reg("64x64", 64, true);
  }
  return true;
}();

}  // namespace

STRATA_BENCH_MAIN()
