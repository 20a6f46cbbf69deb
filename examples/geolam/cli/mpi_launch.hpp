#pragma once
// Under mpirun, a trainer runs as one rank of a data-parallel job: this
// starts MPI for the process and gives the trainer a strata::train::Parallel
// over it (strata/distributed). Launched any other way, it does nothing, and
// a program built without MPI refuses to run under mpirun rather than run N
// unrelated copies.
//
//   geolam::cli::MpiLaunch mpi;
//   o.ranks.parallel = mpi.parallel();            // null on one process
//   mpi.run([&] { geolam::train_lam(o); });       // an error on a rank ends every rank
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <optional>
#include <stdexcept>

#include <strata/train/parallel.hpp>
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
#include <strata/distributed.hpp>
#endif

namespace geolam::cli {

// Whether an MPI launcher started this process (Open MPI's and PMI's variables).
inline bool launched_by_mpirun() {
  return std::getenv("OMPI_COMM_WORLD_SIZE") != nullptr || std::getenv("PMI_SIZE") != nullptr ||
         std::getenv("PMIX_RANK") != nullptr;
}

// Thrown on every rank once all agree that a signal stopped the work (the
// exit status to return): not an error, so run() lets it through.
struct StoppedOnEveryRank {
  int exit_code = 130;
};

class MpiLaunch {
 public:
  // bucket_mb: MiB of gradient per all-reduce (DataParallelOptions::bucket_bytes).
  explicit MpiLaunch(double bucket_mb = 25) {
    if (!launched_by_mpirun()) return;
    if (!(bucket_mb > 0)) throw std::invalid_argument("the all-reduce bucket size must be positive");
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
    env_.emplace();
    world_.emplace(strata::distributed::Communicator::world());
    parallel_.emplace(*world_, strata::distributed::DataParallelOptions{
                                   .bucket_bytes = std::max<int64_t>(1, static_cast<int64_t>(bucket_mb * (1 << 20)))});
#else
    throw std::runtime_error("started by mpirun, but this program was built without MPI (install libopenmpi-dev "
                             "and rebuild): each rank would train alone");
#endif
  }
  MpiLaunch(const MpiLaunch&) = delete;
  MpiLaunch& operator=(const MpiLaunch&) = delete;
  // An error that leaves this rank outside run() ends the job too: finalizing
  // MPI would wait for peers that wait in a collective for this rank.
  ~MpiLaunch() {
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
    if (world_ && std::uncaught_exceptions() > 0) {
      std::fprintf(stderr, "rank %d of %d: an error outside the run ended this rank; ending the job\n",
                   world_->rank(), world_->size());
      std::fflush(stderr);
      strata::distributed::Environment::abort(1);
    }
#endif
  }
  // The trainer's data-parallel layer; null on one process.
  strata::train::Parallel<float>* parallel() {
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
    return parallel_ ? &*parallel_ : nullptr;
#else
    return nullptr;
#endif
  }
  // f(); on one rank of a job an exception prints "rank r of n: what" and
  // ends every rank at once (MPI_Abort): a peer waiting in a collective for
  // this rank would wait forever.
  template <class F>
  void run(F&& f) {
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
    if (world_) {
      try {
        f();
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rank %d of %d: error: %s\n", world_->rank(), world_->size(), e.what());
        std::fflush(stderr);
        strata::distributed::Environment::abort(1);
      }
      return;
    }
#endif
    f();
  }

 private:
#if defined(GEOLAM_HAVE_MPI) && GEOLAM_HAVE_MPI
  std::optional<strata::distributed::Environment> env_;
  std::optional<strata::distributed::Communicator> world_;
  std::optional<strata::distributed::MpiParallel<float>> parallel_;
#endif
};

}  // namespace geolam::cli
