#pragma once
/// @file
/// train::Parallel: how a trainer runs as one rank of a data-parallel job
/// without knowing how the ranks talk. strata/distributed implements it over
/// MPI (distributed::MpiParallel); a trainer given none runs alone. This
/// header needs no MPI, so a trainer written against it builds everywhere.
///
/// What a trainer does with one (`p` may be null):
/// @code
///   strata::train::LoopOptions lo{...};
///   strata::train::use_ranks(lo, p);          // rank 0 writes; all stop together; wait for checkpoints
///   if (p) p->replicate(model);               // rank 0's weights everywhere
///   Sampler s(n, {.batch_size = b, .rank = lo.rank.rank, .world_size = lo.rank.size});   // b per rank
///   ... in the step: p ? p->backward(loss) : loss.backward();   // gradients averaged over ranks
/// @endcode
#include <memory>
#include <string>
#include <vector>

#include "../nn/module.hpp"
#include "loop.hpp"

namespace strata::train {

template <class T>
class Parallel {
 public:
  virtual ~Parallel() = default;
  /// This process's place in the job.
  virtual RunRank rank() const = 0;
  /// Makes `module` the replicated model: rank 0's parameters and buffers on
  /// every rank now, and its gradients averaged over the ranks by backward().
  virtual void replicate(nn::Module<T>& module) = 0;
  /// loss.backward(), then the replicated model's gradients averaged.
  virtual void backward(const Tensor<T>& loss) = 0;
  /// Blocks until every rank got here.
  virtual void barrier() = 0;
  /// True on every rank when `flag` is true on some rank.
  virtual bool any(bool flag) = 0;
  /// The mean of `v` over the ranks (a global loss for the log).
  virtual double mean(double v) = 0;
  /// Every rank's `mine`, by rank (small strings: a checkpoint's per-rank state).
  virtual std::vector<std::string> all_gather(const std::string& mine) = 0;
  /// One line on what the gradient averaging cost so far (empty: nothing to say).
  virtual std::string summary() const { return {}; }
};

/// Where a trainer runs: alone (`parallel` null) or as one rank of a job,
/// and how its per-step batch splits over the ranks: each rank draws `batch`
/// (the global batch is size() × batch), or with fixed_global_batch, `batch`
/// is the global batch and each rank draws batch / size().
template <class T>
struct Ranks {
  Parallel<T>* parallel = nullptr;
  bool fixed_global_batch = false;

  int size() const { return parallel ? parallel->rank().size : 1; }
  RunRank rank() const { return parallel ? parallel->rank() : RunRank{}; }
  /// Samples each rank draws per step.
  int64_t per_rank(int64_t batch) const { return fixed_global_batch ? batch / size() : batch; }
  /// Samples per step over all ranks.
  int64_t global(int64_t batch) const { return per_rank(batch) * size(); }
  /// A ValueError when a fixed global batch does not split evenly.
  void check(int64_t batch) const {
    strata::check<ValueError>(!fixed_global_batch || batch % size() == 0, "a fixed global batch of ", batch,
                              " does not split over ", size(), " ranks");
  }
  /// Rank 0's parameters on every rank, and backward() averaging (nothing alone).
  void replicate(nn::Module<T>& module) const {
    if (parallel) parallel->replicate(module);
  }
  /// loss.backward(), averaged over the ranks when there are several.
  void backward(const Tensor<T>& loss) const {
    if (parallel) parallel->backward(loss);
    else loss.backward();
  }
  /// The mean of `v` over the ranks (v itself alone).
  double mean(double v) const { return parallel ? parallel->mean(v) : v; }
  /// True on every rank when `flag` is true on some rank (`flag` alone).
  bool any(bool flag) const { return parallel ? parallel->any(flag) : flag; }
  /// Waits for every rank (nothing alone).
  void barrier() const {
    if (parallel) parallel->barrier();
  }
  /// The gradient averaging's cost so far (empty alone).
  std::string summary() const { return parallel ? parallel->summary() : std::string(); }
};

/// The loop options of one rank of `p` (nothing changes when p is null):
/// its RunRank, a barrier after each checkpoint so no rank reads one before
/// rank 0 has written it, a stop on any rank stopping all at one step, and
/// each rank's generators saved and resumed as its own.
template <class T>
void use_ranks(LoopOptions& o, Parallel<T>* p) {
  if (!p) return;
  o.rank = p->rank();
  o.after_checkpoint = [p, then = std::move(o.after_checkpoint)] {
    p->barrier();
    if (then) then();
  };
  o.any_rank = [p](bool flag) { return p->any(flag); };
  o.gather_ranks = [p](const std::string& mine) { return p->all_gather(mine); };
}

}  // namespace strata::train
