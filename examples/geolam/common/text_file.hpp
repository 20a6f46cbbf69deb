#pragma once
// Whole-file text I/O for the run folders' reports (probe tables, comparison
// records), on strata::io's file layer (its errors name the path and the
// system's reason). A write goes to a temporary file, synced and renamed over
// the old one, so an interrupted run never leaves half a report; temp files of
// dead writers in the folder are removed first (strata/io/temp_file.hpp).
#include <string>

#include <strata/io/file.hpp>
#include <strata/io/temp_file.hpp>

namespace geolam {

inline void write_text_atomic(const std::string& path, const std::string& text) {
  strata::io::write_file_atomic(path, text);
}

inline std::string read_text(const std::string& path) { return strata::io::read_file(path); }

}  // namespace geolam
