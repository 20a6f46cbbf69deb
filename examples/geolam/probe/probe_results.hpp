#pragma once
// The numbers of one probe run (one encoder, one seed), their JSON form, and
// the ablation table: one row per variant, each cell the mean ± standard
// deviation over the row's seeds (sample deviation, n − 1; no ± with one seed).
//
//   | Variant | Robot MSE ↓ | Human MSE ↓ | ... | Seeds |
//   |---|---:|---:|...|---:|
//   | full GeoLAM | 0.412 ± 0.013 | ... | 2 |
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace geolam {

struct ProbeResults {
  // Regression probe: MSE on standardized validation targets (LARYBench's metric).
  double robot_mse = std::nan(""), human_mse = std::nan("");
  // NLopt linear probe, same metric.
  double robot_linear_mse = std::nan(""), human_linear_mse = std::nan("");
  // Attentive probe: top-1 accuracy in [0, 1]; avg = (human + robot) / 2.
  double human_accuracy = std::nan(""), robot_accuracy = std::nan(""), avg_accuracy = std::nan("");
  // Paired-confounder test (confounder_pairs.hpp): how far one changed
  // confounder moves the code, relative to a different motion; per change and
  // their mean. NaN where the unit has no encoder or the test did not run.
  double confounder_table = std::nan(""), confounder_light = std::nan(""), confounder_shake = std::nan("");
  double confounder_mean = std::nan("");
  int64_t robot_train = 0, robot_val = 0, human_train = 0, human_val = 0;
  uint64_t seed = 0;
  double seconds = 0;
};

namespace probe_detail {
inline nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }
inline double number_from(const nlohmann::json& j, const char* key) {
  return j.contains(key) && j[key].is_number() ? j[key].get<double>() : std::nan("");
}
}  // namespace probe_detail

inline nlohmann::json to_json(const ProbeResults& r) {
  using probe_detail::number_or_null;
  return {{"robot_mse", number_or_null(r.robot_mse)},
          {"human_mse", number_or_null(r.human_mse)},
          {"robot_linear_mse", number_or_null(r.robot_linear_mse)},
          {"human_linear_mse", number_or_null(r.human_linear_mse)},
          {"human_accuracy", number_or_null(r.human_accuracy)},
          {"robot_accuracy", number_or_null(r.robot_accuracy)},
          {"avg_accuracy", number_or_null(r.avg_accuracy)},
          {"confounder_table", number_or_null(r.confounder_table)},
          {"confounder_light", number_or_null(r.confounder_light)},
          {"confounder_shake", number_or_null(r.confounder_shake)},
          {"confounder_mean", number_or_null(r.confounder_mean)},
          {"robot_train", r.robot_train},
          {"robot_val", r.robot_val},
          {"human_train", r.human_train},
          {"human_val", r.human_val},
          {"seed", r.seed},
          {"seconds", r.seconds}};
}

inline ProbeResults probe_results_from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw std::runtime_error("probe results: expected a JSON object, got " + std::string(j.type_name()));
  using probe_detail::number_from;
  ProbeResults r;
  r.robot_mse = number_from(j, "robot_mse");
  r.human_mse = number_from(j, "human_mse");
  r.robot_linear_mse = number_from(j, "robot_linear_mse");
  r.human_linear_mse = number_from(j, "human_linear_mse");
  r.human_accuracy = number_from(j, "human_accuracy");
  r.robot_accuracy = number_from(j, "robot_accuracy");
  r.avg_accuracy = number_from(j, "avg_accuracy");
  r.confounder_table = number_from(j, "confounder_table");
  r.confounder_light = number_from(j, "confounder_light");
  r.confounder_shake = number_from(j, "confounder_shake");
  r.confounder_mean = number_from(j, "confounder_mean");
  r.robot_train = j.value("robot_train", int64_t{0});
  r.robot_val = j.value("robot_val", int64_t{0});
  r.human_train = j.value("human_train", int64_t{0});
  r.human_val = j.value("human_val", int64_t{0});
  r.seed = j.value("seed", uint64_t{0});
  r.seconds = j.value("seconds", 0.0);
  return r;
}

// One table row: a variant and its runs, one per seed.
struct ResultRow {
  std::string name;
  std::vector<ProbeResults> runs;
};

struct MeanSpread {
  double mean = std::nan(""), spread = std::nan("");  // spread: sample std (NaN with < 2 finite values)
  int count = 0;                                      // finite values
};

inline MeanSpread mean_spread(const std::vector<double>& values) {
  MeanSpread m;
  double s = 0;
  for (double v : values)
    if (std::isfinite(v)) {
      s += v;
      ++m.count;
    }
  if (m.count == 0) return m;
  m.mean = s / m.count;
  if (m.count < 2) return m;
  double ss = 0;
  for (double v : values)
    if (std::isfinite(v)) ss += (v - m.mean) * (v - m.mean);
  m.spread = std::sqrt(ss / (m.count - 1));
  return m;
}

// "0.412 ± 0.013", "0.412" with one value, "–" with none; scale multiplies both (100 for percent).
inline std::string format_mean_spread(const MeanSpread& m, int digits, double scale = 1.0) {
  if (m.count == 0) return "–";
  char buf[64];
  if (std::isfinite(m.spread))
    std::snprintf(buf, sizeof buf, "%.*f ± %.*f", digits, m.mean * scale, digits, m.spread * scale);
  else
    std::snprintf(buf, sizeof buf, "%.*f", digits, m.mean * scale);
  return buf;
}

// One column of a results table: a ProbeResults field, its decimals, and a
// scale for both (100 for percent).
struct ResultColumn {
  const char* title;
  double ProbeResults::*field;
  int digits;
  double scale;
};

// A table in GitHub Markdown: one row per variant, each cell the mean ±
// spread of the column over the row's seeds, and the seed count.
inline std::string markdown_columns(const std::vector<ResultRow>& rows, const std::vector<ResultColumn>& columns) {
  // Appended piece by piece (GCC 12 warns falsely about `"x" + std::string` chains).
  std::string out = "| Variant |", rule = "|---|";
  for (const ResultColumn& c : columns) {
    out.append(" ").append(c.title).append(" |");
    rule.append("---:|");
  }
  out.append(" Seeds |\n").append(rule).append("---:|\n");
  for (const ResultRow& row : rows) {
    out.append("| ").append(row.name).append(" |");
    for (const ResultColumn& c : columns) {
      std::vector<double> v;
      for (const ProbeResults& r : row.runs) v.push_back(r.*(c.field));
      out.append(" ").append(format_mean_spread(mean_spread(v), c.digits, c.scale)).append(" |");
    }
    out.append(" ").append(std::to_string(row.runs.size())).append(" |\n");
  }
  return out;
}

// The ablation table: MSE columns with 3 decimals, accuracies in percent with 1.
inline std::string markdown_table(const std::vector<ResultRow>& rows) {
  return markdown_columns(rows, {
                                    {"Robot MSE ↓", &ProbeResults::robot_mse, 3, 1.0},
                                    {"Human MSE ↓", &ProbeResults::human_mse, 3, 1.0},
                                    {"Robot linear MSE ↓", &ProbeResults::robot_linear_mse, 3, 1.0},
                                    {"Human linear MSE ↓", &ProbeResults::human_linear_mse, 3, 1.0},
                                    {"Human acc. % ↑", &ProbeResults::human_accuracy, 1, 100.0},
                                    {"Robot acc. % ↑", &ProbeResults::robot_accuracy, 1, 100.0},
                                    {"Avg acc. % ↑", &ProbeResults::avg_accuracy, 1, 100.0},
                                });
}

// The paired-confounder table: the distance ratio per changed confounder and
// their mean (0: the change does not move the code; 1: as far as another motion).
inline std::string markdown_confounder_table(const std::vector<ResultRow>& rows) {
  return markdown_columns(rows, {
                                    {"Table covering ↓", &ProbeResults::confounder_table, 3, 1.0},
                                    {"Light drift ↓", &ProbeResults::confounder_light, 3, 1.0},
                                    {"Camera shake ↓", &ProbeResults::confounder_shake, 3, 1.0},
                                    {"Mean ↓", &ProbeResults::confounder_mean, 3, 1.0},
                                });
}

}  // namespace geolam
