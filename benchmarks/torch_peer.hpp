#pragma once
// Shared by the LibTorch peers (*_torch.cpp): a start-up report of what
// actually runs (which BLAS library is mapped, which OpenBLAS core and thread
// count, LibTorch's threads), the peer's thread setting, and a counting
// wrapper around LibTorch's CPU allocator so the peers report the same
// extra_MiB counter as the Strata benchmarks.
//
// A peer is only worth comparing with when it runs at its best: Debian's
// LibTorch calls BLAS through libblas.so.3, which is the reference BLAS unless
// OpenBLAS is installed and found first (scripts/bench sets that up). This
// report is how a reader of the output can tell which one it measured.
#include <torch/torch.h>

#include <c10/core/CPUAllocator.h>
#include <dlfcn.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "bench_common.hpp"

namespace strata_bench {

inline constexpr int kPeerThreads = 2;

// ---------------------------------------------------------------- allocator

// Wraps LibTorch's CPU allocator (posix_memalign, no caching) and counts the
// bytes live and their peak; the allocation itself is the wrapped one's, so
// the peer's speed is unchanged but for a map update per tensor.
class CountingCPUAllocator final : public c10::Allocator {
 public:
  explicit CountingCPUAllocator(c10::Allocator* base) : base_(base) { state().fallback = base->raw_deleter(); }

  c10::DataPtr allocate(size_t n) const override {
    c10::DataPtr dp = base_->allocate(n);
    void* data = dp.get();
    if (data == nullptr) return dp;
    // The wrapped allocator's data pointer is its context (so raw_allocate works).
    c10::DeleterFnPtr inner = dp.get_deleter();
    if (dp.get_context() != data) return dp;  // not the layout we wrap: leave it uncounted
    dp.release_context();
    {
      std::lock_guard<std::mutex> lock(state().mu);
      state().live[data] = {n, inner};
      state().current += n;
      state().peak = std::max(state().peak, state().current);
    }
    return {data, data, &counted_delete, c10::Device(c10::DeviceType::CPU)};
  }
  c10::DeleterFnPtr raw_deleter() const override { return &counted_delete; }

  static std::size_t current_bytes() {
    std::lock_guard<std::mutex> lock(state().mu);
    return state().current;
  }
  static std::size_t peak_bytes() {
    std::lock_guard<std::mutex> lock(state().mu);
    return state().peak;
  }
  static void reset_peak() {
    std::lock_guard<std::mutex> lock(state().mu);
    state().peak = state().current;
  }

 private:
  struct State {
    std::mutex mu;
    std::unordered_map<void*, std::pair<std::size_t, c10::DeleterFnPtr>> live;
    std::size_t current = 0, peak = 0;
    c10::DeleterFnPtr fallback = nullptr;  // the wrapped allocator's raw deleter
  };
  static State& state() {
    static State* s = new State;  // never destroyed: tensors may die after main
    return *s;
  }
  static void counted_delete(void* p) {
    c10::DeleterFnPtr inner = nullptr;
    {
      std::lock_guard<std::mutex> lock(state().mu);
      auto it = state().live.find(p);
      if (it != state().live.end()) {
        state().current -= it->second.first;
        inner = it->second.second;
        state().live.erase(it);
      }
    }
    // A block the wrapped allocator made before this one was installed, freed
    // through the current allocator's raw_deleter (LibTorch's kernels keep
    // some scratch that way): the wrapped allocator frees it, uncounted.
    if (inner == nullptr) inner = state().fallback;
    if (inner == nullptr) std::abort();  // no deleter for it: a bug in this wrapper
    inner(p);
  }

  c10::Allocator* base_;
};

// Peak of LibTorch CPU tensor memory (MiB) that `fn` allocates beyond what
// is live before it: the peers' extra_MiB, as strata::memory_stats() gives
// the Strata side's.
template <class F>
double torch_extra_mib(F&& fn) {
  CountingCPUAllocator::reset_peak();
  const std::size_t base = CountingCPUAllocator::current_bytes();
  fn();
  return static_cast<double>(CountingCPUAllocator::peak_bytes() - base) / (1024.0 * 1024.0);
}

// ---------------------------------------------------------------- report

// Shared objects mapped into this process whose file name mentions a BLAS,
// LAPACK, MKL, oneDNN or OpenMP runtime.
inline std::set<std::string> mapped_math_libraries() {
  std::set<std::string> out;
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line)) {
    auto slash = line.find('/');
    if (slash == std::string::npos) continue;
    std::string path = line.substr(slash);
    std::string file = path.substr(path.rfind('/') + 1);
    for (const char* key : {"blas", "lapack", "mkl", "dnnl", "gomp", "libomp", "iomp"})
      if (file.find(key) != std::string::npos) {
        out.insert(path);
        break;
      }
  }
  return out;
}

// OpenBLAS's own answer to "which build and which kernel set", through dlsym
// so the binary also runs (and says so) where the reference BLAS is loaded.
struct OpenBlasInfo {
  bool present = false;
  std::string config, core;
  int threads = -1;
};

inline OpenBlasInfo openblas_info() {
  OpenBlasInfo info;
  using StrFn = char* (*)();
  using IntFn = int (*)();
  auto config = reinterpret_cast<StrFn>(dlsym(RTLD_DEFAULT, "openblas_get_config"));
  auto core = reinterpret_cast<StrFn>(dlsym(RTLD_DEFAULT, "openblas_get_corename"));
  auto threads = reinterpret_cast<IntFn>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
  if (config == nullptr) return info;
  info.present = true;
  info.config = config();
  if (core != nullptr) info.core = core();
  if (threads != nullptr) info.threads = threads();
  return info;
}

inline void set_openblas_threads(int n) {
  using SetFn = void (*)(int);
  if (auto set = reinterpret_cast<SetFn>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) set(n);
}

inline const char* env_or(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return v != nullptr ? v : fallback;
}

// The peers' start-up: 2 threads everywhere (LibTorch's intra-op pool, OpenMP,
// OpenBLAS), the counting allocator, then the report on stderr and in the
// JSON context. Pass to run_main.
inline void torch_peer_setup() {
  at::set_num_threads(kPeerThreads);
  set_openblas_threads(kPeerThreads);
  static CountingCPUAllocator* counting = new CountingCPUAllocator(c10::GetCPUAllocator());
  c10::SetCPUAllocator(counting, /*priority=*/100);
  // One small product so a lazily loaded BLAS is mapped before we look.
  torch::Tensor a = torch::ones({64, 64});
  torch::Tensor warm = torch::mm(a, a);
  if (warm[0][0].item<float>() != 64.0f) std::fprintf(stderr, "torch peer: warm-up product is wrong\n");

  std::fprintf(stderr, "torch peer: LibTorch %s, at::get_num_threads() = %d\n", TORCH_VERSION,
               at::get_num_threads());
  std::string libs;
  for (const auto& p : mapped_math_libraries()) {
    std::fprintf(stderr, "torch peer: mapped %s\n", p.c_str());
    if (p.find("blas") != std::string::npos) libs += libs.empty() ? p : std::string(";") + p;
  }
  OpenBlasInfo ob = openblas_info();
  if (ob.present) {
    std::fprintf(stderr, "torch peer: OpenBLAS config \"%s\", core %s, %d threads\n", ob.config.c_str(),
                 ob.core.c_str(), ob.threads);
  } else {
    std::fprintf(stderr, "torch peer: no OpenBLAS symbols: LibTorch runs on %s (the reference BLAS is about 1 %% "
                 "of peak; see benchmarks/README.md)\n", libs.empty() ? "an unknown BLAS" : libs.c_str());
  }
  std::fprintf(stderr, "torch peer: OPENBLAS_CORETYPE=%s OMP_NUM_THREADS=%s MALLOC_MMAP_THRESHOLD_=%s\n",
               env_or("OPENBLAS_CORETYPE", "(unset)"), env_or("OMP_NUM_THREADS", "(unset)"),
               env_or("MALLOC_MMAP_THRESHOLD_", "(unset)"));
  benchmark::AddCustomContext("torch_version", TORCH_VERSION);
  benchmark::AddCustomContext("torch_threads", std::to_string(at::get_num_threads()));
  benchmark::AddCustomContext("blas_libraries", libs.empty() ? "(none mapped)" : libs);
  benchmark::AddCustomContext("openblas_core", ob.present ? ob.core : "(no OpenBLAS)");
  benchmark::AddCustomContext("openblas_config", ob.present ? ob.config : "(no OpenBLAS)");
  benchmark::AddCustomContext("openblas_threads", std::to_string(ob.threads));
  benchmark::AddCustomContext("malloc_mmap_threshold", env_or("MALLOC_MMAP_THRESHOLD_", "(unset)"));
}

// ---------------------------------------------------------------- Strata <-> LibTorch

// Copies between the libraries (the peers' one-time checks that both compute
// the same function): contiguous float data, same shape.
inline torch::Tensor to_torch(const strata::Tensor<float>& t) {
  std::vector<float> v = t.to_vector();
  std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
  return torch::from_blob(v.data(), shape, torch::kFloat32).clone();
}

inline strata::Tensor<float> to_strata(const torch::Tensor& t) {
  torch::Tensor c = t.detach().contiguous();
  strata::Shape shape;
  for (int64_t s : c.sizes()) shape.push_back(s);
  return strata::from_data<float>(c.data_ptr<float>(), shape);
}

inline double max_abs_diff(const strata::Tensor<float>& a, const torch::Tensor& b) {
  return (to_torch(a) - b.detach()).abs().max().item<double>();
}

}  // namespace strata_bench
