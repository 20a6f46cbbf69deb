#pragma once
/// @file
/// distributed::MpiParallel: train::Parallel over an MPI communicator, with
/// DistributedDataParallel averaging the replicated model's gradients. What
/// the GeoLAM trainers get when they run under mpirun.
#include <chrono>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "../train/parallel.hpp"
#include "communicator.hpp"
#include "data_parallel.hpp"

namespace strata::distributed {

template <class T>
class MpiParallel final : public train::Parallel<T> {
 public:
  explicit MpiParallel(const Communicator& comm, DataParallelOptions o = {}) : comm_(comm), o_(o) {}
  train::RunRank rank() const override { return {.rank = comm_.rank(), .size = comm_.size()}; }
  void replicate(nn::Module<T>& module) override {
    ddp_ = std::make_unique<DistributedDataParallel<T>>(module, comm_, o_);
  }
  void backward(const Tensor<T>& loss) override {
    check(ddp_ != nullptr, "MpiParallel::backward: no model was replicated (call replicate() first)");
    const auto t0 = std::chrono::steady_clock::now();
    ddp_->backward(loss);
    backward_seconds_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const SyncStats& s = ddp_->last_sync();
    wait_seconds_ += s.wait_seconds;
    buckets_ += s.buckets;
    started_in_backward_ += s.started_in_backward;
    ++steps_;
  }
  void barrier() override { comm_.barrier(); }
  bool any(bool flag) override { return !comm_.all_agree(!flag); }
  double mean(double v) override {
    comm_.all_reduce(std::span<double>(&v, 1));
    return v / comm_.size();
  }
  std::vector<std::string> all_gather(const std::string& mine) override {
    std::vector<std::string> all;
    for (int root = 0; root < comm_.size(); ++root) {
      std::string s = root == comm_.rank() ? mine : std::string();
      comm_.broadcast(s, root);
      all.push_back(std::move(s));
    }
    return all;
  }
  std::string summary() const override {
    if (steps_ == 0) return {};
    return strata::str(comm_.size(), " ranks; over ", steps_, " steps the gradient all-reduces (", buckets_ / steps_,
                       " buckets a step, ", started_in_backward_, " of ", buckets_,
                       " started while backward ran) kept rank ", comm_.rank(), " waiting ", wait_seconds_,
                       " s after backward, of ", backward_seconds_, " s in backward and the wait");
  }
  /// The replicated model's wrapper (null before replicate()).
  DistributedDataParallel<T>* data_parallel() const { return ddp_.get(); }

 private:
  const Communicator& comm_;
  DataParallelOptions o_;
  std::unique_ptr<DistributedDataParallel<T>> ddp_;
  double backward_seconds_ = 0, wait_seconds_ = 0;
  int64_t buckets_ = 0, started_in_backward_ = 0, steps_ = 0;
};

}  // namespace strata::distributed
