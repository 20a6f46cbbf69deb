#pragma once
// CLI11 checks shared by the GeoLAM programs (geolam_pretrain_gfm, geolam_lam,
// geolam_wam). CLI11's own number validators print their range
// as a 300-digit double and accept "-3" for an unsigned option (it wraps);
// these say plainly what was expected and what came.
#include <CLI/CLI.hpp>

#include <cstdint>
#include <exception>
#include <string>

namespace geolam::cli {

// An integer >= lo, written in full ("12x" is rejected, not read as 12).
inline CLI::Validator at_least(int64_t lo) {
  return CLI::Validator(
      [lo](std::string& s) -> std::string {
        std::size_t used = 0;
        try {
          if (std::stoll(s, &used) >= lo && used == s.size()) return "";
        } catch (const std::exception&) {
        }
        return "expected an integer >= " + std::to_string(lo) + ", got '" + s + "'";
      },
      "INT>=" + std::to_string(lo));
}

// A u64 written in decimal digits only.
inline CLI::Validator unsigned_integer() {
  return CLI::Validator(
      [](std::string& s) -> std::string {
        if (!s.empty() && s.size() <= 20 && s.find_first_not_of("0123456789") == std::string::npos &&
            (s.size() < 20 || s <= "18446744073709551615"))
          return "";
        return "expected an integer in [0, 2^64), got '" + s + "'";
      },
      "UINT");
}

// A finite number > 0 (or >= 0 with allow_zero).
inline CLI::Validator positive_real(bool allow_zero = false) {
  return CLI::Validator(
      [allow_zero](std::string& s) -> std::string {
        std::size_t used = 0;
        try {
          const double v = std::stod(s, &used);
          if (used == s.size() && (v > 0 || (allow_zero && v == 0)) && v < 1e300) return "";
        } catch (const std::exception&) {
        }
        return std::string(allow_zero ? "expected a number >= 0" : "expected a positive number") + ", got '" + s + "'";
      },
      allow_zero ? "REAL>=0" : "REAL>0");
}

}  // namespace geolam::cli
