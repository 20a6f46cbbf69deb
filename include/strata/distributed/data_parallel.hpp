#pragma once
/// @file
/// DistributedDataParallel: one replica of a module per rank, each fed its own
/// share of the batch, whose gradients are averaged over the ranks before the
/// optimizer steps, so every replica takes the same step (PyTorch's DDP).
///
/// @code
///   strata::distributed::DistributedDataParallel<float> ddp(net, world);  // rank 0's weights everywhere
///   for (...) {
///     opt.zero_grad();
///     ddp.backward(loss_of(net, my_share_of_the_batch));   // gradients averaged over ranks
///     opt.step();
///   }
/// @endcode
///
/// How the averaging overlaps backward. The trainable parameters are grouped
/// into buckets of about `bucket_bytes` in reverse registration order (the
/// order backward reaches them). Each parameter's post-accumulate hook copies
/// its gradient into its bucket; the bucket whose last gradient arrives
/// starts its MPI_Iallreduce then, while backward goes on with the layers
/// before it. Buckets start in index order on every rank (MPI matches
/// collectives by order); the hooks also test the running ones, since Open MPI
/// progresses a non-blocking collective only inside MPI calls.
/// finish_gradient_sync() (called by backward()) waits for all of them.
///
/// Parameters without a gradient. A frozen parameter (requires_grad false
/// when the wrapper is built) is in no bucket. A trainable one whose hook did
/// not fire this step (not used by this rank's forward) contributes zeros:
/// its bucket is started by finish_gradient_sync(), so no bucket waits
/// forever. One that no rank used keeps no gradient (the optimizer skips it,
/// as it would on one process); one that some ranks used gets the average
/// over all ranks, the others counting zero.
///
/// Determinism. The gradient each rank computes is the same bits whatever its
/// thread count. With 2 ranks each element's sum is one addition, so the
/// average is the same bits on every run and for every bucket size. With
/// more ranks MPI chooses the summation order: Open MPI's default rules give
/// the same order for the same rank count and message sizes, but a different
/// bucket size may round differently (within float rounding of the sum).
///
/// no_sync(): inside its scope backward only accumulates gradients locally;
/// the first backward after it averages the accumulated sum (gradient
/// accumulation over micro-batches), a parameter's sum included when only an
/// earlier micro-batch used it.
///
/// The hooks are always armed: any other backward pass that reaches the
/// replicated parameters (an evaluation's, a second loss's) must run on every
/// rank and be finished like a training pass, or run inside no_sync() with
/// the gradients zeroed after. Buffers are broadcast at construction only
/// (running statistics then drift apart between ranks; rank 0's are saved).
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "../nn/module.hpp"
#include "communicator.hpp"

namespace strata::distributed {

/// Options of DistributedDataParallel.
struct DataParallelOptions {
  /// Bytes of gradient per all-reduce (PyTorch's bucket_cap_mb, 25 MiB by default).
  int64_t bucket_bytes = int64_t{25} << 20;
  /// Broadcast rank 0's buffers with its parameters at construction.
  bool broadcast_buffers = true;
};

/// What the last gradient synchronization did.
struct SyncStats {
  int64_t buckets = 0;              ///< all-reduces of the step
  int64_t started_in_backward = 0;  ///< of them, started by a hook while backward ran
  double wait_seconds = 0;          ///< spent in finish_gradient_sync() waiting for them
};

template <class T>
class DistributedDataParallel {
  static_assert(std::is_floating_point_v<T>, "DistributedDataParallel: float or double parameters");

 public:
  /// Broadcasts rank 0's parameters (and buffers) to every rank, after
  /// checking that every rank has the same parameter names and shapes (a
  /// DistributedError names the first difference, on every rank), and
  /// registers the gradient hooks. Freeze what stays frozen before this.
  DistributedDataParallel(nn::Module<T>& module, const Communicator& comm, DataParallelOptions o = {})
      : module_(module), comm_(comm), o_(o) {
    check<ValueError>(o_.bucket_bytes > 0, "DistributedDataParallel: bucket_bytes must be positive");
    check_same_structure();
    broadcast_state();
    build_buckets();
  }
  DistributedDataParallel(const DistributedDataParallel&) = delete;
  DistributedDataParallel& operator=(const DistributedDataParallel&) = delete;
  ~DistributedDataParallel() {
    for (Slot& s : slots_) s.param.remove_post_accumulate_grad_hook(s.hook);
    // All-reduces still in flight write into the buckets about to be freed:
    // a backward pass failed part way on this rank, and the ranks no longer
    // agree on the order of collectives, so the job cannot go on.
    for (Bucket& b : buckets_)
      if (b.request.active()) {
        std::fprintf(stderr, "rank %d: DistributedDataParallel destroyed with gradient all-reduces in flight (a "
                     "backward pass failed part way); ending the job\n", comm_.rank());
        Environment::abort(1);
      }
  }

  nn::Module<T>& module() const { return module_; }
  const Communicator& communicator() const { return comm_; }
  /// The number of buckets and, for each, its parameters' names (in the order they are filled).
  std::vector<std::vector<std::string>> bucket_names() const {
    std::vector<std::vector<std::string>> out(buckets_.size());
    for (const Slot& s : slots_) out[static_cast<std::size_t>(s.bucket)].push_back(s.name);
    return out;
  }

  /// loss.backward(), then finish_gradient_sync() (unless inside no_sync()).
  void backward(const Tensor<T>& loss) {
    loss.backward();
    if (!no_sync_) finish_gradient_sync();
  }

  /// Starts the buckets not started yet (their missing gradients as zeros),
  /// waits for every bucket and sets each parameter's gradient to the
  /// average over ranks. Every rank must call it once per synchronized
  /// backward pass (backward() does).
  void finish_gradient_sync() {
    for (Slot& s : slots_)
      if (!s.ready) {
        Bucket& b = buckets_[static_cast<std::size_t>(s.bucket)];
        if (s.accumulated) {  // a gradient from the no_sync passes before this one, not this pass's
          const Tensor<T> g = s.param.grad().contiguous();
          std::memcpy(b.data.data() + s.offset, g.data(), static_cast<std::size_t>(s.numel) * sizeof(T));
          s.used = 1;
        } else {
          std::fill_n(b.data.begin() + s.offset, s.numel, T(0));
          s.used = 0;
        }
        --b.pending;
      }
    const int64_t before = next_start_;
    start_ready_buckets();
    stats_.started_in_backward = before;
    // Which parameters some rank used: after the buckets, in the same order on every rank.
    std::vector<int32_t> used(slots_.size());
    for (std::size_t i = 0; i < slots_.size(); ++i) used[i] = slots_[i].used;
    if (!used.empty()) comm_.all_reduce(std::span<int32_t>(used), ReduceOp::max);
    const auto t0 = std::chrono::steady_clock::now();
    for (Bucket& b : buckets_) b.request.wait();
    stats_.wait_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    stats_.buckets = static_cast<int64_t>(buckets_.size());
    const T scale = T(1) / static_cast<T>(comm_.size());
    for (std::size_t i = 0; i < slots_.size(); ++i) {
      Slot& s = slots_[i];
      if (used[i]) {
        const T* avg = buckets_[static_cast<std::size_t>(s.bucket)].data.data() + s.offset;
        Tensor<T> g(s.param.shape());
        for (int64_t k = 0; k < s.numel; ++k) g.data()[k] = avg[k] * scale;
        s.param.set_grad(g);
      }
      s.ready = false;
      s.accumulated = false;
      s.used = 1;
    }
    for (Bucket& b : buckets_) b.pending = b.slots;
    next_start_ = 0;
  }

  /// Inside the returned guard's scope, backward accumulates gradients on
  /// each rank without averaging them; the next synchronized backward
  /// averages the sum.
  class NoSync {
   public:
    explicit NoSync(DistributedDataParallel& d) : d_(&d) {
      check(!d.no_sync_, "DistributedDataParallel::no_sync: already inside a no_sync scope");
      d.no_sync_ = true;
    }
    NoSync(NoSync&& o) noexcept : d_(std::exchange(o.d_, nullptr)) {}
    NoSync(const NoSync&) = delete;
    NoSync& operator=(const NoSync&) = delete;
    NoSync& operator=(NoSync&&) = delete;
    ~NoSync() {
      if (d_) d_->no_sync_ = false;
    }

   private:
    DistributedDataParallel* d_;
  };
  [[nodiscard]] NoSync no_sync() { return NoSync(*this); }

  /// What the last finish_gradient_sync() did.
  const SyncStats& last_sync() const { return stats_; }

 private:
  struct Slot {
    std::string name;
    Tensor<T> param;
    int64_t bucket = 0, offset = 0, numel = 0;
    int64_t hook = -1;
    bool ready = false;
    bool accumulated = false;  // took a gradient inside no_sync() since the last average
    int32_t used = 1;
  };
  struct Bucket {
    std::vector<T> data;
    int64_t slots = 0, pending = 0;
    Request request;
  };

  // "name [shape]" per parameter and buffer, rank 0's compared on every rank.
  void check_same_structure() const {
    // Everything the buckets' layout depends on: names, shapes, which take a
    // gradient, the element type and the options.
    std::string mine = strata::str("element bytes ", sizeof(T), ", bucket_bytes ", o_.bucket_bytes,
                                   ", broadcast_buffers ", o_.broadcast_buffers, "\n");
    auto add = [&](const char* kind, const nn::NamedTensors<T>& named) {
      for (const auto& [name, t] : named)
        mine += strata::str(kind, " '", name, "' ", t.shape(), t.requires_grad() ? " trainable" : "",
                            t.is_contiguous() ? "" : " not contiguous", "\n");
    };
    add("parameter", module_.named_parameters());
    add("buffer", module_.named_buffers());
    std::string root = mine;
    comm_.broadcast(root, 0);
    std::string why;
    if (root != mine) {
      auto lines = [](const std::string& s) {
        std::vector<std::string> out;
        std::size_t at = 0;
        for (std::size_t nl; (nl = s.find('\n', at)) != std::string::npos; at = nl + 1) out.push_back(s.substr(at, nl - at));
        return out;
      };
      const std::vector<std::string> a = lines(root), b = lines(mine);
      std::size_t i = 0;
      while (i < a.size() && i < b.size() && a[i] == b[i]) ++i;
      why = strata::str("rank ", comm_.rank(), " has ", i < b.size() ? b[i] : std::string("nothing more"),
                        " where rank 0 has ", i < a.size() ? a[i] : std::string("nothing more"));
    }
    if (!comm_.all_agree(why.empty()))
      throw DistributedError(strata::str("DistributedDataParallel: the ranks' modules differ",
                                         why.empty() ? std::string(" (see the other ranks' errors)") : ": " + why));
  }

  void broadcast_state() const {
    auto send = [&](const nn::NamedTensors<T>& named) {
      for (const auto& [name, t] : named) {
        check(t.is_contiguous(), "DistributedDataParallel: '", name, "' is not contiguous");  // the same on every rank
        comm_.broadcast(std::span<T>(t.data(), static_cast<std::size_t>(t.numel())), 0);
      }
    };
    send(module_.named_parameters());
    if (o_.broadcast_buffers) send(module_.named_buffers());
  }

  void build_buckets() {
    nn::NamedTensors<T> named = module_.named_parameters();
    std::reverse(named.begin(), named.end());  // backward reaches the last registered first
    int64_t bytes = 0;
    for (auto& [name, p] : named) {
      if (!p.requires_grad()) continue;
      const int64_t b = p.numel() * static_cast<int64_t>(sizeof(T));
      if (buckets_.empty() || (bytes > 0 && bytes + b > o_.bucket_bytes)) {
        buckets_.emplace_back();
        bytes = 0;
      }
      Bucket& bucket = buckets_.back();
      Slot s;
      s.name = name;
      s.param = p;
      s.bucket = static_cast<int64_t>(buckets_.size()) - 1;
      s.offset = static_cast<int64_t>(bucket.data.size());
      s.numel = p.numel();
      bucket.data.resize(bucket.data.size() + static_cast<std::size_t>(p.numel()));
      ++bucket.slots;
      bytes += b;
      slots_.push_back(std::move(s));
    }
    for (Bucket& b : buckets_) b.pending = b.slots;
    for (std::size_t i = 0; i < slots_.size(); ++i)
      slots_[i].hook = slots_[i].param.register_post_accumulate_grad_hook([this, i](const Tensor<T>&) { ready(i); });
  }

  // A parameter's gradient is complete for this backward pass.
  void ready(std::size_t i) {
    Slot& s = slots_[i];
    if (no_sync_) {
      s.accumulated = true;
      return;
    }
    check(!s.ready, "DistributedDataParallel: '", s.name, "' received a second gradient before its first was "
          "averaged: call finish_gradient_sync() (or use ddp.backward()) after each backward pass");
    s.ready = true;
    s.used = 1;
    Bucket& b = buckets_[static_cast<std::size_t>(s.bucket)];
    const Tensor<T> g = s.param.grad().contiguous();
    std::memcpy(b.data.data() + s.offset, g.data(), static_cast<std::size_t>(s.numel) * sizeof(T));
    if (--b.pending == 0) start_ready_buckets();
    for (int64_t k = 0; k < next_start_; ++k) buckets_[static_cast<std::size_t>(k)].request.test();
  }

  // Starts, in index order, every bucket whose gradients are all in.
  void start_ready_buckets() {
    while (next_start_ < static_cast<int64_t>(buckets_.size()) &&
           buckets_[static_cast<std::size_t>(next_start_)].pending == 0) {
      Bucket& b = buckets_[static_cast<std::size_t>(next_start_)];
      b.request = comm_.iall_reduce(std::span<T>(b.data));
      ++next_start_;
    }
  }

  nn::Module<T>& module_;
  const Communicator& comm_;
  DataParallelOptions o_;
  std::vector<Slot> slots_;
  std::vector<Bucket> buckets_;
  int64_t next_start_ = 0;
  bool no_sync_ = false;
  SyncStats stats_;
};

}  // namespace strata::distributed
