#pragma once
/// @file
/// A seeded, deterministic data loader over the index range [0, n):
/// per-epoch shuffling, batching, sharding by rank, and prefetching on a
/// background thread.
///
/// @code
///   strata::train::Sampler s(n, {.batch_size = 32, .seed = 7, .rank = r, .world_size = w});
///   strata::train::Prefetcher<Batch> loader(s, make_batch, /*depth=*/4);
///   for (int64_t step = 0; step < steps; ++step) { Batch b = loader.next(); ... }
///   save(loader.state());  ...  loader.set_state(saved);  // resume
/// @endcode
///
/// Epoch e's order is a pure function of (seed, e): a Fisher-Yates shuffle
/// driven by Generator(seed ^ mix(e)), the same on every rank. Rank r takes
/// the r-th of world_size equal contiguous slices of that permutation; the
/// n % world_size indices left over are skipped that epoch (they fall
/// elsewhere in other epochs), so every rank runs the same number of steps.
/// The batches a Prefetcher hands out are exactly Sampler's, whatever its
/// depth: prefetching changes when a batch is made, never which.
#include <algorithm>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <numeric>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "../core/generator.hpp"

namespace strata::train {

struct LoaderOptions {
  int64_t batch_size = 1;
  bool shuffle = true;
  bool drop_last = false;  // drop a last batch smaller than batch_size
  uint64_t seed = 0;
  int64_t rank = 0;
  int64_t world_size = 1;
};

/// Where a loader is: the next batch is batch `position` of epoch `epoch`.
struct LoaderState {
  int64_t epoch = 0;
  int64_t position = 0;
  bool operator==(const LoaderState&) const = default;
};

namespace detail {
inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
}  // namespace detail

class Sampler {
 public:
  Sampler(int64_t n, LoaderOptions o) : n_(n), o_(o) {
    check<ValueError>(n >= 0, "Sampler: n must be >= 0, got ", n);
    check<ValueError>(o.batch_size > 0, "Sampler: batch_size must be positive, got ", o.batch_size);
    check<ValueError>(o.world_size > 0 && o.rank >= 0 && o.rank < o.world_size, "Sampler: rank ", o.rank,
                      " is not in [0, world_size=", o.world_size, ")");
  }

  int64_t size() const { return n_; }
  const LoaderOptions& options() const { return o_; }
  /// Indices this rank sees per epoch.
  int64_t shard_size() const { return n_ / o_.world_size; }
  int64_t batches_per_epoch() const {
    const int64_t m = shard_size();
    return o_.drop_last ? m / o_.batch_size : (m + o_.batch_size - 1) / o_.batch_size;
  }

  /// The whole epoch's order (identical on every rank).
  std::vector<int64_t> permutation(int64_t epoch) const {
    std::vector<int64_t> p(static_cast<std::size_t>(n_));
    std::iota(p.begin(), p.end(), int64_t{0});
    if (!o_.shuffle || n_ < 2) return p;
    Generator g(o_.seed ^ detail::splitmix64(static_cast<uint64_t>(epoch)));
    const uint64_t base = g.reserve(static_cast<uint64_t>(n_));
    for (int64_t i = n_ - 1; i > 0; --i) {
      // j uniform in [0, i]; 53 random bits make the bias negligible for any real n.
      const double u = g.uniform_at(base, static_cast<uint64_t>(n_ - 1 - i));
      auto j = static_cast<int64_t>(u * static_cast<double>(i + 1));
      if (j > i) j = i;
      std::swap(p[static_cast<std::size_t>(i)], p[static_cast<std::size_t>(j)]);
    }
    return p;
  }
  /// This rank's slice of the epoch.
  std::vector<int64_t> shard(int64_t epoch) const {
    std::vector<int64_t> p = permutation(epoch);
    const int64_t m = shard_size();
    auto first = p.begin() + static_cast<std::ptrdiff_t>(o_.rank * m);
    return std::vector<int64_t>(first, first + static_cast<std::ptrdiff_t>(m));
  }
  std::vector<int64_t> batch(int64_t epoch, int64_t b) const { return slice(shard(epoch), b); }

  /// Cursor use: the next batch's indices, advancing across epochs.
  std::vector<int64_t> next() {
    check<ValueError>(batches_per_epoch() > 0, "Sampler: no batches per epoch (", shard_size(),
                      " indices per rank, batch_size ", o_.batch_size, o_.drop_last ? ", drop_last" : "", ")");
    if (state_.position >= batches_per_epoch()) state_ = {state_.epoch + 1, 0};
    if (cached_epoch_ != state_.epoch) {
      cache_ = shard(state_.epoch);
      cached_epoch_ = state_.epoch;
    }
    std::vector<int64_t> out = slice(cache_, state_.position);
    ++state_.position;
    if (state_.position == batches_per_epoch()) state_ = {state_.epoch + 1, 0};
    return out;
  }
  LoaderState state() const { return state_; }
  void set_state(LoaderState s) {
    check<ValueError>(s.epoch >= 0 && s.position >= 0 && s.position <= batches_per_epoch(),
                      "Sampler: state (epoch ", s.epoch, ", position ", s.position,
                      ") is out of range for ", batches_per_epoch(), " batches per epoch");
    state_ = s;
  }

 private:
  std::vector<int64_t> slice(const std::vector<int64_t>& shard, int64_t b) const {
    check<ValueError>(b >= 0 && b < batches_per_epoch(), "Sampler: batch ", b, " is out of range for ",
                      batches_per_epoch(), " batches per epoch");
    const int64_t lo = b * o_.batch_size, hi = std::min(lo + o_.batch_size, static_cast<int64_t>(shard.size()));
    return std::vector<int64_t>(shard.begin() + static_cast<std::ptrdiff_t>(lo),
                                shard.begin() + static_cast<std::ptrdiff_t>(hi));
  }

  int64_t n_;
  LoaderOptions o_;
  LoaderState state_;
  int64_t cached_epoch_ = -1;
  std::vector<int64_t> cache_;
};

/// Makes the sampler's batches with make_batch(indices), up to `depth` ahead on
/// a background thread (depth 0: on the caller's thread, at next()). An
/// exception from make_batch is rethrown by the next() that would have
/// returned that batch, and by every next() after it until set_state().
template <class Batch>
class Prefetcher {
 public:
  using MakeBatch = std::function<Batch(const std::vector<int64_t>&)>;

  Prefetcher(Sampler sampler, MakeBatch make_batch, int64_t depth = 2)
      : sampler_(std::move(sampler)), make_(std::move(make_batch)), depth_(depth) {
    check<ValueError>(static_cast<bool>(make_), "Prefetcher: make_batch is empty");
    check<ValueError>(depth >= 0, "Prefetcher: depth must be >= 0, got ", depth);
    check<ValueError>(sampler_.batches_per_epoch() > 0, "Prefetcher: the sampler yields no batches");
    consumer_ = sampler_.state();
    start();
  }
  Prefetcher(const Prefetcher&) = delete;
  Prefetcher& operator=(const Prefetcher&) = delete;
  ~Prefetcher() { stop(); }

  Batch next() {
    if (depth_ == 0) {
      if (error_) std::rethrow_exception(error_);
      const LoaderState before = sampler_.state();
      auto idx = sampler_.next();
      try {
        Batch b = make_(idx);
        consumer_ = sampler_.state();
        return b;
      } catch (...) {
        sampler_.set_state(before);  // the batch was not made, so not consumed
        error_ = std::current_exception();
        throw;
      }
    }
    std::unique_lock<std::mutex> lock(mu_);
    ready_.wait(lock, [&] { return !queue_.empty(); });
    Item item = std::move(queue_.front());
    queue_.pop_front();
    if (item.error) {
      queue_.push_front(Item{std::nullopt, item.error, item.after});  // keep failing, as the batch stays unmade
      std::rethrow_exception(item.error);
    }
    consumer_ = item.after;
    space_.notify_one();
    return std::move(*item.batch);
  }

  /// The position after the last batch next() returned: save it to resume.
  LoaderState state() const { return consumer_; }
  /// Restarts from a saved state (drops prefetched batches and a pending error).
  void set_state(LoaderState s) {
    stop();
    sampler_.set_state(s);
    consumer_ = sampler_.state();
    error_ = nullptr;
    start();
  }
  int64_t depth() const { return depth_; }

 private:
  struct Item {
    std::optional<Batch> batch;
    std::exception_ptr error;
    LoaderState after;
  };

  void start() {
    if (depth_ == 0) return;
    stopping_ = false;
    queue_.clear();
    Sampler s = sampler_;
    s.set_state(consumer_);
    worker_ = std::thread([this, s]() mutable { run(std::move(s)); });
  }
  void stop() {
    if (!worker_.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    space_.notify_all();
    worker_.join();
    queue_.clear();
  }
  // The worker walks its own copy of the sampler, so the order is the sampler's.
  void run(Sampler s) {
    while (true) {
      {
        std::unique_lock<std::mutex> lock(mu_);
        space_.wait(lock, [&] { return stopping_ || static_cast<int64_t>(queue_.size()) < depth_; });
        if (stopping_) return;
      }
      Item item;
      try {
        item.batch.emplace(make_(s.next()));
      } catch (...) {
        item.error = std::current_exception();
      }
      item.after = s.state();
      const bool failed = item.error != nullptr;
      {
        std::lock_guard<std::mutex> lock(mu_);
        queue_.push_back(std::move(item));
      }
      ready_.notify_one();
      if (failed) return;
    }
  }

  Sampler sampler_;  // depth 0: the cursor; else the start state of the worker
  MakeBatch make_;
  int64_t depth_;
  LoaderState consumer_;
  std::exception_ptr error_;  // depth 0 only

  std::mutex mu_;
  std::condition_variable ready_, space_;
  std::deque<Item> queue_;
  bool stopping_ = false;
  std::thread worker_;
};

}  // namespace strata::train
