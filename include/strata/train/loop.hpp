#pragma once
/// @file
/// The one training loop: every Strata trainer is this loop with its own step
/// and evaluation plugged in. It owns what each trainer would otherwise write
/// again — resume, graceful stop, periodic checkpoints and evaluations,
/// metrics, the progress bar, the projected total time — so each of those is
/// right in one place.
///
/// @code
///   train::Resumable<float> state{.model = &net, .optimizer = &opt, .scheduler = &sched};
///   train::TrainLoop<float> loop({.name = "mlp", .steps = 1000, .checkpoint_dir = "run/checkpoints",
///                                 .checkpoint_every = 100, .resume = "auto", .metrics = "run/metrics.jsonl"},
///                                state, identity);
///   train::bind_loader(loop, loader);                  // its position is saved and restored
///   train::LoopResult r = loop.run(
///       [&](int64_t step) { ...; return train::StepOutput{.loss = l, .metrics = {{"lr", lr}}}; },
///       [&](int64_t step) { return train::MetricRow{{"loss", held_out_loss()}}; });  // optional
/// @endcode
///
/// The resume policy (the `resume` option, a trainer's --resume):
/// @verbatim
///   none (or empty)  a fresh run. A checkpoint folder that already holds
///                    checkpoints is an error naming the newest, so a good
///                    checkpoint is never overwritten by mistake.
///   auto             the newest checkpoint that opens. Every newer one that
///                    does not is named with the reason it was skipped. A
///                    folder whose checkpoints all fail to open is an error,
///                    never a silent fresh start; an empty folder starts fresh
///                    and says so.
///   <path>           that file; an error when it does not open.
/// @endverbatim
/// A restored checkpoint must carry this run's identity (everything that
/// changes the run's numbers: model, data, optimizer settings, seeds, and
/// whatever else the trainer puts in it); another identity is an error that
/// shows both. The identity is where a trainer records what a resume must
/// agree with (a precision, a world size): the loop compares it whole.
///
/// A run is a function of its step hook and its state: batches drawn from the
/// bound loader (or from the step number) and every RNG in the Resumable, so
/// a run stopped at any step and resumed ends with the bits of one that never
/// stopped. SIGINT/SIGTERM (StopSignal) save a checkpoint at the next step
/// boundary and return with stopped = true. Before the first step, a
/// checkpoint folder whose file system cannot hold one more checkpoint of
/// this run is an error (check_checkpoint_space).
///
/// Ranks: only the rank whose RunRank::rank is 0 writes checkpoints and
/// metrics and prints; every rank resumes from the same file. The loop needs
/// no communication of its own; a data-parallel layer (train::Parallel,
/// parallel.hpp) averages gradients inside the step hook, lets the other
/// ranks wait through `after_checkpoint` until rank 0's file is in place, and
/// makes a stop on one rank a stop on all at the same step (`any_rank`).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "../io/checkpoint.hpp"
#include "../ops/autocast.hpp"
#include "loader.hpp"
#include "metrics.hpp"
#include "plot.hpp"
#include "progress.hpp"
#include "resume.hpp"
#include "signals.hpp"

namespace strata::train {

/// A stream that writes nothing: where the other ranks' messages go.
inline std::ostream& nowhere() {
  static std::ostream none(nullptr);  // a stream without a buffer writes nothing
  return none;
}

/// Which process of a data-parallel run this is (rank 0 alone writes and prints).
struct RunRank {
  int rank = 0;
  int size = 1;
  bool is_main() const { return rank == 0; }
};

struct LoopOptions {
  std::string name = "train";   // how messages begin ("geolam_lam train: resumed from ...")
  std::string label{};          // the progress bar's label; empty: name
  int64_t steps = 0;            // the step the run ends at (a resumed run continues to it)
  std::string checkpoint_dir{}; // empty: no checkpoints (then resume must be none, and a stop loses the run)
  int keep_checkpoints = 3;
  int64_t checkpoint_every = 0; // 0: only at the end and when stopped
  std::string resume = "none";  // none, auto or a checkpoint path (the policy above)
  int64_t eval_every = 0;       // 0: at the start and the end only
  std::string metrics{};        // JSON Lines file of train and eval rows; empty: none (appended to on resume)
  std::string curves{};         // PNG of the metrics' curves at the end (plot.hpp; needs gnuplot); empty: none
  std::vector<std::string> curve_keys{"loss"};  // the keys the curves show, per split (log scale)
  bool progress = true;         // the progress bar on stderr
  int64_t log_every = 100;      // progress lines when stderr is not a terminal
  int64_t project_after = 20;   // print the projected total after this many steps (0: never)
  RunRank rank{};
  std::ostream* log = nullptr;  // messages; default std::cerr
  std::function<void(int64_t steps_done)> on_step{};  // after every step (tests, drivers)
  std::function<void()> after_checkpoint{};           // on every rank, after each checkpoint is written
  /// On every rank at each step boundary: whether `flag` (this rank was asked
  /// to stop) holds on any rank, so all ranks stop at the same step; empty:
  /// this rank alone decides. A data-parallel layer all-reduces it.
  std::function<bool(bool flag)> any_rank{};
  /// On every rank: every rank's `mine`, by rank (a data-parallel layer's
  /// all-gather). With it, a checkpoint holds each rank's generators
  /// ("rng_ranks") and each rank resumes its own; empty: rank 0's for all.
  std::function<std::vector<std::string>(const std::string& mine)> gather_ranks{};
  /// The precision of the matrix products in the step and evaluation hooks
  /// (ops/autocast.hpp: the loop runs them inside an AutocastGuard). A bf16
  /// run adds "precision" to the identity, so a checkpoint is never resumed
  /// in the other precision; an fp32 identity is as it was before bf16.
  Precision precision = Precision::fp32;
};

/// What one step reports: its loss (before the update; a non-finite loss
/// stops the run with an error) and the rest of its train row.
struct StepOutput {
  double loss = 0;
  MetricRow metrics{};           // logged after "loss"
  Progress::Metrics shown{};     // on the progress bar after "loss"
};

using StepHook = std::function<StepOutput(int64_t step)>;
/// The held-out evaluation at `step`; its row is logged as split "eval" (an
/// empty row logs nothing).
using EvalHook = std::function<MetricRow(int64_t step)>;

/// The mean of the first (head) or last (tail) n values; NaN when empty.
inline double head_mean(const std::vector<double>& v, std::size_t n) {
  n = std::min(n, v.size());
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) s += v[i];
  return s / static_cast<double>(n);
}
inline double tail_mean(const std::vector<double>& v, std::size_t n) {
  n = std::min(n, v.size());
  if (n == 0) return std::numeric_limits<double>::quiet_NaN();
  double s = 0;
  for (std::size_t i = v.size() - n; i < v.size(); ++i) s += v[i];
  return s / static_cast<double>(n);
}

struct LoopResult {
  int64_t first_step = 0;       // where this invocation began (0, or the resumed step)
  int64_t steps = 0;            // steps done in total (a resumed run counts the earlier ones)
  bool stopped = false;         // a signal stopped the run (a checkpoint was saved)
  int signal = 0;
  std::string resumed_from{};   // the checkpoint this invocation started from, if any
  std::string checkpoint{};     // the last checkpoint written (or resumed from, when nothing ran)
  double seconds = 0;           // wall time of this invocation's steps (with the periodic evaluations
                                // and checkpoints; without the final ones)
  std::vector<double> losses{}; // this invocation's per-step losses
  double loss_head(std::size_t n = 10) const { return head_mean(losses, n); }
  double loss_tail(std::size_t n = 10) const { return tail_mean(losses, n); }
};

/// Fails early when a checkpoint folder cannot hold the run's next
/// checkpoint: `free_bytes` (what the folder's file system has free) against
/// `checkpoint_bytes` (one checkpoint of this run: its tensors' bytes plus
/// 1 MiB for the header and metadata). Throws IoError before any training
/// step, instead of the first save failing after hours.
inline void check_checkpoint_space(const std::string& dir, uint64_t checkpoint_bytes, uint64_t free_bytes) {
  const uint64_t need = checkpoint_bytes + (uint64_t{1} << 20);
  auto mib = [](uint64_t b) { return std::to_string((b + (uint64_t{1} << 20) - 1) >> 20) + " MiB"; };
  check<IoError>(free_bytes >= need, "checkpoint folder '", dir, "' has ", mib(free_bytes),
                 " free, and one checkpoint of this run takes about ", mib(need),
                 ": free some space or give another folder, before the run starts rather than at its first save");
}

/// The bytes free to an unprivileged writer on the file system holding the
/// folder `dir`, or nullopt when that cannot be read.
inline std::optional<uint64_t> free_space_bytes(const std::string& dir) {
  std::error_code ec;
  const std::filesystem::space_info si = std::filesystem::space(dir, ec);
  if (ec || si.available == static_cast<std::uintmax_t>(-1)) return std::nullopt;
  return static_cast<uint64_t>(si.available);
}

/// The bytes of the tensors a checkpoint of `r` holds (model, optimizer state,
/// EMA), counted without copying them.
template <class T>
uint64_t checkpoint_tensor_bytes(const Resumable<T>& r) {
  uint64_t bytes = 0;
  auto add = [&](const auto& named) {
    for (const auto& [name, t] : named) bytes += static_cast<uint64_t>(t.numel()) * sizeof(T);
  };
  if (r.model) add(r.model->state_dict());
  if (r.optimizer) add(r.optimizer->state_dict().tensors);
  if (r.ema) add(r.ema->state_dict().first);
  return bytes;
}

/// The resume decision for a checkpoint folder: the file to restore (none:
/// start fresh) and what was skipped on the way, by the policy above.
struct ResumePlan {
  std::optional<std::string> path;
  std::vector<std::string> skipped;  // "'<file>': <why>", newest first
};

inline ResumePlan plan_resume(const io::CheckpointManager& manager, const std::string& resume) {
  const std::vector<int64_t> steps = manager.steps();
  ResumePlan plan;
  if (resume.empty() || resume == "none") {
    check<IoError>(steps.empty(), "checkpoint folder '", manager.dir(), "' already holds checkpoints (newest: '",
                   manager.path_for(steps.empty() ? 0 : steps.back()),
                   "'); resume that run with --resume auto, or write this one elsewhere");
    return plan;
  }
  auto opens = [](const std::string& path, std::string& why) {
    try {
      io::CheckpointFile f(path);
      return true;
    } catch (const std::exception& e) {
      why = e.what();
      return false;
    }
  };
  std::string why;
  if (resume != "auto") {
    check<IoError>(std::filesystem::is_regular_file(resume), "resume: no checkpoint file at '", resume, "'");
    check<IoError>(opens(resume, why), "resume: checkpoint '", resume, "' cannot be read (", why, ")");
    plan.path = resume;
    return plan;
  }
  for (auto it = steps.rbegin(); it != steps.rend(); ++it) {
    const std::string path = manager.path_for(*it);
    if (opens(path, why)) {
      plan.path = path;
      return plan;
    }
    plan.skipped.push_back("'" + path + "': " + why);
  }
  if (!plan.skipped.empty()) {
    std::string all;
    for (const auto& s : plan.skipped) all += "\n  " + s;
    throw IoError("resume: no checkpoint in '" + manager.dir() + "' can be read, so the run cannot continue; " +
                  "move them away (or pass --resume none with another folder) to start fresh:" + all);
  }
  return plan;
}

template <class T>
class TrainLoop {
 public:
  /// `state` holds what a checkpoint saves and restores; `identity` is what a
  /// resumed checkpoint must agree with (it becomes state.config).
  TrainLoop(LoopOptions options, Resumable<T>& state, nlohmann::json identity)
      : o_(std::move(options)), state_(state), identity_(std::move(identity)) {
    check<ValueError>(o_.steps >= 0, "TrainLoop: steps must be >= 0, got ", o_.steps);
    check<ValueError>(o_.checkpoint_every >= 0 && o_.eval_every >= 0, "TrainLoop: checkpoint_every and eval_every "
                      "must be >= 0");
    check<ValueError>(o_.log_every >= 1, "TrainLoop: log_every must be at least 1, got ", o_.log_every);
    check<ValueError>(o_.rank.rank >= 0 && o_.rank.rank < o_.rank.size, "TrainLoop: rank ", o_.rank.rank,
                      " is outside a world of ", o_.rank.size);
    check<ValueError>(!o_.checkpoint_dir.empty() || o_.resume.empty() || o_.resume == "none",
                      "TrainLoop: resume '", o_.resume, "' needs a checkpoint folder");
    if (!o_.log) o_.log = &std::cerr;
    if (o_.label.empty()) o_.label = o_.name;
    if (o_.precision != Precision::fp32) identity_["precision"] = std::string(precision_name(o_.precision));
    state_.config = identity_;
    if (!o_.checkpoint_dir.empty()) manager_.emplace(o_.checkpoint_dir, o_.keep_checkpoints);
  }

  /// Where the loader's position comes from and goes back to (both optional:
  /// a run that draws its batches from the step number needs neither).
  void set_loader(std::function<LoaderState()> get, std::function<void(const LoaderState&)> set) {
    loader_state_ = std::move(get);
    restore_loader_ = std::move(set);
  }

  /// Resolves the resume option and restores the state; returns the step the
  /// run continues from. run() calls it when the caller has not.
  int64_t resume() {
    if (resumed_) return step_;
    resumed_ = true;
    if (!manager_) return step_ = 0;
    const ResumePlan plan = plan_resume(*manager_, o_.resume);
    if (o_.gather_ranks) {  // every rank must resume from the same file, or their steps and collectives part ways
      const std::vector<std::string> all = o_.gather_ranks(plan.path.value_or(""));
      for (std::size_t r = 1; r < all.size(); ++r)
        check<IoError>(all[r] == all[0], "resume: rank 0 found '", all[0].empty() ? "no checkpoint" : all[0],
                       "' but rank ", r, " found '", all[r].empty() ? "no checkpoint" : all[r],
                       "'; every rank must see the same checkpoint folder");
    }
    for (const auto& s : plan.skipped) say() << o_.name << ": skipping checkpoint " << s << "\n";
    if (!plan.path) {
      if (o_.resume == "auto") say() << o_.name << ": no checkpoint in '" << manager_->dir() << "', starting fresh\n";
      return step_ = 0;
    }
    const std::string& path = *plan.path;
    try {
      const io::CheckpointFile file(path);
      restore(file, state_);
      if (ranks_generators()) {  // this rank's own generators, saved by rank
        const nlohmann::json& m = file.meta();
        const std::size_t n = m.contains("rng_ranks") ? m.at("rng_ranks").size() : 0;
        check<IoError>(n == static_cast<std::size_t>(o_.rank.size), "it holds the generators of ", n,
                       " ranks; this job has ", o_.rank.size);
        set_generators(state_, m.at("rng_ranks").at(static_cast<std::size_t>(o_.rank.rank)));
      }
    } catch (const std::exception& e) {
      throw IoError("resume: '" + path + "': " + e.what());
    }
    auto precision_of = [](const nlohmann::json& id) {
      return id.is_object() && id.contains("precision") ? id.at("precision").get<std::string>() : std::string("fp32");
    };
    const std::string saved = precision_of(state_.config), mine = precision_of(identity_);
    check<IoError>(saved == mine, "resume: '", path, "' was trained in ", saved, " and this run is ", mine,
                   "; resume it in ", saved, " (a trainer's --precision ", saved, "): the precision changes the run's numbers");
    check<IoError>(state_.config == identity_, "resume: '", path, "' was written by a run with other settings ",
                   state_.config.dump(), "; this run is ", identity_.dump());
    if (restore_loader_) {
      check<IoError>(state_.loader.has_value(), "resume: '", path, "' has no data-loader state");
      restore_loader_(*state_.loader);
    }
    resumed_from_ = path;
    say() << o_.name << ": resumed from '" << path << "' at step " << state_.step << "\n";
    return step_ = state_.step;
  }

  LoopResult run(const StepHook& step_fn, const EvalHook& eval_fn = {}) {
    check<ValueError>(static_cast<bool>(step_fn), "TrainLoop::run: the step hook is empty");
    resume();
    const bool main = o_.rank.is_main();
    if (main && manager_ && step_ < o_.steps) {
      const uint64_t bytes = checkpoint_tensor_bytes(state_);
      if (const auto free = free_space_bytes(manager_->dir())) check_checkpoint_space(manager_->dir(), bytes, *free);
    }
    const AutocastGuard precision(o_.precision);  // the hooks' matrix products (this thread's)
    LoopResult r;
    r.first_step = step_;
    r.resumed_from = r.checkpoint = resumed_from_;
    std::optional<MetricsLogger> log;
    if (main && !o_.metrics.empty()) log.emplace(MetricsOptions{.jsonl = o_.metrics, .append = step_ > 0});

    double eval_seconds = 0;
    auto evaluate = [&](int64_t at) {
      if (!eval_fn) return;
      const auto t = std::chrono::steady_clock::now();
      const MetricRow row = eval_fn(at);
      eval_seconds = seconds_since(t);
      if (log && !row.empty()) log->log(at, "eval", row);
    };
    int64_t saved_at = -1;
    auto save = [&](int64_t at) {
      if (!manager_) return;
      state_.step = at;
      if (loader_state_) state_.loader = loader_state_();
      // Every rank's generators, by rank (a collective: every rank takes part).
      std::vector<std::string> rngs;
      if (ranks_generators()) rngs = o_.gather_ranks(generators_json(state_).dump());
      if (main) {
        io::CheckpointData d = capture(state_);
        if (!rngs.empty()) {
          d.meta["rng_ranks"] = nlohmann::json::array();
          for (const std::string& g : rngs) d.meta["rng_ranks"].push_back(nlohmann::json::parse(g));
        }
        r.checkpoint = manager_->save(at, d);
      }
      if (o_.after_checkpoint) o_.after_checkpoint();
      saved_at = at;
    };

    evaluate(step_);
    StopSignal stop;
    std::optional<Progress> bar;
    if (main && o_.progress && step_ < o_.steps)
      bar.emplace(o_.steps, ProgressOptions{.desc = o_.label, .every = o_.log_every, .initial = step_});
    const auto t0 = std::chrono::steady_clock::now();
    for (; step_ < o_.steps; ++step_) {
      if (o_.any_rank ? o_.any_rank(stop.requested()) : stop.requested()) {
        save(step_);
        if (bar) bar->finish();
        if (main) {
          if (manager_)
            say() << o_.name << ": stopped at step " << step_ << "; checkpoint '" << r.checkpoint
                  << "' (continue with --resume auto)\n";
          else
            say() << o_.name << ": stopped at step " << step_ << " (no checkpoint folder: the run cannot resume)\n";
        }
        r.stopped = true;
        r.signal = stop.requested() ? stop.signal() : SIGTERM;  // a peer's signal stopped this rank
        r.steps = step_;
        r.seconds = seconds_since(t0);
        return r;
      }
      StepOutput out = step_fn(step_);
      check<ValueError>(std::isfinite(out.loss), o_.name, ": the loss is not finite at step ", step_,
                        " (", out.loss, "); lower the learning rate");
      r.losses.push_back(out.loss);
      if (log) {
        MetricRow row{{"loss", out.loss}};
        row.insert(row.end(), out.metrics.begin(), out.metrics.end());
        log->log(step_, "train", row);
      }
      if (bar) {
        Progress::Metrics shown{{"loss", out.loss}};
        shown.insert(shown.end(), out.shown.begin(), out.shown.end());
        bar->update(1, shown);
      }
      const int64_t done = step_ + 1;
      if (main && o_.project_after > 0 && done - r.first_step == o_.project_after && done < o_.steps)
        project(seconds_since(t0), r.first_step, done, eval_seconds, eval_fn != nullptr);
      if (o_.eval_every > 0 && done % o_.eval_every == 0 && done < o_.steps) evaluate(done);
      if (o_.checkpoint_every > 0 && done % o_.checkpoint_every == 0 && done < o_.steps) save(done);
      if (o_.on_step) o_.on_step(done);
    }
    if (bar) bar->finish();
    r.seconds = seconds_since(t0);
    const bool ran = step_ > r.first_step;
    if (ran) evaluate(step_);
    // The end state is saved unless it already is: by the last periodic save,
    // or as the checkpoint this invocation resumed from and did not move past.
    if (saved_at != step_ && (ran || resumed_from_.empty())) save(step_);
    r.steps = step_;
    if (log && !o_.curves.empty()) {
      log.reset();  // flushed and closed before gnuplot reads it
      std::string why;
      if (!plot_metrics(o_.metrics, o_.curves, {.keys = o_.curve_keys, .title = o_.name, .log_y = true}, &why))
        say() << o_.name << ": no training curves (" << why << ")\n";
    }
    return r;
  }

  int64_t step() const { return step_; }
  const LoopOptions& options() const { return o_; }
  const std::optional<io::CheckpointManager>& checkpoints() const { return manager_; }

 private:
  // Whether checkpoints hold each rank's generators (several ranks, a gather, generators to keep).
  bool ranks_generators() const {
    return o_.rank.size > 1 && static_cast<bool>(o_.gather_ranks) && !state_.generators.empty();
  }

  // Rank 0's messages; the other ranks' go nowhere.
  std::ostream& say() const {
    return o_.rank.is_main() ? *o_.log : nowhere();
  }
  static double seconds_since(std::chrono::steady_clock::time_point t) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
  }
  // The projected wall time of this invocation, from the first steps and the
  // last evaluation's time times the evaluations still to come.
  void project(double elapsed, int64_t first, int64_t done, double eval_seconds, bool evaluates) const {
    const double per_step = elapsed / static_cast<double>(done - first);
    const int64_t evals =
        evaluates ? 1 + (o_.eval_every > 0 ? (o_.steps - 1) / o_.eval_every - done / o_.eval_every : 0) : 0;
    const double total = per_step * static_cast<double>(o_.steps - first) + eval_seconds * static_cast<double>(evals);
    say() << o_.name << ": " << done - first << " steps took " << elapsed << " s (" << per_step
          << " s/step); projected total " << total << " s for the " << o_.steps - first << " steps of this run";
    if (evaluates) say() << " and its " << evals << " remaining evaluation(s)";
    say() << "\n";
  }

  LoopOptions o_;
  Resumable<T>& state_;
  nlohmann::json identity_;
  std::optional<io::CheckpointManager> manager_;
  std::function<LoaderState()> loader_state_;
  std::function<void(const LoaderState&)> restore_loader_;
  bool resumed_ = false;
  int64_t step_ = 0;
  std::string resumed_from_;
};

/// Binds a Sampler or a Prefetcher (anything with state() and set_state()) as
/// the loop's loader.
template <class T, class Loader>
void bind_loader(TrainLoop<T>& loop, Loader& loader) {
  loop.set_loader([&loader] { return loader.state(); }, [&loader](const LoaderState& s) { loader.set_state(s); });
}

}  // namespace strata::train
