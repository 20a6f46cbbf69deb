#pragma once
/// @file
/// MPI for data-parallel training: the process's MPI environment (RAII over
/// MPI_Init_thread / MPI_Finalize) and a communicator with the collectives
/// the data-parallel layer needs. Every MPI error is a DistributedError that
/// names the call and the rank; MPI does all the communication.
///
/// @code
///   int main(int argc, char** argv) {
///     return strata::distributed::run_main(argc, argv, [](strata::distributed::Communicator& world) {
///       std::vector<double> x{1.0 * world.rank()};
///       world.all_reduce(std::span<double>(x));        // x[0] = 0 + 1 + ... + (size - 1)
///       if (world.is_main()) std::printf("%g\n", x[0]);
///     });
///   }
/// @endcode
///
/// Threads: the environment asks for MPI_THREAD_FUNNELED (only the thread
/// that initialized MPI calls it; OpenMP threads inside the ops never do) and
/// refuses a library that provides less than asked.
#ifndef OMPI_SKIP_MPICXX
#define OMPI_SKIP_MPICXX 1  // the C API only: the deprecated C++ bindings are not used
#endif
#ifndef MPICH_SKIP_MPICXX
#define MPICH_SKIP_MPICXX 1
#endif
#include <mpi.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <span>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "../core/error.hpp"

namespace strata::distributed {

/// An MPI call failed, or the ranks disagree about something they must share.
class DistributedError : public Error {
 public:
  using Error::Error;
};

/// What a collective combines.
enum class ReduceOp { sum, max, min };

/// The thread support asked of MPI (MPI_THREAD_*).
enum class ThreadLevel { single, funneled, serialized, multiple };

namespace detail {

inline int world_rank_or_minus_one() {
  int on = 0, off = 0, rank = -1;
  MPI_Initialized(&on);
  MPI_Finalized(&off);
  if (on && !off) MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  return rank;
}

// rc of an MPI call made on `rank` -> a DistributedError in MPI's own words.
inline void check_mpi(int rc, const char* call, int rank) {
  if (rc == MPI_SUCCESS) return;
  char text[MPI_MAX_ERROR_STRING] = {};
  int len = 0;
  if (MPI_Error_string(rc, text, &len) != MPI_SUCCESS) std::snprintf(text, sizeof text, "error code %d", rc);
  throw DistributedError(strata::detail::cat(call, " failed on rank ", rank, ": ", std::string(text, static_cast<std::size_t>(len))));
}

template <class T>
MPI_Datatype mpi_type() {
  if constexpr (std::is_same_v<T, float>) return MPI_FLOAT;
  else if constexpr (std::is_same_v<T, double>) return MPI_DOUBLE;
  else if constexpr (std::is_same_v<T, int64_t>) return MPI_INT64_T;
  else if constexpr (std::is_same_v<T, int32_t>) return MPI_INT32_T;
  else if constexpr (std::is_same_v<T, uint8_t> || std::is_same_v<T, char>) return MPI_BYTE;
  else static_assert(sizeof(T) == 0, "distributed: no MPI datatype for this element type");
}

inline MPI_Op mpi_op(ReduceOp op) {
  switch (op) {
    case ReduceOp::sum: return MPI_SUM;
    case ReduceOp::max: return MPI_MAX;
    case ReduceOp::min: return MPI_MIN;
  }
  return MPI_SUM;
}

inline int mpi_count(std::size_t n, const char* call) {
  check<DistributedError>(n <= static_cast<std::size_t>(INT32_MAX), call, ": ", n,
                          " elements is more than one MPI call carries (2^31 - 1)");
  return static_cast<int>(n);
}

}  // namespace detail

/// The process's MPI: initialized by the constructor (unless something else
/// did it first), finalized by the destructor of the one that initialized it.
class Environment {
 public:
  /// MPI_Init_thread with `required`; a DistributedError if MPI provides less.
  explicit Environment(ThreadLevel required = ThreadLevel::funneled) : Environment(nullptr, nullptr, required) {}
  Environment(int* argc, char*** argv, ThreadLevel required = ThreadLevel::funneled) {
    int on = 0;
    MPI_Initialized(&on);
    const int want = level_of(required);
    int got = 0;
    if (on) {
      MPI_Query_thread(&got);
    } else {
      detail::check_mpi(MPI_Init_thread(argc, argv, want, &got), "MPI_Init_thread", -1);
      owner_ = true;
    }
    provided_ = got;
    if (got < want) {
      // The destructor of an object whose constructor throws never runs:
      // finalize here, or the process would exit with MPI still initialized.
      if (owner_) MPI_Finalize();
      check<DistributedError>(false, "MPI provides thread level ", got, " but ", want,
                              " was asked for (MPI_THREAD_FUNNELED = 1: only the main thread calls MPI)");
    }
  }
  Environment(const Environment&) = delete;
  Environment& operator=(const Environment&) = delete;
  ~Environment() {
    int off = 0;
    MPI_Finalized(&off);
    if (owner_ && !off) MPI_Finalize();
  }
  /// The thread level MPI provides (MPI_THREAD_* as an int).
  int provided() const { return provided_; }
  /// Ends every rank of the job now (MPI_Abort on MPI_COMM_WORLD).
  [[noreturn]] static void abort(int code) {
    MPI_Abort(MPI_COMM_WORLD, code);
    std::exit(code);  // not reached: MPI_Abort does not return
  }

 private:
  static int level_of(ThreadLevel l) {
    switch (l) {
      case ThreadLevel::single: return MPI_THREAD_SINGLE;
      case ThreadLevel::funneled: return MPI_THREAD_FUNNELED;
      case ThreadLevel::serialized: return MPI_THREAD_SERIALIZED;
      case ThreadLevel::multiple: return MPI_THREAD_MULTIPLE;
    }
    return MPI_THREAD_FUNNELED;
  }
  bool owner_ = false;
  int provided_ = 0;
};

/// A non-blocking collective in flight. test() progresses it (Open MPI moves
/// a collective on only inside MPI calls) and wait() completes it. Destroyed
/// while still active it is abandoned, not waited for: waiting could hang a
/// rank whose peers have stopped.
class Request {
 public:
  Request() = default;
  Request(MPI_Request r, int rank) : r_(r), rank_(rank) {}
  Request(Request&& o) noexcept : r_(std::exchange(o.r_, MPI_REQUEST_NULL)), rank_(o.rank_) {}
  Request& operator=(Request&& o) noexcept {
    if (active()) {  // MPI would go on writing into a buffer nobody waits for
      std::fprintf(stderr, "rank %d: a non-blocking collective was replaced while still in flight; ending the job\n",
                   rank_);
      MPI_Abort(MPI_COMM_WORLD, 1);
    }
    r_ = std::exchange(o.r_, MPI_REQUEST_NULL);
    rank_ = o.rank_;
    return *this;
  }
  Request(const Request&) = delete;
  Request& operator=(const Request&) = delete;
  ~Request() = default;
  /// Whether the operation is still in flight.
  bool active() const { return r_ != MPI_REQUEST_NULL; }
  /// Progresses the operation; true once it has completed.
  bool test() {
    if (!active()) return true;
    int done = 0;
    detail::check_mpi(MPI_Test(&r_, &done, MPI_STATUS_IGNORE), "MPI_Test", rank_);
    return done != 0;
  }
  /// Blocks until the operation has completed.
  void wait() {
    if (!active()) return;
    detail::check_mpi(MPI_Wait(&r_, MPI_STATUS_IGNORE), "MPI_Wait", rank_);
  }

 private:
  MPI_Request r_ = MPI_REQUEST_NULL;
  int rank_ = -1;
};

/// A group of ranks and the collectives over it: its own duplicate of the
/// MPI communicator (so its messages never meet a user's), with errors
/// returned as DistributedError rather than ending the job.
class Communicator {
 public:
  /// A duplicate of MPI_COMM_WORLD; MPI must be initialized (Environment).
  static Communicator world() { return Communicator(MPI_COMM_WORLD); }

  explicit Communicator(MPI_Comm base) {
    int on = 0;
    MPI_Initialized(&on);
    check<DistributedError>(on != 0, "Communicator: MPI is not initialized (create a distributed::Environment first)");
    detail::check_mpi(MPI_Comm_dup(base, &comm_), "MPI_Comm_dup", detail::world_rank_or_minus_one());
    MPI_Comm_set_errhandler(comm_, MPI_ERRORS_RETURN);
    MPI_Comm_rank(comm_, &rank_);
    MPI_Comm_size(comm_, &size_);
  }
  Communicator(Communicator&& o) noexcept
      : comm_(std::exchange(o.comm_, MPI_COMM_NULL)), rank_(o.rank_), size_(o.size_) {}
  Communicator& operator=(Communicator&&) = delete;
  Communicator(const Communicator&) = delete;
  Communicator& operator=(const Communicator&) = delete;
  ~Communicator() {
    int off = 0;
    MPI_Finalized(&off);
    if (comm_ != MPI_COMM_NULL && !off) MPI_Comm_free(&comm_);
  }

  int rank() const { return rank_; }
  int size() const { return size_; }
  /// Rank 0, the one that writes and prints.
  bool is_main() const { return rank_ == 0; }
  MPI_Comm native() const { return comm_; }

  void barrier() const { detail::check_mpi(MPI_Barrier(comm_), "MPI_Barrier", rank_); }

  /// `data` on every rank becomes root's (every rank passes the same length).
  template <class T>
  void broadcast(std::span<T> data, int root = 0) const {
    detail::check_mpi(MPI_Bcast(data.data(), detail::mpi_count(data.size(), "MPI_Bcast"), detail::mpi_type<T>(), root,
                                comm_),
                      "MPI_Bcast", rank_);
  }
  /// Root's string on every rank, whatever length the others had.
  void broadcast(std::string& s, int root = 0) const {
    int64_t n = static_cast<int64_t>(s.size());
    broadcast(std::span<int64_t>(&n, 1), root);
    s.resize(static_cast<std::size_t>(n));
    broadcast(std::span<char>(s.data(), s.size()), root);
  }

  /// Element-wise reduction of `data` over the ranks, in place, the result on every rank.
  template <class T>
  void all_reduce(std::span<T> data, ReduceOp op = ReduceOp::sum) const {
    detail::check_mpi(MPI_Allreduce(MPI_IN_PLACE, data.data(), detail::mpi_count(data.size(), "MPI_Allreduce"),
                                    detail::mpi_type<T>(), detail::mpi_op(op), comm_),
                      "MPI_Allreduce", rank_);
  }
  /// all_reduce started without waiting: `data` must stay alive and untouched
  /// until the request completes.
  template <class T>
  [[nodiscard]] Request iall_reduce(std::span<T> data, ReduceOp op = ReduceOp::sum) const {
    MPI_Request r = MPI_REQUEST_NULL;
    detail::check_mpi(MPI_Iallreduce(MPI_IN_PLACE, data.data(), detail::mpi_count(data.size(), "MPI_Iallreduce"),
                                     detail::mpi_type<T>(), detail::mpi_op(op), comm_, &r),
                      "MPI_Iallreduce", rank_);
    return Request(r, rank_);
  }
  /// Every rank's `mine` (the same length on each), rank by rank: for small buffers.
  template <class T>
  std::vector<T> all_gather(std::span<const T> mine) const {
    std::vector<T> all(mine.size() * static_cast<std::size_t>(size_));
    const int n = detail::mpi_count(mine.size(), "MPI_Allgather");
    detail::check_mpi(MPI_Allgather(mine.data(), n, detail::mpi_type<T>(), all.data(), n, detail::mpi_type<T>(), comm_),
                      "MPI_Allgather", rank_);
    return all;
  }

  /// True on every rank when `ok` is true on every rank: lets all ranks fail
  /// together instead of leaving the others waiting in a collective.
  bool all_agree(bool ok) const {
    int32_t v = ok ? 1 : 0;
    all_reduce(std::span<int32_t>(&v, 1), ReduceOp::min);
    return v == 1;
  }

 private:
  MPI_Comm comm_ = MPI_COMM_NULL;
  int rank_ = 0;
  int size_ = 1;
};

/// A distributed program's main: MPI initialized, `body(world)` run, MPI
/// finalized. An exception on any rank prints "rank r of n: <what>" and ends
/// every rank of the job at once (MPI_Abort, exit code 1), so no rank waits
/// forever in a collective its failed peer will never join.
template <class F>
int run_main(int argc, char** argv, F&& body) {
  Environment env(&argc, &argv);
  int rank = -1, size = 0;
  try {
    Communicator world = Communicator::world();
    rank = world.rank();
    size = world.size();
    body(world);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rank %d of %d: %s\n", rank, size, e.what());
    std::fflush(stderr);
    Environment::abort(1);
  }
  return 0;
}

}  // namespace strata::distributed
