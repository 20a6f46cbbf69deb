// The caching allocator: reuse, statistics, and that AddressSanitizer still
// sees out-of-bounds writes into tensor memory.
#include <gtest/gtest.h>

#include <strata/strata.hpp>

using namespace strata;

TEST(Allocator, ReusesFreedBlocks) {
  if (CachingAllocator::kBypassCache) GTEST_SKIP() << "the cache is bypassed under AddressSanitizer";
  empty_cache();
  void* first;
  {
    Tensor<float> a({1024, 1024});
    first = a.data();
  }
  auto before = memory_stats();
  EXPECT_GE(before.cached_bytes, 4u << 20);
  {
    Tensor<float> b({1024, 1024});
    EXPECT_EQ(b.data(), first);  // same block back, no page faults
  }
  auto after = memory_stats();
  EXPECT_EQ(after.os_allocations, before.os_allocations);
  EXPECT_EQ(after.cache_hits, before.cache_hits + 1);
  empty_cache();
  EXPECT_EQ(memory_stats().cached_bytes, 0u);
}

TEST(Allocator, TracksCurrentAndPeakBytes) {
  reset_peak_memory();
  auto base = memory_stats().current_bytes;
  {
    Tensor<double> a({1000, 100});
    EXPECT_GE(memory_stats().current_bytes, base + 800000);
    { Tensor<double> b({1000, 100}); }
  }
  auto s = memory_stats();
  EXPECT_EQ(s.current_bytes, base);
  EXPECT_GE(s.peak_bytes, base + 1600000);
}

TEST(Allocator, RoundingBoundsWaste) {
  if (CachingAllocator::kBypassCache) GTEST_SKIP() << "exact sizes under AddressSanitizer";
  for (std::size_t n : {1u, 63u, 64u, 4097u, 100000u, 1u << 20, (1u << 20) + 1}) {
    std::size_t r = CachingAllocator::round(n);
    EXPECT_GE(r, n);
    EXPECT_LE(static_cast<double>(r), std::max<double>(64.0, 1.125 * static_cast<double>(n) + 64));
  }
}

#if STRATA_ASAN
TEST(AllocatorDeathTest, OutOfBoundsWriteIsCaughtUnderAsan) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_DEATH(
      {
        Tensor<float> t({10});
        volatile float* p = t.data();
        p[10] = 1.0f;  // one past the end
      },
      "heap-buffer-overflow");
}
#else
TEST(AllocatorDeathTest, OutOfBoundsWriteIsCaughtUnderAsan) {
  GTEST_SKIP() << "needs an AddressSanitizer build (the CI sanitizer pass runs it)";
}
#endif
