// What the files' checksums cost: CRC32C throughput (the CPU's crc32
// instruction in three streams, and the portable tables) in L2 and from memory, and a safetensors file of 256 MiB
// saved with and without its checksums and opened with and without verifying
// them. The file sits in the page cache, so the numbers are the CPU's cost,
// not the disk's. Report ms per GiB: 1000 / (GiB/s).
#include <unistd.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <strata/io.hpp>
#include <strata/strata.hpp>

#include "bench_common.hpp"

namespace {

constexpr int64_t kBytes = int64_t{256} << 20;

const strata::Tensor<float>& payload() {
  static const strata::Tensor<float> t = [] {
    strata::Generator g(1);
    return strata::randn<float>({kBytes / 4}, g);
  }();
  return t;
}

// range(1) bytes: 256 KiB stays in L2 (the instruction's own speed), 256 MiB
// streams from memory (what a large file's check meets).
void BM_Crc32c(benchmark::State& st) {
  const auto* p = reinterpret_cast<const std::byte*>(payload().data());
  const std::span<const std::byte> bytes(p, static_cast<std::size_t>(st.range(1)));
  const bool hardware = st.range(0) == 1;
  for (auto _ : st) benchmark::DoNotOptimize(hardware ? strata::io::crc32c(bytes) : strata::io::crc32c_portable(bytes));
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations()) * st.range(1));
}

// Serialized into memory: the file's bytes, with or without computing their CRCs.
void BM_SafetensorsSerialize(benchmark::State& st) {
  const strata::io::WriteOptions o{.checksums = st.range(0) == 1};
  const std::vector<strata::io::TensorEntry> entries{strata::io::TensorEntry::from("w", payload())};
  for (auto _ : st) benchmark::DoNotOptimize(strata::io::serialize_safetensors(entries, {}, o).size());
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations()) * kBytes);
}

// Opened from the page cache and every byte read once (a load that uses its
// tensors); verify = 1 checks the CRCs on open, as by default.
void BM_SafetensorsOpenAndRead(benchmark::State& st) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("strata-bench-io-" + std::to_string(::getpid()) + ".safetensors"))
          .string();
  strata::io::save_safetensors(path, {strata::io::TensorEntry::from("w", payload())});
  const strata::io::ReadOptions o{.verify = st.range(0) == 1};
  for (auto _ : st) {
    strata::io::SafetensorsFile f(path, o);
    const strata::Tensor<float> w = f.get<float>("w");
    double sum = 0;
    for (int64_t i = 0; i < w.numel(); i += 16) sum += static_cast<double>(w.data()[i]);  // one read per 64-byte line
    benchmark::DoNotOptimize(sum);
  }
  st.SetBytesProcessed(static_cast<int64_t>(st.iterations()) * kBytes);
  std::filesystem::remove(path);
}

BENCHMARK(BM_Crc32c)
    ->ArgNames({"hardware", "bytes"})
    ->Args({1, 256 << 10})
    ->Args({0, 256 << 10})
    ->Args({1, kBytes})
    ->Args({0, kBytes})
    ->UseRealTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SafetensorsSerialize)->ArgName("checksums")->Arg(0)->Arg(1)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SafetensorsOpenAndRead)->ArgName("verify")->Arg(0)->Arg(1)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace

STRATA_BENCH_MAIN()
