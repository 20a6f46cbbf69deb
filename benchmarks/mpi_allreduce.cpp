// All-reduce between local ranks (Open MPI's shared memory): latency and
// bandwidth of an in-place float sum, 4 KiB to 64 MiB, as the data-parallel
// gradient averaging uses it (DistributedDataParallel's buckets).
//
//   mpirun -np 2 --bind-to core build/release/benchmarks/mpi_allreduce [--repeats 7]
//
// For each size: a warm-up, then `repeats` timings of a loop of calls (at
// least 20 ms each) between barriers, on rank 0; the median is printed. GB/s
// counts the buffer once per call (bytes / time, 1e9 B/s), as nccl-tests'
// "algorithm bandwidth" does.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <span>
#include <string>
#include <vector>

#include <strata/distributed.hpp>

namespace {

double seconds_per_call(const strata::distributed::Communicator& w, std::vector<float>& buf, int calls) {
  w.barrier();
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < calls; ++i) w.all_reduce(std::span<float>(buf));
  w.barrier();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / calls;
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 7;
  for (int i = 1; i < argc; ++i)
    if (std::strcmp(argv[i], "--repeats") == 0 && i + 1 < argc) repeats = std::max(1, std::atoi(argv[++i]));
  return strata::distributed::run_main(argc, argv, [&](strata::distributed::Communicator& w) {
    if (w.is_main()) {
      std::printf("mpi_allreduce: %d ranks, in-place float sum, median of %d\n", w.size(), repeats);
      std::printf("| bytes | latency (us) | GB/s |\n| ---: | ---: | ---: |\n");
    }
    for (std::size_t bytes = 4096; bytes <= (std::size_t{64} << 20); bytes *= 4) {
      std::vector<float> buf(bytes / sizeof(float), 1.0f);
      // Calls per timing: enough for about 20 ms, from one probe call; rank 0 decides for all.
      double probe = seconds_per_call(w, buf, 1);
      w.broadcast(std::span<double>(&probe, 1), 0);
      const int calls = std::clamp(static_cast<int>(0.02 / std::max(probe, 1e-7)), 1, 20000);
      (void)seconds_per_call(w, buf, calls);  // warm-up
      std::vector<double> t;
      for (int r = 0; r < repeats; ++r) t.push_back(seconds_per_call(w, buf, calls));
      std::sort(t.begin(), t.end());
      const double med = t[t.size() / 2];
      if (w.is_main()) std::printf("| %zu | %.1f | %.2f |\n", bytes, med * 1e6, static_cast<double>(bytes) / med / 1e9);
    }
  });
}
