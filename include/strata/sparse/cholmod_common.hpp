#pragma once
/// @file
/// CHOLMOD's workspace and status (cholmod_common), one per thread.
///
/// Every CHOLMOD routine writes its status, statistics and scratch space into
/// the cholmod_common it is handed, so two threads sharing one would race.
/// Strata gives each thread its own, started on first use and finished when
/// the thread exits (thread_local RAII); that is what makes the sparse ops
/// safe to call from inside parallel_for or from any std::thread.
///
/// Strata uses CHOLMOD's "long" interface (cholmod_l_*): indices are 64-bit,
/// the same as Strata's shapes. SuiteSparse 5.x (Debian 12) computes in
/// double precision only; float tensors are converted at the op boundary.
#include <cholmod.h>

#include <cstdint>
#include <string>
#include <type_traits>

#include "../core/error.hpp"

namespace strata {

static_assert(std::is_same_v<SuiteSparse_long, int64_t>,
              "strata::sparse: SuiteSparse_long must be int64_t (64-bit Linux); strata shares index arrays with it");

class CholmodCommon {
 public:
  CholmodCommon() {
    cholmod_l_start(&common_);
    // Strata reports failures as exceptions; CHOLMOD's own printing stays off.
    common_.print = 0;
    common_.error_handler = nullptr;
  }
  ~CholmodCommon() { cholmod_l_finish(&common_); }
  CholmodCommon(const CholmodCommon&) = delete;
  CholmodCommon& operator=(const CholmodCommon&) = delete;

  cholmod_common* get() { return &common_; }

 private:
  cholmod_common common_;
};

/// This thread's cholmod_common (never shared with another thread).
inline cholmod_common* cholmod_thread_common() {
  thread_local CholmodCommon common;
  return common.get();
}

namespace detail {
// Throws when a CHOLMOD call failed: returned nothing (ok = false) or left a
// negative status (an error; positive values are warnings).
inline void check_cholmod(bool ok, int status, const char* op, const char* routine) {
  if (ok && status >= CHOLMOD_OK) return;
  std::string why = status == CHOLMOD_OUT_OF_MEMORY ? "out of memory"
                    : status == CHOLMOD_TOO_LARGE   ? "the problem is too large"
                    : status == CHOLMOD_INVALID     ? "invalid input"
                                                    : "status " + std::to_string(status);
  throw Error(strata::detail::cat(op, ": CHOLMOD's ", routine, " failed (", why, ")"));
}
}  // namespace detail

}  // namespace strata
