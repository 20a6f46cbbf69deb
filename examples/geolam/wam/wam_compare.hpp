#pragma once
// The closed-loop comparison: the paper's "Real-World Experiments" (ID and
// OOD success rate, execution time) at toy scale. Rows, on the same data,
// step count and budget:
//   ours             Z* from the full GeoLAM encoder (cache LAM "geolam")
//   fast-wam         the Fast-WAM-style baseline: no latent tokens at all
//   ours-pixel-lam   ours with Z* from the pixel-only LAM (cache LAM "pixel")
//   state-flow       the imitation ceiling: the WAM's Action DiT flow head on
//                    privileged state tokens instead of C^t (state_action_model.hpp),
//                    trained per seed on the same demos with the same options
//   state-mse        the same state through an MSE MLP (a diagnostic)
//   ceiling          the perception ceiling: a probe from the same E_v tokens to
//                    the bowl's position driving the expert (perception_ceiling.hpp)
//   expert           the ceiling: the scripted expert through the same chunk /
//                    replan interface (H = spec.horizon, execute spec.execute)
//   zero             the floor: all-zero actions
// The state rows and the ceiling run only when --rows names them.
// Every WAM row is trained with train_wam (wam_trainer.hpp) per seed and
// deployed as a WamPolicy (wam_policy.hpp) from its artifact and E_v alone.
// Every row meets the same scenes: evaluation_scenes(ID, n) and
// evaluation_scenes(OOD, n) (n = 20 at tiny, 50 at small), whatever the seed.
// Per row: success rate pooled over seeds with its Wilson 95 % interval, mean
// execution time over successful trials (simulated seconds), and the
// held-out open-loop action MSE (evaluate_wam; less noisy than success).
// The interval treats the trials of all seeds as independent, though the
// seeds meet the same scenes (the model and its noise differ). The expert and
// zero rows are deterministic, so they run once (one seed): repeating them
// would only shrink their intervals artificially.
//
// Budget: after the first 20 steps of the first WAM unit trained, the runner
// prints a projected total, so an over-budget run shows early rather than
// late: the remaining training at the measured step time, plus an upper
// bound of each unit's closed-loop evaluation (every trial failing, each
// replan timed on a randomly initialized model of the preset).
//
// Guards, so rows differ only in what they compare: the trained rows share
// the cached-feature hash and the step count, and row 3's E_la hash differs
// from row 1's (and every row ran the same number of trials, i.e. the same
// scenes); a violation is an
// error that names the rows (check_compare_guards in compare_records.hpp), checked on the cache
// before any training and on the records after every unit.
//
// Layout of the output folder:
//   <out>/<row>-seed<k>/            the row's training run (checkpoints/, metrics.jsonl, wam.safetensors)
//   <out>/<row>-seed<k>/result.json the unit's record: the unit is finished and is skipped next time
//   <out>/<row>-seed<k>/rollout.png one ID trial with the executed chunks drawn (WAM rows)
//   <out>/compare.md, compare.json  the table so far (rewritten after every unit)
// A unit without result.json continues its training from its newest
// checkpoint (resume "auto"); SIGINT/SIGTERM stop the training after a
// checkpoint and run_compare returns with stopped = true.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/io/json_file.hpp>
#include <strata/strata.hpp>

#include "geolam/common/content_hash.hpp"
#include "geolam/common/text_file.hpp"
#include "geolam/wam/compare_records.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/perception_ceiling.hpp"
#include "geolam/wam/privileged_state.hpp"
#include "geolam/wam/state_policy.hpp"
#include "geolam/wam/state_trainer.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/wam_eval.hpp"
#include "geolam/wam/wam_latency.hpp"
#include "geolam/wam/wam_policy.hpp"
#include "geolam/wam/wam_trainer.hpp"
#include "geolam/wam/wam_visualize.hpp"
#include "geolam/world/rollout.hpp"
#include "geolam/world/wilson.hpp"

namespace geolam {

// ---------------------------------------------------------------- the runner

struct CompareOptions {
  // The training every WAM row shares: cache, prior, preset, steps, batch,
  // lr, spec, holdout, split seed, threads, checkpoint_every, progress ...
  // Per unit the runner sets out, lam, latent, seed, row, resume ("auto") and
  // on_step (a caller's on_step is still called).
  WamTrainOptions train;
  std::string ev;   // the E_v file the cache was built with (deployment needs it)
  std::string out;  // the comparison folder
  std::vector<std::string> rows;  // keys in table order; empty: the default rows (CompareRowSpec::in_default)
  std::string data;               // state rows: the dataset the cache was built from; empty: the cache's record
  int64_t state_mlp_width = 256, state_mlp_blocks = 3;  // the state-mse row's MLP
  // state rows: a JSON file of WamConfig keys laid over the preset for their
  // Action DiT in place of train.config (the WAM rows keep train.config); empty: train.config
  std::string state_config;
  // The ceiling row's probe: the calibration's (docs/geolam/calibration.md),
  // the MLP on 2000 layouts × 16 frames that reads the bowl to 1–2 cm.
  BowlProbeOptions probe{.layouts = 2000, .frames_per_layout = 16, .kind = BowlProbeKind::Mlp, .ridge = 1e-4};
  int64_t seeds = -1;             // per WAM row; -1: 1 at tiny, 2 at small
  uint64_t first_seed = 0;
  int trials = -1;                // per domain; -1: 20 at tiny, 50 at small
  WamPolicyOptions policy;        // euler_steps (the seed is the unit's)
  int64_t max_steps = 200;        // per trial
  FrameOptions frames;            // what the policies see
  int64_t eval_clips = 256;       // held-out clips of the open-loop MSE
  bool figures = true;            // rollout.png per WAM unit
  std::function<void(const std::string&)> log;  // progress lines; default: stderr
  // Under mpirun: the units dealt out to the ranks (unit i to rank i mod N),
  // each trained and evaluated on its rank alone; rank 0 then gathers their
  // result.json files into the tables. Alone: every unit here.
  strata::train::Ranks<float> ranks;

  int64_t resolved_seeds() const { return seeds > 0 ? seeds : (train.preset == "small" ? 2 : 1); }
  int resolved_trials() const { return trials > 0 ? trials : (train.preset == "small" ? 50 : 20); }
  std::vector<std::string> resolved_rows() const {
    if (!rows.empty()) return rows;
    std::vector<std::string> all;
    for (const CompareRowSpec& r : compare_rows())
      if (r.in_default) all.push_back(r.key);
    return all;
  }

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("CompareOptions: " + what);
    };
    need(!out.empty(), "out (the comparison folder) is required");
    for (const std::string& k : rows) compare_row(k);  // throws for an unknown row
    for (const std::string& k : resolved_rows()) {
      const CompareRowKind kind = compare_row(k).kind;
      if (trained_per_seed(kind))
        need(!train.cache.empty(), "the feature cache (train.cache) is required for row '" + k + "'");
      if (kind == CompareRowKind::Wam || kind == CompareRowKind::Ceiling)
        need(!ev.empty(), "the E_v file (ev) is required for row '" + k + "'");
    }
    need(state_mlp_width >= 1 && state_mlp_blocks >= 0, "state_mlp_width must be >= 1 and state_mlp_blocks >= 0");
    need(probe.layouts >= 2 && probe.frames_per_layout >= 1 && probe.ridge > 0 && probe.width_scale > 0,
         "the probe needs layouts >= 2, frames_per_layout >= 1, ridge > 0 and width > 0");
    need(seeds == -1 || seeds >= 1, "seeds must be at least 1 (or -1 for the preset's)");
    need(trials == -1 || trials >= 1, "trials must be at least 1 (or -1 for the preset's)");
    need(max_steps >= 1, "max_steps must be at least 1");
    need(eval_clips >= 0, "eval_clips must be non-negative");
    need(policy.euler_steps >= 1, "policy.euler_steps must be at least 1");
    train.spec.validate();
  }
};

struct CompareResult {
  std::vector<CompareRecord> records;
  std::vector<CompareSummary> summary;
  std::string markdown;
  bool stopped = false;  // a signal stopped a training (rerun to continue)
  int signal = 0;
  double seconds = 0.0;
};

// Seconds the rest of the comparison should take, from the first trained
// unit's first steps: `unit_seconds` per remaining trained unit, and
// `eval_seconds` per remaining evaluation (WAM units and the reference rows).
inline double projected_compare_seconds(double elapsed, double this_unit_left, int64_t trained_units_after,
                                        double unit_seconds, int64_t evaluations_left, double eval_seconds) {
  return elapsed + this_unit_left + static_cast<double>(trained_units_after) * unit_seconds +
         static_cast<double>(evaluations_left) * eval_seconds;
}

class CompareRunner {
 public:
  explicit CompareRunner(CompareOptions o) : o_(std::move(o)) {
    o_.validate();
    rows_ = o_.resolved_rows();
    if (!o_.log) o_.log = [](const std::string& line) { std::cerr << "geolam_wam compare: " << line << "\n"; };
    id_ = evaluation_scenes(Domain::InDomain, o_.resolved_trials());
    ood_ = evaluation_scenes(Domain::OutOfDomain, o_.resolved_trials());
    for (const std::string& k : rows_) {
      const int64_t n = trained_per_seed(compare_row(k).kind) ? o_.resolved_seeds() : 1;
      for (int64_t i = 0; i < n; ++i) units_.push_back({k, o_.first_seed + static_cast<uint64_t>(i)});
    }
  }

  CompareResult run() {
    namespace fs = std::filesystem;
    start_ = std::chrono::steady_clock::now();
    fs::create_directories(o_.out);
    bool any_cache = false, any_ev = false;
    for (const auto& u : units_) {
      const CompareRowKind kind = compare_row(u.first).kind;
      any_cache = any_cache || trained_per_seed(kind);
      any_ev = any_ev || kind == CompareRowKind::Wam || kind == CompareRowKind::Ceiling;
    }
    if (any_cache) {
      cache_.emplace(FeatureCache::load(o_.train.cache));
      check_compare_cache(cache_->info(), rows_);
    }
    if (any_ev) ev_ = load_frame_autoencoder(o_.ev);
    if (any_cache && any_ev) {
      if (module_fingerprint(ev_->state_dict()) != cache_->info().ev_hash)
        throw std::runtime_error("compare: the E_v file '" + o_.ev + "' is not the one the feature cache '" +
                                 o_.train.cache + "' was built with (E_v hash " + cache_->info().ev_hash + ")");
    }
    o_.log(std::to_string(units_.size()) + " units (" + std::to_string(rows_.size()) + " rows), " +
           std::to_string(id_.size()) + " ID + " + std::to_string(ood_.size()) + " OOD trials each, preset " +
           o_.train.preset + ", " + std::to_string(o_.train.resolved_steps()) + " steps per trained row in " +
           std::string(strata::precision_name(o_.train.precision)));
    CompareResult result;
    if (o_.ranks.size() > 1) {  // this rank's share; the tables come after, from the units' files
      const strata::train::RunRank me = o_.ranks.rank();
      bool stopped = false;
      for (std::size_t i = 0; i < units_.size() && !stopped; ++i)
        if (static_cast<int>(i % static_cast<std::size_t>(me.size)) == me.rank)
          stopped = !unit(units_[i].first, units_[i].second, i, result);
      if (o_.ranks.any(stopped) || !me.is_main()) {
        result.stopped = result.stopped || stopped || me.is_main();
        return result;
      }
    }
    for (std::size_t i = 0; i < units_.size(); ++i) {
      const auto& [key, seed] = units_[i];
      std::optional<CompareRecord> r = unit(key, seed, i, result);
      if (!r) break;  // stopped
      records_.push_back(*r);
      check_compare_guards(records_);
      write_tables();
    }
    result.records = records_;
    result.summary = summarize_compare(records_);
    result.markdown = compare_markdown(result.summary);
    result.seconds = seconds_since(start_);
    write_tables();
    o_.log(std::string(result.stopped ? "stopped" : "done") + " after " + compare_detail::minutes(result.seconds) +
           "; table in " + (fs::path(o_.out) / "compare.md").string());
    return result;
  }

 private:
  using Clock = std::chrono::steady_clock;
  static double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

  std::string unit_dir(const std::string& key, uint64_t seed) const {
    return (std::filesystem::path(o_.out) / (key + "-seed" + std::to_string(seed))).string();
  }

  // One (row, seed): skipped when its result.json exists; std::nullopt when a signal stopped its training.
  std::optional<CompareRecord> unit(const std::string& key, uint64_t seed, std::size_t index, CompareResult& result) {
    namespace fs = std::filesystem;
    const std::string dir = unit_dir(key, seed), done = (fs::path(dir) / "result.json").string();
    if (fs::exists(done)) {
      o_.log(key + " seed " + std::to_string(seed) + ": finished earlier, skipped");
      try {
        CompareRecord r = compare_record_from_json(strata::io::read_json_file(done));
        if (r.row != key || r.seed != seed) throw std::runtime_error("it records '" + r.row + "' seed " + std::to_string(r.seed));
        return r;
      } catch (const std::exception& e) {
        throw std::runtime_error("compare: '" + done + "' is not this unit's result record (" + e.what() +
                                 "); remove it to run the unit again");
      }
    }
    fs::create_directories(dir);
    const CompareRowSpec& spec = compare_row(key);
    CompareRecord r;
    r.row = key;
    r.seed = seed;
    if (spec.kind == CompareRowKind::Wam) {
      if (!train_unit(spec, seed, dir, index, r, result)) return std::nullopt;
    } else if (spec.kind == CompareRowKind::State) {
      if (!train_state_unit(spec, seed, dir, r, result)) return std::nullopt;
    } else if (spec.kind == CompareRowKind::Ceiling) {
      const auto t0 = Clock::now();
      o_.log(key + ": fitting the " + std::string(to_string(o_.probe.kind)) + " probe on " +
             std::to_string(o_.probe.layouts) + " layouts");
      PerceptionCeilingPolicy p(BowlProbe::fit(ev_, o_.probe), o_.train.spec.horizon);
      closed_loop(p, r);
      r.eval_seconds = seconds_since(t0);
    } else {
      const auto t0 = Clock::now();
      std::unique_ptr<Policy> p;
      if (spec.kind == CompareRowKind::Expert) p = std::make_unique<ExpertChunkPolicy>(o_.train.spec.horizon);
      else p = std::make_unique<ZeroPolicy>(o_.train.spec.horizon);
      closed_loop(*p, r);
      r.eval_seconds = seconds_since(t0);
    }
    strata::io::write_json_file(done, to_json(r));
    o_.log(key + " seed " + std::to_string(seed) + ": ID " + std::to_string(r.id.successes) + "/" +
           std::to_string(r.id.trials) + ", OOD " + std::to_string(r.ood.successes) + "/" +
           std::to_string(r.ood.trials) + (r.trained ? ", open-loop action MSE " + compare_detail::fixed(r.action_mse, 4) : "") +
           " (" + compare_detail::fixed(r.train_seconds + r.eval_seconds, 1) + " s)");
    return r;
  }

  void closed_loop(Policy& p, CompareRecord& r) const {
    const EvalResult id = evaluate(p, id_, o_.train.spec.execute, o_.max_steps, o_.frames);
    const EvalResult ood = evaluate(p, ood_, o_.train.spec.execute, o_.max_steps, o_.frames);
    r.id = domain_outcome(id);
    r.ood = domain_outcome(ood);
    r.replans = 0;
    for (const EvalResult* e : {&id, &ood})
      for (const TrialResult& t : e->trials) r.replans += t.replans;
  }

  // True when a signal stopped a unit's training (recorded in `result`, and said).
  template <class TrainResult>
  bool stopped(const TrainResult& tr, CompareResult& result) const {
    if (!tr.stopped) return false;
    result.stopped = true;
    result.signal = tr.signal;
    o_.log("training stopped by signal " + std::to_string(tr.signal) + "; run the same command again to continue");
    return true;
  }

  // Train (or resume) the row, then evaluate it open and closed loop. False when stopped.
  bool train_unit(const CompareRowSpec& spec, uint64_t seed, const std::string& dir, std::size_t index,
                  CompareRecord& r, CompareResult& result) {
    WamTrainOptions t = o_.train;
    t.ranks = {};  // a unit trains on its rank alone
    t.out = dir;
    t.lam = spec.lam;
    t.latent = spec.latent;
    t.seed = seed;
    t.row = spec.key;
    t.resume = "auto";
    const auto called = Clock::now();
    std::optional<Clock::time_point> first_step;
    int64_t first = 0;
    const std::function<void(int64_t)> user = o_.train.on_step;
    t.on_step = [&](int64_t step) {
      if (user) user(step);
      if (!first_step) {
        first_step = Clock::now();
        first = step;
        return;
      }
      if (!projected_ && step - first == kProjectAfter) project(index, called, *first_step, step);
    };
    o_.log(spec.key + " seed " + std::to_string(seed) + ": training in " + dir);
    const WamTrainResult tr = train_wam(t);
    if (stopped(tr, result)) return false;
    r.train_seconds = seconds_since(called);
    const auto t0 = Clock::now();
    const WamArtifact art = load_wam_artifact(tr.artifact);
    if (art.model->config().latent != spec.latent || art.lam != t.resolved_lam())
      throw std::runtime_error("compare: the artifact '" + tr.artifact + "' is not of row '" + spec.key +
                               "' (lam '" + art.lam + "'); remove its folder and rerun");
    r.trained = true;
    r.artifact = tr.artifact;
    r.steps = tr.steps;
    r.precision = std::string(strata::precision_name(o_.train.precision));
    r.cache_hash = art.cache_hash;
    r.lam = art.lam;
    r.lam_hash = art.lam_hash;
    // Held-out open loop, on the trainer's split and evaluation seed.
    const WamClipSource source(*cache_, art.model->config(),
                               WamDataOptions{.spec = art.spec, .lam = art.lam,
                                              .holdout_fraction = t.holdout_fraction, .split_seed = t.split_seed});
    const WamEval e =
        evaluate_wam(*art.model, source, source.held_out(), o_.eval_clips, o_.policy.euler_steps, t.split_seed);
    r.action_mse = e.action_mse;
    r.action_mse_shuffled_context = e.action_mse_shuffled_context;
    r.mean_predictor_mse = e.mean_predictor_mse;
    r.eval_clips = e.clips;
    // Closed loop, deployed from the artifact and E_v only.
    WamPolicyOptions po = o_.policy;
    po.seed = seed;
    WamPolicy policy(art, ev_, po);
    closed_loop(policy, r);
    if (o_.figures && !id_.empty()) {
      RolloutStripOptions fo;
      fo.execute = o_.train.spec.execute;
      fo.max_steps = o_.max_steps;
      fo.frames = o_.frames;
      save_rollout_strip((std::filesystem::path(dir) / "rollout.png").string(), policy, id_.front(), fo);
    }
    r.eval_seconds = seconds_since(t0);
    return true;
  }

  // A state row: trained with the WAM rows' options on the same demos and
  // their privileged states (regenerated once per comparison), then
  // evaluated open loop on the same held-out clips and closed loop. False when stopped.
  bool train_state_unit(const CompareRowSpec& spec, uint64_t seed, const std::string& dir, CompareRecord& r,
                        CompareResult& result) {
    StateTrainOptions st;
    st.train = o_.train;
    st.train.out = dir;
    st.train.seed = seed;
    st.train.row = spec.key;
    st.train.resume = "auto";
    st.data = o_.data.empty() ? cache_->info().dataset : o_.data;
    st.head = spec.head;
    st.mlp_width = o_.state_mlp_width;
    st.mlp_blocks = o_.state_mlp_blocks;
    if (!o_.state_config.empty()) st.train.config = o_.state_config;
    if (!states_) {
      o_.log("regenerating the privileged states of the demos in '" + st.data + "'");
      states_.emplace(privileged_states(*cache_, st.data));
    }
    st.states = &*states_;
    const auto called = Clock::now();
    o_.log(spec.key + " seed " + std::to_string(seed) + ": training in " + dir);
    const StateTrainResult tr = train_state_policy(st);
    if (stopped(tr, result)) return false;
    r.train_seconds = seconds_since(called);
    const auto t0 = Clock::now();
    const StateArtifact art = load_state_artifact(tr.artifact);
    if (art.model->config().head != spec.head)
      throw std::runtime_error("compare: the artifact '" + tr.artifact + "' is not of row '" + spec.key +
                               "'; remove its folder and rerun");
    r.trained = true;
    r.artifact = tr.artifact;
    r.steps = tr.steps;
    r.precision = std::string(strata::precision_name(o_.train.precision));
    r.cache_hash = art.cache_hash;
    const StateClipSource source(*cache_, *states_, art.spec, st.train.holdout_fraction, st.train.split_seed);
    const StateEval e = evaluate_state_model(*art.model, source, source.held_out(), o_.eval_clips,
                                             o_.policy.euler_steps, st.train.split_seed);
    r.action_mse = e.action_mse;
    r.mean_predictor_mse = e.mean_predictor_mse;
    r.eval_clips = e.clips;
    StatePolicy policy(art, {.euler_steps = o_.policy.euler_steps, .seed = seed});
    closed_loop(policy, r);
    r.eval_seconds = seconds_since(t0);
    return true;
  }

  // The projected total, printed after the first kProjectAfter steps. The
  // evaluation part is bounded above: every trial failing (max_steps /
  // execute replans), each replan timed on a model of the row's preset with
  // random weights.
  void project(std::size_t index, Clock::time_point called, Clock::time_point first_step, int64_t step) {
    projected_ = true;
    const double per_step = seconds_since(first_step) / static_cast<double>(kProjectAfter);
    const int64_t total = o_.train.resolved_steps();
    const double setup = std::chrono::duration<double>(first_step - called).count();
    const double unit_seconds = setup + per_step * static_cast<double>(total);
    int64_t trained_after = 0, evals_left = 0;
    for (std::size_t i = index + 1; i < units_.size(); ++i) {
      if (std::filesystem::exists(std::filesystem::path(unit_dir(units_[i].first, units_[i].second)) / "result.json"))
        continue;
      if (compare_row(units_[i].first).kind == CompareRowKind::Wam) {
        ++trained_after;
        ++evals_left;
      }
    }
    const double eval_bound = eval_seconds_bound();
    const double projected = projected_compare_seconds(seconds_since(start_), per_step * static_cast<double>(total - step),
                                                       trained_after, unit_seconds, evals_left + 1, eval_bound);
    o_.log(std::to_string(kProjectAfter) + " steps took " + compare_detail::fixed(per_step * kProjectAfter, 1) +
           " s; projected total " + compare_detail::minutes(projected) + " (" + std::to_string(trained_after + 1) +
           " WAM units of " + std::to_string(total) + " steps at " + compare_detail::fixed(per_step, 3) +
           " s/step; closed-loop evaluation at most " + compare_detail::minutes(eval_bound) + " per unit)");
  }

  // Upper bound of one WAM unit's closed-loop evaluation: 2n trials that all
  // run max_steps, replanning every `execute` steps, each replan a render plus
  // a WamPolicy::act of the preset's architecture (random weights: the cost
  // does not depend on them).
  double eval_seconds_bound() const {
    WamConfig cfg = wam_preset(o_.train.preset);
    const FrameAutoencoderConfig& e = ev_->config();
    cfg.grid_h = cfg.grid_w = e.grid();
    cfg.video_channels = e.channels;
    cfg.horizon = o_.train.spec.horizon;
    cfg.future_frames = static_cast<int64_t>(o_.train.spec.future_offsets.size());
    strata::Generator gen(0);
    WamArtifact a;
    a.model = std::make_shared<WorldActionModel<float>>(cfg, gen);
    auto unit_stats = [](strata::Shape s) {
      return Standardizer<float>::from_tensors(strata::zeros<float>(s), strata::ones<float>(s), "projection");
    };
    a.stats.video = unit_stats({cfg.video_channels});
    a.stats.latent = unit_stats({cfg.latent_tokens, cfg.latent_dim});
    a.stats.action = unit_stats({cfg.action_dim});
    a.stats.proprio = unit_stats({cfg.proprio_dim});
    a.ev_hash = module_fingerprint(ev_->state_dict());
    const std::vector<Observation> obs = latency_observations(2, o_.frames);
    const auto t0 = Clock::now();
    RobotSim sim(id_.front().config, id_.front().seed);
    render(sim.state(), o_.frames.width, o_.frames.height, o_.frames.render);
    const double render_s = seconds_since(t0);
    const LatencyReport l = measure_wam_latency(a, ev_, obs, o_.policy.euler_steps, 1);
    const double per_replan = render_s + l.cached_ms / 1000.0;
    const double replans = std::ceil(static_cast<double>(o_.max_steps) / static_cast<double>(o_.train.spec.execute));
    return static_cast<double>(id_.size() + ood_.size()) * replans * per_replan;
  }

  void write_tables() const {
    const std::vector<CompareSummary> s = summarize_compare(records_);
    nlohmann::json recs = nlohmann::json::array(), rows = nlohmann::json::array();
    for (const CompareRecord& r : records_) recs.push_back(to_json(r));
    for (const CompareSummary& x : s)
      rows.push_back({{"row", x.row},
                      {"name", x.name},
                      {"seeds", x.seeds},
                      {"id", compare_detail::to_json(x.id)},
                      {"ood", compare_detail::to_json(x.ood)},
                      {"action_mse", compare_detail::number(x.action_mse)},
                      {"action_mse_sd", compare_detail::number(x.action_mse_sd)},
                      {"mean_predictor_mse", compare_detail::number(x.mean_predictor_mse)}});
    const nlohmann::json j = {{"cache", o_.train.cache},
                              {"prior", o_.train.prior},
                              {"ev", o_.ev},
                              {"preset", o_.train.preset},
                              {"steps", o_.train.resolved_steps()},
                              {"precision", std::string(strata::precision_name(o_.train.precision))},
                              {"seeds", o_.resolved_seeds()},
                              {"first_seed", o_.first_seed},
                              {"trials_per_domain", o_.resolved_trials()},
                              {"execute", o_.train.spec.execute},
                              {"horizon", o_.train.spec.horizon},
                              {"euler_steps", o_.policy.euler_steps},
                              {"max_steps", o_.max_steps},
                              {"eval_clips", o_.eval_clips},
                              {"rows", rows},
                              {"records", recs}};
    write_text_atomic((std::filesystem::path(o_.out) / "compare.md").string(), compare_markdown(s));
    strata::io::write_json_file((std::filesystem::path(o_.out) / "compare.json").string(), j);
  }

  static constexpr int64_t kProjectAfter = 20;

  CompareOptions o_;
  std::vector<std::string> rows_;
  std::vector<std::pair<std::string, uint64_t>> units_;  // (row, seed) in run order
  std::vector<RobotScene> id_, ood_;
  std::optional<FeatureCache> cache_;
  std::shared_ptr<FrameAutoencoder<float>> ev_;
  std::optional<std::vector<strata::Tensor<float>>> states_;  // the demos' privileged states (state rows)
  std::vector<CompareRecord> records_;
  Clock::time_point start_;
  bool projected_ = false;
};

inline CompareResult run_compare(const CompareOptions& options) { return CompareRunner(options).run(); }

}  // namespace geolam
