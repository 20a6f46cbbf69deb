#pragma once
// The region-assignment operator of eq. (geometry_tokens): a sparse matrix
// S [R, Q] with S[j, q] = 1 when query q lies in region j, so that for a
// batch x [B, Q, C] the region sums are S·x [B, R, C] (strata::sparse_mm,
// one CHOLMOD product for the whole batch).
//
// Regions are an Rh x Rw grid over the image of frame t, row-major
// (j = row·Rw + col), and a query belongs to the region its position
// query_uv falls in: col = ⌊u·Rw⌋, row = ⌊v·Rh⌋ (u = 1 or v = 1 go to the last
// one). Assigning by position, not by grid index, keeps pooling correct for
// any query layout and any query order. For an H x W grid of cell centres
// it maps cell (r, c) to region (⌊(r+½)·Rh/H⌋, ⌊(c+½)·Rw/W⌋): the region
// holding the cell's centre (⌊r·Rh/H⌋ when Rh divides H).
//
// S depends only on (query_uv, Rh, Rw): region_pooling() builds it once and
// keeps the last few in a small cache shared by all threads.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <list>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/ops/tensor_ops.hpp>
#include <strata/sparse.hpp>

namespace geolam {

class RegionPooling {
 public:
  // query_uv: [Q, 2] in [0, 1] -> S [regions_h·regions_w, Q]
  RegionPooling(const strata::Tensor<float>& query_uv, int64_t regions_h, int64_t regions_w)
      : regions_h_(regions_h), regions_w_(regions_w) {
    if (regions_h < 1 || regions_w < 1)
      throw std::invalid_argument(strata::str("RegionPooling: the region grid is ", regions_h, "x", regions_w,
                                                      "; both must be positive"));
    if (!query_uv.defined() || query_uv.ndim() != 2 || query_uv.shape()[1] != 2)
      throw std::invalid_argument(strata::str(
          "RegionPooling: query_uv must be [Q, 2], got ", query_uv.defined() ? query_uv.shape().str() : "undefined"));
    const std::vector<float> uv = query_uv.contiguous().to_vector();
    const int64_t Q = query_uv.shape()[0];
    region_of_.resize(static_cast<std::size_t>(Q));
    count_.assign(static_cast<std::size_t>(regions()), 0);
    std::vector<strata::Triplet> entries(static_cast<std::size_t>(Q));
    for (int64_t q = 0; q < Q; ++q) {
      const double u = uv[static_cast<std::size_t>(2 * q)], v = uv[static_cast<std::size_t>(2 * q + 1)];
      if (!(u >= 0 && u <= 1 && v >= 0 && v <= 1))
        throw std::invalid_argument(strata::str("RegionPooling: query ", q, " is at (", u, ", ", v,
                                                        "), outside the image [0,1]^2"));
      const int64_t col = std::min<int64_t>(regions_w - 1, static_cast<int64_t>(std::floor(u * double(regions_w))));
      const int64_t row = std::min<int64_t>(regions_h - 1, static_cast<int64_t>(std::floor(v * double(regions_h))));
      const int64_t j = row * regions_w + col;
      region_of_[static_cast<std::size_t>(q)] = j;
      ++count_[static_cast<std::size_t>(j)];
      entries[static_cast<std::size_t>(q)] = {j, q, 1.0};
    }
    s_ = strata::SparseMatrix::from_triplets(regions(), Q, entries);
  }

  int64_t regions_h() const { return regions_h_; }
  int64_t regions_w() const { return regions_w_; }
  int64_t regions() const { return regions_h_ * regions_w_; }
  int64_t queries() const { return s_.cols(); }
  const strata::SparseMatrix& matrix() const { return s_; }
  int64_t region_of(int64_t query) const { return region_of_.at(static_cast<std::size_t>(query)); }
  // How many queries lie in region j (0 means the region can never be valid).
  int64_t queries_in(int64_t region) const { return count_.at(static_cast<std::size_t>(region)); }

  // x: [B, Q, C] or [Q, C] -> per-region sums [B, R, C] or [R, C]
  template <class T>
  strata::Tensor<T> sum(const strata::Tensor<T>& x) const {
    return strata::sparse_mm(s_, x);
  }

 private:
  int64_t regions_h_, regions_w_;
  std::vector<int64_t> region_of_, count_;
  strata::SparseMatrix s_;
};

// The RegionPooling of (query_uv, regions_h, regions_w), built on first use
// and shared afterwards (thread-safe; the last 8 layouts are kept).
inline std::shared_ptr<const RegionPooling> region_pooling(const strata::Tensor<float>& query_uv, int64_t regions_h,
                                                           int64_t regions_w) {
  struct Entry {
    int64_t rh, rw;
    std::vector<float> uv;
    std::shared_ptr<const RegionPooling> pooling;
  };
  static std::mutex mutex;
  static std::list<Entry> cache;  // most recently used first
  constexpr std::size_t kKeep = 8;
  std::vector<float> uv = query_uv.defined() ? query_uv.contiguous().to_vector() : std::vector<float>{};
  auto same = [&](const Entry& e) {
    return e.rh == regions_h && e.rw == regions_w && e.uv.size() == uv.size() &&
           (uv.empty() || std::memcmp(e.uv.data(), uv.data(), uv.size() * sizeof(float)) == 0);
  };
  {
    std::lock_guard<std::mutex> lock(mutex);
    for (auto it = cache.begin(); it != cache.end(); ++it)
      if (same(*it)) {
        cache.splice(cache.begin(), cache, it);
        return cache.front().pooling;
      }
  }
  // Built outside the lock: two threads may both build a new layout; one copy wins the cache.
  auto built = std::make_shared<const RegionPooling>(query_uv, regions_h, regions_w);
  std::lock_guard<std::mutex> lock(mutex);
  cache.push_front({regions_h, regions_w, std::move(uv), built});
  if (cache.size() > kKeep) cache.pop_back();
  return built;
}

}  // namespace geolam
