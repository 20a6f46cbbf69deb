#pragma once
/// @file
/// Caching allocator. A training step allocates the same sizes every step;
/// handing back cached blocks avoids the OS and, above all, first-touch page
/// faults (about 10 µs per fresh 4 KiB page on our machines). Blocks are
/// 64-byte aligned and binned by a rounded size.
///
/// Under AddressSanitizer the cache is bypassed: every tensor gets an exact-size
/// allocation of its own, so an out-of-bounds access is reported, not hidden in
/// a larger cached block.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <mutex>
#include <new>
#include <unordered_map>
#include <vector>

/// @def STRATA_ASAN
/// 1 when compiled with AddressSanitizer (GCC's or Clang's flag), else 0; the cache is bypassed then.
#if defined(__SANITIZE_ADDRESS__)
#define STRATA_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define STRATA_ASAN 1
#endif
#endif
#ifndef STRATA_ASAN
#define STRATA_ASAN 0
#endif

namespace strata {

/// The caching allocator's counters (memory_stats()).
struct AllocatorStats {
  /// Bytes handed out to tensors now.
  std::size_t current_bytes = 0;  // handed out to tensors now
  /// The most current_bytes has been since the last reset_peak_memory().
  std::size_t peak_bytes = 0;     // max of current_bytes since the last reset
  /// Bytes held in the cache, free for reuse.
  std::size_t cached_bytes = 0;   // held in the cache, free for reuse
  /// Allocations that went to the OS.
  std::size_t os_allocations = 0; // calls that went to the OS
  /// Allocations served from the cache.
  std::size_t cache_hits = 0;     // allocations served from the cache
};

/// The process-wide allocator of every Storage that owns its memory: aligned blocks, cached by rounded size.
class CachingAllocator {
 public:
  /// Alignment of every block, in bytes.
  static constexpr std::size_t kAlignment = 64;
  /// True under AddressSanitizer: every block then comes from the OS at its exact size and goes back to it.
  static constexpr bool kBypassCache = STRATA_ASAN != 0;

  /// The one allocator, never destroyed (storage may outlive other statics).
  static CachingAllocator& instance() {
    static CachingAllocator* a = new CachingAllocator;  // never destroyed: storage may outlive statics
    return *a;
  }

  /// Returns a block of at least `bytes` (the rounded size is stored by the caller).
  void* allocate(std::size_t bytes) {
    std::size_t size = round(bytes);
    std::lock_guard<std::mutex> lock(mu_);
    void* p = nullptr;
    if (!kBypassCache) {
      auto it = free_.find(size);
      if (it != free_.end() && !it->second.empty()) {
        p = it->second.back();
        it->second.pop_back();
        stats_.cached_bytes -= size;
        ++stats_.cache_hits;
      }
    }
    if (!p) {
      if (posix_memalign(&p, kAlignment, size == 0 ? kAlignment : size) != 0) throw std::bad_alloc();
      ++stats_.os_allocations;
    }
    stats_.current_bytes += size;
    if (stats_.current_bytes > stats_.peak_bytes) stats_.peak_bytes = stats_.current_bytes;
    return p;
  }

  /// Takes back a block that allocate() gave for `bytes`, into the cache (to the OS under AddressSanitizer).
  void deallocate(void* p, std::size_t bytes) noexcept {
    std::size_t size = round(bytes);
    std::lock_guard<std::mutex> lock(mu_);
    stats_.current_bytes -= size;
    if (kBypassCache) {
      std::free(p);
      return;
    }
    try {
      free_[size].push_back(p);
      stats_.cached_bytes += size;
    } catch (...) {  // out of memory for the bookkeeping: give the block back instead
      std::free(p);
    }
  }

  /// Returns every cached block to the OS.
  void empty_cache() {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& [size, blocks] : free_)
      for (void* p : blocks) std::free(p);
    free_.clear();
    stats_.cached_bytes = 0;
  }

  /// A snapshot of the counters.
  AllocatorStats stats() const {
    std::lock_guard<std::mutex> lock(mu_);
    return stats_;
  }
  /// Restarts the peak from the current usage.
  void reset_peak() {
    std::lock_guard<std::mutex> lock(mu_);
    stats_.peak_bytes = stats_.current_bytes;
  }

  /// Small blocks round to 64 bytes, larger ones to 1/8 of their power of two,
  /// which bounds waste at 12.5 % while keeping the number of bins small.
  static std::size_t round(std::size_t bytes) {
    if (kBypassCache) return bytes;
    if (bytes <= 4096) return (bytes + 63) & ~std::size_t{63};
    std::size_t p = 1;
    while (p * 2 <= bytes) p <<= 1;  // largest power of two <= bytes
    std::size_t step = p / 8;
    return (bytes + step - 1) / step * step;
  }

 private:
  CachingAllocator() = default;
  mutable std::mutex mu_;
  std::unordered_map<std::size_t, std::vector<void*>> free_;
  AllocatorStats stats_;
};

/// The caching allocator's counters.
inline AllocatorStats memory_stats() { return CachingAllocator::instance().stats(); }
/// Returns every cached block to the OS.
inline void empty_cache() { CachingAllocator::instance().empty_cache(); }
/// Restarts the allocator's peak from the current usage (PyTorch's reset_peak_memory_stats()).
inline void reset_peak_memory() { CachingAllocator::instance().reset_peak(); }

}  // namespace strata
