#pragma once
// Writing probe results: the JSON record of a set of table rows and the
// Markdown table, each replaced atomically (common/text_file.hpp), so an
// interrupted run never leaves half a report.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "geolam/common/text_file.hpp"
#include "geolam/probe/probe_results.hpp"

namespace geolam {

inline nlohmann::json rows_to_json(const std::vector<ResultRow>& rows) {
  nlohmann::json out = nlohmann::json::array();
  for (const ResultRow& r : rows) {
    nlohmann::json runs = nlohmann::json::array();
    for (const ProbeResults& p : r.runs) runs.push_back(to_json(p));
    out.push_back({{"name", r.name}, {"runs", runs}});
  }
  return out;
}

}  // namespace geolam
