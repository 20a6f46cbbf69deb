#pragma once
/// @file
/// Graceful stop: while a StopSignal lives, SIGINT and SIGTERM only set a flag
/// that the training loop polls, so it can save a checkpoint and exit cleanly.
/// A second signal of the same kind falls through to the previous handler
/// (Ctrl-C twice still kills a stuck run).
#include <csignal>

#include "../core/error.hpp"

namespace strata::train {

namespace detail {
inline volatile std::sig_atomic_t& stop_flag() {
  static volatile std::sig_atomic_t flag = 0;
  return flag;
}
inline struct sigaction& previous(int sig) {
  static struct sigaction old_int {}, old_term {};
  return sig == SIGINT ? old_int : old_term;
}
inline void on_stop_signal(int sig) {
  if (stop_flag()) {  // second signal: restore and re-raise
    sigaction(sig, &previous(sig), nullptr);
    std::raise(sig);
    return;
  }
  stop_flag() = sig;
}
}  // namespace detail

class StopSignal {
 public:
  StopSignal() {
    detail::stop_flag() = 0;
    struct sigaction sa {};
    sa.sa_handler = detail::on_stop_signal;
    sigemptyset(&sa.sa_mask);
    for (int sig : {SIGINT, SIGTERM})
      check(sigaction(sig, &sa, &detail::previous(sig)) == 0, "StopSignal: cannot install a handler for signal ", sig);
  }
  ~StopSignal() {
    for (int sig : {SIGINT, SIGTERM}) sigaction(sig, &detail::previous(sig), nullptr);
  }
  StopSignal(const StopSignal&) = delete;
  StopSignal& operator=(const StopSignal&) = delete;

  bool requested() const { return detail::stop_flag() != 0; }
  int signal() const { return static_cast<int>(detail::stop_flag()); }
};

}  // namespace strata::train
