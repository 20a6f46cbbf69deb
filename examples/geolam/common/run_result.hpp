#pragma once
// What a GeoLAM trainer's result (LamTrainResult, WamTrainResult) takes from
// the one training loop's result: the same fields under the same names, and
// the first and last of the trainer's held-out evaluations.
#include <vector>

#include <strata/train.hpp>

namespace geolam {

template <class Result, class Eval>
void take_loop_result(Result& r, const strata::train::LoopResult& run, const std::vector<Eval>& evals) {
  r.checkpoint = run.checkpoint;
  r.steps = run.steps;
  r.seconds = run.seconds;
  r.stopped = run.stopped;
  r.signal = run.signal;
  r.loss_head = run.loss_head();
  r.loss_tail = run.loss_tail();
  if (!evals.empty()) {
    r.eval_start = evals.front();
    r.eval_end = evals.back();
  }
}

}  // namespace geolam
