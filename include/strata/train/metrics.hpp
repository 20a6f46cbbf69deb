#pragma once
/// @file
/// Metrics logs: JSON Lines (one flat object per step or eval) and CSV, each
/// line flushed as it is written so a crashed run keeps its history.
///
/// @code
///   strata::train::MetricsLogger log({.jsonl = "run/metrics.jsonl", .csv = "run/metrics.csv"});
///   log.log(step, "train", {{"loss", loss}, {"lr", lr}});
///   log.log(step, "eval", {{"loss", val_loss}});
/// @endcode
///
/// JSONL lines look like {"step":10,"split":"train","loss":0.25,"lr":0.001};
/// non-finite numbers are written as null (JSON has no NaN).
///
/// CSV: the columns are step, split, then either the columns given up front or
/// the keys of the first row, in that order. A later row may leave columns out
/// (empty cells) but may not bring a key that is not a column: that is a
/// ValueError naming the key, raised before anything is written, so declare
/// every key up front when train and eval rows differ. Appending to an existing
/// CSV reuses its header.
///
/// read_metrics() reads either format back (used by plot.hpp).
#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>
#include <vector>

#include "../core/error.hpp"

namespace strata::train {

/// A number, an integer or a string.
class MetricValue {
 public:
  template <class N>
    requires std::is_arithmetic_v<N>
  MetricValue(N v) {  // NOLINT: implicit, so {{"loss", 0.5}} works
    if constexpr (std::is_floating_point_v<N>)
      v_ = static_cast<double>(v);
    else
      v_ = static_cast<int64_t>(v);
  }
  MetricValue(const char* s) : v_(std::string(s)) {}  // NOLINT
  MetricValue(std::string s) : v_(std::move(s)) {}     // NOLINT

  bool is_number() const { return !std::holds_alternative<std::string>(v_); }
  bool is_string() const { return std::holds_alternative<std::string>(v_); }
  double number() const {
    if (auto* d = std::get_if<double>(&v_)) return *d;
    if (auto* i = std::get_if<int64_t>(&v_)) return static_cast<double>(*i);
    return NAN;
  }
  const std::string& string() const { return std::get<std::string>(v_); }
  /// Shortest text that reads back to the same value.
  std::string text() const {
    if (auto* s = std::get_if<std::string>(&v_)) return *s;
    char buf[32];
    std::to_chars_result r{};
    if (auto* i = std::get_if<int64_t>(&v_)) {
      r = std::to_chars(buf, buf + sizeof buf, *i);
    } else {
      double d = std::get<double>(v_);
      if (std::isnan(d)) return "nan";
      if (std::isinf(d)) return d > 0 ? "inf" : "-inf";
      r = std::to_chars(buf, buf + sizeof buf, d);
    }
    return std::string(buf, r.ptr);
  }
  const std::variant<double, int64_t, std::string>& value() const { return v_; }

 private:
  std::variant<double, int64_t, std::string> v_;
};

using MetricRow = std::vector<std::pair<std::string, MetricValue>>;

namespace detail {
inline std::string json_quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    auto u = static_cast<unsigned char>(c);
    if (c == '"') out += "\\\"";
    else if (c == '\\') out += "\\\\";
    else if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else if (c == '\r') out += "\\r";
    else if (u < 0x20) {
      const char* hex = "0123456789abcdef";
      out += "\\u00";
      out += hex[u >> 4];
      out += hex[u & 15];
    } else {
      out += c;
    }
  }
  return out + "\"";
}
inline std::string json_value(const MetricValue& v) {
  if (v.is_string()) return json_quote(v.string());
  if (!std::isfinite(v.number())) return "null";
  return v.text();
}
inline std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}
inline MetricRow with_step(int64_t step, const std::string& split, const MetricRow& values) {
  MetricRow row;
  row.reserve(values.size() + 2);
  row.emplace_back("step", step);
  row.emplace_back("split", split);
  for (const auto& kv : values) {
    check<ValueError>(kv.first != "step" && kv.first != "split", "MetricsLogger: '", kv.first,
                      "' is reserved (it is filled from the arguments of log())");
    row.push_back(kv);
  }
  return row;
}
}  // namespace detail

/// One JSON object per line.
class JsonlWriter {
 public:
  explicit JsonlWriter(const std::string& path, bool append = false)
      : path_(path), out_(path, append ? std::ios::app : std::ios::trunc) {
    check<IoError>(out_.is_open(), "JsonlWriter: cannot open '", path, "' for writing");
  }
  void write(const MetricRow& row) {
    std::string line = "{";
    for (std::size_t i = 0; i < row.size(); ++i) {
      if (i) line += ",";
      line += detail::json_quote(row[i].first) + ":" + detail::json_value(row[i].second);
    }
    line += "}\n";
    out_ << line;
    out_.flush();
    check<IoError>(out_.good(), "JsonlWriter: writing '", path_, "' failed");
  }

 private:
  std::string path_;
  std::ofstream out_;
};

inline std::vector<std::string> parse_csv_line(const std::string& line);

/// CSV with a fixed header (see the top of this file).
class CsvWriter {
 public:
  explicit CsvWriter(const std::string& path, std::vector<std::string> columns = {}, bool append = false)
      : path_(path), columns_(std::move(columns)) {
    if (append) {
      std::ifstream in(path);
      std::string header;
      if (in && std::getline(in, header) && !header.empty()) {
        if (header.back() == '\r') header.pop_back();
        auto existing = parse_csv_line(header);
        check<ValueError>(columns_.empty() || existing == columns_, "CsvWriter: '", path,
                          "' already has a different header (", header, ")");
        columns_ = std::move(existing);
        header_written_ = true;
      }
    }
    out_.open(path, append ? std::ios::app : std::ios::trunc);
    check<IoError>(out_.is_open(), "CsvWriter: cannot open '", path, "' for writing");
  }

  /// Throws ValueError (and writes nothing) when the row has a key that is not a column.
  void check_row(const MetricRow& row) const {
    if (columns_.empty()) return;
    for (const auto& [k, v] : row) {
      bool known = false;
      for (const auto& c : columns_) known = known || c == k;
      check<ValueError>(known, "CsvWriter: key '", k, "' is not a column of '", path_,
                        "'; columns are fixed by the first row, so declare every key up front");
    }
  }
  void write(const MetricRow& row) {
    check_row(row);
    if (columns_.empty())
      for (const auto& kv : row) columns_.push_back(kv.first);
    std::string text;
    if (!header_written_) {
      for (std::size_t i = 0; i < columns_.size(); ++i) {
        if (i) text += ',';
        text += detail::csv_field(columns_[i]);
      }
      text += "\n";
      header_written_ = true;
    }
    for (std::size_t i = 0; i < columns_.size(); ++i) {
      if (i) text += ",";
      for (const auto& [k, v] : row)
        if (k == columns_[i]) {
          text += detail::csv_field(v.text());
          break;
        }
    }
    text += "\n";
    out_ << text;
    out_.flush();
    check<IoError>(out_.good(), "CsvWriter: writing '", path_, "' failed");
  }
  const std::vector<std::string>& columns() const { return columns_; }

 private:
  std::string path_;
  std::vector<std::string> columns_;
  std::ofstream out_;
  bool header_written_ = false;
};

struct MetricsOptions {
  std::string jsonl{};              // empty = no JSONL file
  std::string csv{};                // empty = no CSV file
  std::vector<std::string> columns{};  // CSV value columns (after step, split); empty = the first row's keys
  bool append = false;              // resume: keep what is there
};

class MetricsLogger {
 public:
  explicit MetricsLogger(const MetricsOptions& o) {
    if (!o.jsonl.empty()) jsonl_.emplace_back(o.jsonl, o.append);
    if (!o.csv.empty()) {
      std::vector<std::string> cols;
      if (!o.columns.empty()) {
        cols = {"step", "split"};
        cols.insert(cols.end(), o.columns.begin(), o.columns.end());
      }
      csv_.emplace_back(o.csv, cols, o.append);
    }
  }
  void log(int64_t step, const std::string& split, const MetricRow& values) {
    MetricRow row = detail::with_step(step, split, values);
    for (auto& c : csv_) c.check_row(row);  // before either file is touched
    for (auto& j : jsonl_) j.write(row);
    for (auto& c : csv_) c.write(row);
  }

 private:
  std::vector<JsonlWriter> jsonl_;  // zero or one
  std::vector<CsvWriter> csv_;
};

// ---- reading back

/// Splits one CSV record (RFC 4180 quoting; no embedded newlines).
inline std::vector<std::string> parse_csv_line(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (std::size_t i = 0; i < line.size(); ++i) {
    char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  check<IoError>(!quoted, "parse_csv_line: unterminated quote in '", line, "'");
  return out;
}

namespace detail {
// A number if the whole text is one, else a string.
inline MetricValue parse_metric_text(const std::string& s) {
  if (s == "nan") return NAN;
  if (s == "inf") return INFINITY;
  if (s == "-inf") return -INFINITY;
  int64_t i = 0;
  auto ri = std::from_chars(s.data(), s.data() + s.size(), i);
  if (!s.empty() && ri.ec == std::errc() && ri.ptr == s.data() + s.size()) return i;
  double d = 0;
  auto rd = std::from_chars(s.data(), s.data() + s.size(), d);
  if (!s.empty() && rd.ec == std::errc() && rd.ptr == s.data() + s.size()) return d;
  return s;
}

// A flat JSON object: string keys; values number, string, true/false, null
// (null reads as NaN). Anything else is an IoError.
class FlatJsonParser {
 public:
  FlatJsonParser(const std::string& s, int64_t line) : s_(s), line_(line) {}
  MetricRow parse() {
    MetricRow row;
    ws();
    expect('{');
    ws();
    if (peek() == '}') {
      ++i_;
    } else {
      while (true) {
        ws();
        std::string key = str();
        ws();
        expect(':');
        ws();
        row.emplace_back(std::move(key), value());
        ws();
        if (peek() == ',') {
          ++i_;
          continue;
        }
        expect('}');
        break;
      }
    }
    ws();
    if (i_ != s_.size()) fail("trailing characters after the object");
    return row;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw IoError(strata::detail::cat("read_metrics: line ", line_, ", column ", i_ + 1, ": ", what));
  }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\r' || s_[i_] == '\n')) ++i_;
  }
  void expect(char c) {
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++i_;
  }
  std::string str() {
    expect('"');
    std::string out;
    while (true) {
      if (i_ >= s_.size()) fail("unterminated string");
      char c = s_[i_++];
      if (c == '"') return out;
      if (c != '\\') {
        out += c;
        continue;
      }
      if (i_ >= s_.size()) fail("unterminated escape");
      char e = s_[i_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'n': out += '\n'; break;
        case 't': out += '\t'; break;
        case 'r': out += '\r'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'u': {
          if (i_ + 4 > s_.size()) fail("short \\u escape");
          unsigned cp = 0;
          auto r = std::from_chars(s_.data() + i_, s_.data() + i_ + 4, cp, 16);
          if (r.ptr != s_.data() + i_ + 4) fail("bad \\u escape");
          i_ += 4;
          // UTF-8 for the basic plane (surrogate pairs are kept as two code units).
          if (cp < 0x80) {
            out += static_cast<char>(cp);
          } else if (cp < 0x800) {
            out += static_cast<char>(0xC0 | (cp >> 6));
            out += static_cast<char>(0x80 | (cp & 0x3F));
          } else {
            out += static_cast<char>(0xE0 | (cp >> 12));
            out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
            out += static_cast<char>(0x80 | (cp & 0x3F));
          }
          break;
        }
        default: fail(std::string("bad escape '\\") + e + "'");
      }
    }
  }
  MetricValue value() {
    char c = peek();
    if (c == '"') return str();
    if (s_.compare(i_, 4, "null") == 0) {
      i_ += 4;
      return NAN;
    }
    if (s_.compare(i_, 4, "true") == 0) {
      i_ += 4;
      return int64_t{1};
    }
    if (s_.compare(i_, 5, "false") == 0) {
      i_ += 5;
      return int64_t{0};
    }
    std::size_t j = i_;
    while (j < s_.size() && std::string_view("+-0123456789.eE").find(s_[j]) != std::string_view::npos) ++j;
    if (j == i_) fail(c == '{' || c == '[' ? "nested values are not supported" : "expected a value");
    MetricValue v = parse_metric_text(s_.substr(i_, j - i_));
    if (v.is_string()) fail("bad number");
    i_ = j;
    return v;
  }

  const std::string& s_;
  int64_t line_;
  std::size_t i_ = 0;
};
}  // namespace detail

/// Reads a metrics file written by MetricsLogger (".csv" by extension, else
/// JSON Lines). CSV cells left empty are omitted from their row.
inline std::vector<MetricRow> read_metrics(const std::string& path) {
  std::ifstream in(path);
  check<IoError>(static_cast<bool>(in), "read_metrics: cannot open '", path, "'");
  const bool csv = path.size() >= 4 && path.compare(path.size() - 4, 4, ".csv") == 0;
  std::vector<MetricRow> rows;
  std::vector<std::string> header;
  std::string line;
  int64_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    if (!csv) {
      rows.push_back(detail::FlatJsonParser(line, n).parse());
      continue;
    }
    auto fields = parse_csv_line(line);
    if (header.empty()) {
      header = std::move(fields);
      continue;
    }
    check<IoError>(fields.size() == header.size(), "read_metrics: line ", n, " of '", path, "' has ", fields.size(),
                   " fields but the header has ", header.size());
    MetricRow row;
    for (std::size_t i = 0; i < fields.size(); ++i)
      if (!fields[i].empty()) row.emplace_back(header[i], detail::parse_metric_text(fields[i]));
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace strata::train
