#pragma once
// The records of the closed-loop comparison (wam_compare.hpp runs it): the
// rows, one (row, seed) unit's outcome and its result.json, the guards that
// keep the rows comparable (the trained rows share the cached-feature hash and the step
// count, row 3's E_la hash differs from row 1's, every row met the same
// scenes), and the summary table with Wilson 95 % intervals.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "geolam/wam/feature_cache.hpp"
#include "geolam/world/rollout.hpp"
#include "geolam/world/wilson.hpp"

namespace geolam {

// ---------------------------------------------------------------- rows

// Wam: a world-action model trained per seed; State: a state-conditioned
// model (state_action_model.hpp) trained per seed on the same demos; Ceiling:
// the perception ceiling (perception_ceiling.hpp), deterministic per E_v;
// Expert and Zero: the reference policies.
enum class CompareRowKind { Wam, Expert, Zero, State, Ceiling };

struct CompareRowSpec {
  std::string key;   // folder name and --rows value
  std::string name;  // table row
  CompareRowKind kind = CompareRowKind::Wam;
  std::string lam;   // the cache LAM of Z* (WAM rows); empty: the baseline without latent tokens
  bool latent = true;
  std::string head;  // State rows: "flow" or "mse" (StateTrainOptions::head)
  bool in_default = true;  // run when --rows is not given
};

// Rows trained per seed (the others are deterministic and run once).
inline bool trained_per_seed(CompareRowKind k) { return k == CompareRowKind::Wam || k == CompareRowKind::State; }

// In table order. Rows 1 and 3 are "ours" and "ours-pixel-lam". The rows
// that bound the result (the privileged-state rows and the perception
// ceiling) run only when named in --rows: the ceiling's probe alone takes
// longer to fit than the demo's whole comparison.
inline const std::vector<CompareRowSpec>& compare_rows() {
  using K = CompareRowKind;
  static const std::vector<CompareRowSpec> rows = {
      {"ours", "Ours (GeoLAM Z*)", K::Wam, "geolam", true, "", true},
      {"fast-wam", "Fast-WAM-style (no latent tokens)", K::Wam, "", false, "", true},
      {"ours-pixel-lam", "Ours, pixel-only LAM Z*", K::Wam, "pixel", true, "", true},
      {"state-flow", "Privileged state, flow head (imitation ceiling)", K::State, "", false, "flow", false},
      {"state-mse", "Privileged state, MSE MLP (diagnostic)", K::State, "", false, "mse", false},
      {"ceiling", "Perception ceiling (E_v probe, expert control)", K::Ceiling, "", false, "", false},
      {"expert", "Scripted expert (ceiling)", K::Expert, "", false, "", true},
      {"zero", "Zero action (floor)", K::Zero, "", false, "", true},
  };
  return rows;
}

inline const CompareRowSpec& compare_row(const std::string& key) {
  for (const CompareRowSpec& r : compare_rows())
    if (r.key == key) return r;
  std::string keys;
  for (const CompareRowSpec& r : compare_rows()) keys += (keys.empty() ? "" : ", ") + r.key;
  throw std::invalid_argument("compare: unknown row '" + key + "'; the rows are " + keys);
}

// ---------------------------------------------------------------- records

struct DomainOutcome {
  int64_t trials = 0, successes = 0;
  double success_rate = 0.0;
  Interval ci95{0.0, 1.0};  // Wilson
  double mean_time = std::numeric_limits<double>::quiet_NaN();  // simulated seconds, successful trials only
  // The graded signals of EvalResult (every learned row scores 0 % success,
  // and a rate of 0 says nothing about how close it got): trials in which the
  // bowl was grasped, and the mean over all trials of the closest horizontal
  // approach of the end effector to the bowl's axis (metres; the capture
  // funnel's radii are 2.4 and about 3 cm). NaN: a record written before these were kept.
  int64_t grasps = 0;
  double mean_closest_approach = std::numeric_limits<double>::quiet_NaN();
  // Failed trials by the phase they failed in (EvalResult::failures); false:
  // a record written before these were kept.
  std::array<int64_t, kFailurePhases> failures{};
  bool failures_known = false;
};

inline DomainOutcome domain_outcome(const EvalResult& r) {
  DomainOutcome d;
  d.trials = static_cast<int64_t>(r.trials.size());
  d.successes = r.successes;
  d.success_rate = r.success_rate;
  d.ci95 = r.ci95;
  d.mean_time = r.mean_time;
  d.grasps = r.grasps;
  d.mean_closest_approach = r.mean_closest_approach;
  d.failures = r.failures;
  d.failures_known = true;
  return d;
}

// One finished (row, seed): <out>/<row>-seed<k>/result.json.
struct CompareRecord {
  std::string row;  // CompareRowSpec::key
  uint64_t seed = 0;
  bool trained = false;  // a WAM row (the guards apply to these)
  std::string cache_hash, lam, lam_hash, artifact;
  int64_t steps = 0;
  std::string precision = "fp32";  // of the trained row's matrix products (strata::precision_name)
  DomainOutcome id, ood;
  double action_mse = std::numeric_limits<double>::quiet_NaN();  // held-out open loop, standardized
  double action_mse_shuffled_context = action_mse, mean_predictor_mse = action_mse;
  int64_t eval_clips = 0;
  int64_t replans = 0;  // closed-loop replanning steps over both domains
  double train_seconds = 0.0, eval_seconds = 0.0;
};

namespace compare_detail {

inline nlohmann::json number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }
inline double number(const nlohmann::json& j, const char* key) {
  if (!j.contains(key) || j.at(key).is_null()) return std::numeric_limits<double>::quiet_NaN();
  return j.at(key).get<double>();
}
// {"reach": n, "grasp": n, "carry": n, "place": n}, or null when not known.
inline nlohmann::json failures_to_json(const DomainOutcome& d) {
  if (!d.failures_known) return nullptr;
  nlohmann::json j = nlohmann::json::object();
  for (int p = 0; p < kFailurePhases; ++p)
    j[to_string(static_cast<FailurePhase>(p))] = d.failures[static_cast<std::size_t>(p)];
  return j;
}
inline nlohmann::json to_json(const DomainOutcome& d) {
  return {{"trials", d.trials},
          {"successes", d.successes},
          {"success_rate", d.success_rate},
          {"ci95_lo", d.ci95.lo},
          {"ci95_hi", d.ci95.hi},
          {"mean_time", number(d.mean_time)},
          {"grasps", d.grasps},
          {"mean_closest_approach", number(d.mean_closest_approach)},
          {"failures", failures_to_json(d)}};
}
inline DomainOutcome domain_from_json(const nlohmann::json& j) {
  DomainOutcome d;
  d.trials = j.at("trials").get<int64_t>();
  d.successes = j.at("successes").get<int64_t>();
  d.success_rate = j.at("success_rate").get<double>();
  d.ci95 = {j.at("ci95_lo").get<double>(), j.at("ci95_hi").get<double>()};
  d.mean_time = number(j, "mean_time");
  // A result.json written before the graded signals has neither key; it still
  // loads (its folder is a finished unit and is not rerun), with grasps 0 and
  // the closest approach NaN. The NaN marks both as unknown: the pooled table
  // shows "—" for that domain rather than a grasp count of 0.
  d.grasps = j.contains("grasps") ? j.at("grasps").get<int64_t>() : 0;
  d.mean_closest_approach = number(j, "mean_closest_approach");
  // Likewise the failure phases: absent or null in an older record.
  if (j.contains("failures") && j.at("failures").is_object()) {
    for (int p = 0; p < kFailurePhases; ++p)
      d.failures[static_cast<std::size_t>(p)] = j.at("failures").at(to_string(static_cast<FailurePhase>(p))).get<int64_t>();
    d.failures_known = true;
  }
  return d;
}

inline std::string minutes(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f min", s / 60.0);
  return buf;
}

inline std::string fixed(double v, int digits);
// "3 / 1 / 0 / 2": failed trials per phase, "—" when a pooled unit predates them.
inline std::string failure_phases(const DomainOutcome& d) {
  if (!d.failures_known) return "—";
  std::string out;
  for (int p = 0; p < kFailurePhases; ++p)
    out.append(p > 0 ? " / " : "").append(std::to_string(d.failures[static_cast<std::size_t>(p)]));
  return out;
}

inline std::string fixed(double v, int digits) {
  if (!std::isfinite(v)) return "—";
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace compare_detail

inline nlohmann::json to_json(const CompareRecord& r) {
  using compare_detail::number;
  return {{"row", r.row},
          {"seed", r.seed},
          {"trained", r.trained},
          {"cache_hash", r.cache_hash},
          {"lam", r.lam},
          {"lam_hash", r.lam_hash},
          {"artifact", r.artifact},
          {"steps", r.steps},
          {"precision", r.precision},
          {"id", compare_detail::to_json(r.id)},
          {"ood", compare_detail::to_json(r.ood)},
          {"action_mse", number(r.action_mse)},
          {"action_mse_shuffled_context", number(r.action_mse_shuffled_context)},
          {"mean_predictor_mse", number(r.mean_predictor_mse)},
          {"eval_clips", r.eval_clips},
          {"replans", r.replans},
          {"train_seconds", r.train_seconds},
          {"eval_seconds", r.eval_seconds}};
}

inline CompareRecord compare_record_from_json(const nlohmann::json& j) {
  using compare_detail::number;
  CompareRecord r;
  r.row = j.at("row").get<std::string>();
  r.seed = j.at("seed").get<uint64_t>();
  r.trained = j.at("trained").get<bool>();
  r.cache_hash = j.at("cache_hash").get<std::string>();
  r.lam = j.at("lam").get<std::string>();
  r.lam_hash = j.at("lam_hash").get<std::string>();
  r.artifact = j.at("artifact").get<std::string>();
  r.steps = j.at("steps").get<int64_t>();
  r.precision = j.value("precision", std::string("fp32"));  // units written before bf16 existed trained in fp32
  r.id = compare_detail::domain_from_json(j.at("id"));
  r.ood = compare_detail::domain_from_json(j.at("ood"));
  r.action_mse = number(j, "action_mse");
  r.action_mse_shuffled_context = number(j, "action_mse_shuffled_context");
  r.mean_predictor_mse = number(j, "mean_predictor_mse");
  r.eval_clips = j.at("eval_clips").get<int64_t>();
  r.replans = j.at("replans").get<int64_t>();
  r.train_seconds = j.at("train_seconds").get<double>();
  r.eval_seconds = j.at("eval_seconds").get<double>();
  return r;
}

// ---------------------------------------------------------------- guards

// A fair comparison: rows share the cached-feature hash, step count and precision, row
// 3's E_la hash differs from row 1's (else it repeats ours), and every row met
// the same scenes (the same trial counts). Throws std::runtime_error naming the units.
inline void check_compare_guards(const std::vector<CompareRecord>& records) {
  auto unit = [](const CompareRecord& r) { return "'" + r.row + "' seed " + std::to_string(r.seed); };
  // "the same seeded scenes for every row": evaluation_scenes(domain, n) with one n.
  for (const CompareRecord& r : records)
    if (r.id.trials != records.front().id.trials || r.ood.trials != records.front().ood.trials)
      throw std::runtime_error("compare: " + unit(r) + " ran " + std::to_string(r.id.trials) + " + " +
                               std::to_string(r.ood.trials) + " trials but " + unit(records.front()) + " " +
                               std::to_string(records.front().id.trials) + " + " +
                               std::to_string(records.front().ood.trials) +
                               "; every row meets the same scenes (remove the stale unit folder or keep --trials)");
  const CompareRecord* first = nullptr;
  for (const CompareRecord& r : records) {
    if (!r.trained) continue;
    if (first == nullptr) {
      first = &r;
      continue;
    }
    if (r.cache_hash != first->cache_hash)
      throw std::runtime_error("compare: " + unit(r) + " was trained on the feature cache '" + r.cache_hash + "' but " +
                               unit(*first) + " on '" + first->cache_hash +
                               "'; every row must use the same cache (remove the stale unit folder and rerun)");
    if (r.steps != first->steps)
      throw std::runtime_error("compare: " + unit(r) + " trained " + std::to_string(r.steps) + " steps but " +
                               unit(*first) + " " + std::to_string(first->steps) +
                               "; every row gets the same step count (remove the stale unit folder and rerun)");
    if (r.precision != first->precision)
      throw std::runtime_error("compare: " + unit(r) + " was trained in " + r.precision + " but " + unit(*first) +
                               " in " + first->precision +
                               "; every row trains in one precision (rerun with that --precision, or remove the "
                               "stale unit folder)");
  }
  for (const CompareRecord& p : records) {
    if (p.row != "ours-pixel-lam") continue;
    if (p.lam_hash.empty())
      throw std::runtime_error("compare: " + unit(p) + " names no E_la hash; it must be trained on a LAM's Z*");
    for (const CompareRecord& o : records)
      if (o.row == "ours" && o.lam_hash == p.lam_hash)
        throw std::runtime_error("compare: " + unit(p) + " used the same E_la (hash '" + p.lam_hash + "') as " +
                                 unit(o) +
                                 "; row 3 needs the pixel-only LAM's encoder: export it (geolam_lam train with the "
                                 "pixel objective) and build the cache with both LAMs");
  }
}

// The same guard on the cache, before anything is trained: both LAMs present and different.
inline void check_compare_cache(const FeatureCacheInfo& info, const std::vector<std::string>& rows) {
  auto has = [&](const char* key) { return std::find(rows.begin(), rows.end(), key) != rows.end(); };
  for (const std::string& key : rows) {
    const CompareRowSpec& s = compare_row(key);
    if (s.kind == CompareRowKind::Wam && !s.lam.empty() && !info.lam_hash.count(s.lam))
      throw std::runtime_error("compare: row '" + key + "' needs the Z* of the LAM '" + s.lam +
                               "' but the feature cache has none; build the cache with that encoder");
  }
  if (has("ours") && has("ours-pixel-lam") && info.lam_hash.at("geolam") == info.lam_hash.at("pixel"))
    throw std::runtime_error("compare: the cache's 'geolam' and 'pixel' LAMs have the same E_la hash '" +
                             info.lam_hash.at("geolam") +
                             "'; row 3 needs the pixel-only LAM's encoder, not a copy of the full one");
}

// ---------------------------------------------------------------- the table

struct CompareSummary {
  std::string row, name;
  int64_t seeds = 0;
  DomainOutcome id, ood;  // pooled over seeds
  double action_mse = std::numeric_limits<double>::quiet_NaN(), action_mse_sd = action_mse;  // over seeds
  double mean_predictor_mse = action_mse;
};

// Records -> one summary per row present, in compare_rows() order.
inline std::vector<CompareSummary> summarize_compare(const std::vector<CompareRecord>& records) {
  std::vector<CompareSummary> out;
  for (const CompareRowSpec& spec : compare_rows()) {
    CompareSummary s;
    s.row = spec.key;
    s.name = spec.name;
    double time_sum[2] = {0, 0}, approach_sum[2] = {0, 0};
    bool approach_known[2] = {true, true}, failures_known[2] = {true, true};
    std::vector<double> mse, mean_mse;
    for (const CompareRecord& r : records) {
      if (r.row != spec.key) continue;
      ++s.seeds;
      DomainOutcome* pooled[2] = {&s.id, &s.ood};
      const DomainOutcome* unit[2] = {&r.id, &r.ood};
      for (int d = 0; d < 2; ++d) {
        pooled[d]->trials += unit[d]->trials;
        pooled[d]->successes += unit[d]->successes;
        if (unit[d]->successes > 0) time_sum[d] += unit[d]->mean_time * static_cast<double>(unit[d]->successes);
        pooled[d]->grasps += unit[d]->grasps;
        for (int p = 0; p < kFailurePhases; ++p)
          pooled[d]->failures[static_cast<std::size_t>(p)] += unit[d]->failures[static_cast<std::size_t>(p)];
        failures_known[d] = failures_known[d] && unit[d]->failures_known;
        // The mean over all pooled trials: each unit's mean weighted by its trials.
        if (unit[d]->trials > 0) {
          if (std::isfinite(unit[d]->mean_closest_approach))
            approach_sum[d] += unit[d]->mean_closest_approach * static_cast<double>(unit[d]->trials);
          else
            approach_known[d] = false;  // a unit from before the graded signals: the pool is unknown
        }
      }
      if (std::isfinite(r.action_mse)) mse.push_back(r.action_mse);
      if (std::isfinite(r.mean_predictor_mse)) mean_mse.push_back(r.mean_predictor_mse);
    }
    if (s.seeds == 0) continue;
    DomainOutcome* pooled[2] = {&s.id, &s.ood};
    for (int d = 0; d < 2; ++d) {
      DomainOutcome& p = *pooled[d];
      p.success_rate = p.trials > 0 ? static_cast<double>(p.successes) / static_cast<double>(p.trials) : 0.0;
      p.ci95 = wilson_interval(static_cast<long>(p.successes), static_cast<long>(p.trials));
      if (p.successes > 0) p.mean_time = time_sum[d] / static_cast<double>(p.successes);
      if (approach_known[d] && p.trials > 0) p.mean_closest_approach = approach_sum[d] / static_cast<double>(p.trials);
      p.failures_known = failures_known[d];
    }
    if (!mse.empty()) {
      double m = 0, v = 0;
      for (double x : mse) m += x;
      m /= static_cast<double>(mse.size());
      for (double x : mse) v += (x - m) * (x - m);
      s.action_mse = m;
      s.action_mse_sd = mse.size() > 1 ? std::sqrt(v / static_cast<double>(mse.size() - 1)) : 0.0;
    }
    if (!mean_mse.empty()) s.mean_predictor_mse = mean_mse.front();  // the same held-out clips for every WAM row
    out.push_back(s);
  }
  return out;
}

inline std::string compare_markdown(const std::vector<CompareSummary>& rows) {
  using compare_detail::failure_phases;
  using compare_detail::fixed;
  auto success = [](const DomainOutcome& d) {
    return fixed(100.0 * d.success_rate, 1) + " % [" + fixed(100.0 * d.ci95.lo, 1) + ", " +
           fixed(100.0 * d.ci95.hi, 1) + "] (" + std::to_string(d.successes) + "/" + std::to_string(d.trials) + ")";
  };
  // Grasps and closest approach: "—" where a pooled unit predates them.
  auto grasps = [](const DomainOutcome& d) {
    return std::isfinite(d.mean_closest_approach) ? std::to_string(d.grasps) : std::string("—");
  };
  std::string md =
      "| Row | ID success [95 % CI] | OOD success [95 % CI] | ID time (s) | OOD time (s) | Grasps ID / OOD | "
      "Closest approach ID / OOD (cm) | ID failed in reach / grasp / carry / place | Open-loop action MSE | "
      "Seeds |\n|---|---|---|---|---|---|---|---|---|---|\n";
  double mean_predictor = std::numeric_limits<double>::quiet_NaN();
  for (const CompareSummary& r : rows) {
    const std::string mse =
        std::isfinite(r.action_mse)
            ? fixed(r.action_mse, 4) + (r.seeds > 1 ? " ± " + fixed(r.action_mse_sd, 4) : std::string())
            : std::string("—");
    md += "| " + r.name + " | " + success(r.id) + " | " + success(r.ood) + " | " + fixed(r.id.mean_time, 2) + " | " +
          fixed(r.ood.mean_time, 2) + " | " + grasps(r.id) + " / " + grasps(r.ood) + " | " +
          fixed(100.0 * r.id.mean_closest_approach, 1) + " / " + fixed(100.0 * r.ood.mean_closest_approach, 1) +
          " | " + failure_phases(r.id) + " | " + mse + " | " + std::to_string(r.seeds) + " |\n";
    if (std::isfinite(r.mean_predictor_mse)) mean_predictor = r.mean_predictor_mse;
  }
  md += "\nSuccess pooled over seeds with the Wilson 95 % interval; time: mean simulated seconds over successful "
        "trials; grasps: trials in which the bowl was held; closest approach: the least horizontal distance of the "
        "end effector to the bowl's axis before any grasp, mean over all trials (the capture funnel's radii are "
        "2.4 cm along the pads and about 3 cm along the closing axis; 1.2 cm in the strict variant); failed in: "
        "the failed ID trials by the phase they stopped in (never inside the capture funnel, never held the bowl, "
        "never brought it over the goal, did not set it down); open-loop MSE: held-out clips, standardized actions, valid steps only (mean ± sd over seeds)";
  if (std::isfinite(mean_predictor)) md += "; the mean predictor's MSE on the same clips is " + fixed(mean_predictor, 4);
  return md + ".\n";
}

}  // namespace geolam
