#pragma once
/// @file
/// Storage: a ref-counted buffer shared by a tensor and all its views, with the
/// version counter autograd uses to detect in-place writes to saved tensors.
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>

#include "allocator.hpp"

namespace strata {

/// A buffer shared by a tensor and all its views, with the version counter of its in-place writes.
class Storage {
 public:
  /// Owned, 64-byte aligned, uninitialized.
  explicit Storage(std::size_t nbytes) : nbytes_(nbytes), data_(CachingAllocator::instance().allocate(nbytes)) {}
  /// Borrowed memory (an mmap, a caller's buffer); `release` runs when the last view dies.
  Storage(void* data, std::size_t nbytes, std::function<void(void*)> release)
      : nbytes_(nbytes), data_(data), release_(std::move(release)) {}
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  /// Runs `release` on borrowed memory, or hands an owned block back to the allocator.
  ~Storage() {
    if (release_) release_(data_);
    else CachingAllocator::instance().deallocate(data_, nbytes_);
  }

  /// Start of the buffer.
  void* data() const { return data_; }
  /// Size of the buffer, in bytes.
  std::size_t nbytes() const { return nbytes_; }
  /// The number of in-place writes so far.
  uint64_t version() const { return version_.load(std::memory_order_relaxed); }
  /// Counts one in-place write.
  void bump_version() { version_.fetch_add(1, std::memory_order_relaxed); }

 private:
  std::size_t nbytes_;
  void* data_;
  std::function<void(void*)> release_;
  std::atomic<uint64_t> version_{0};
};

}  // namespace strata
