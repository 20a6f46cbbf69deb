#pragma once
// Whole-file text I/O for the run folders' reports (probe tables, comparison
// records), on strata::io's file layer (its errors name the path and the
// system's reason). A write goes to a temporary file renamed over the old
// one, so an interrupted run never leaves half a report; temp files of dead
// writers in the folder are removed first (strata/io/temp_file.hpp).
#include <filesystem>
#include <string>
#include <system_error>

#include <strata/io/file.hpp>
#include <strata/io/temp_file.hpp>

namespace geolam {

inline void write_text_atomic(const std::string& path, const std::string& text) {
  const std::string tmp = strata::io::temp_path_for(path).string();
  strata::io::remove_stale_temp_files(std::filesystem::path(path).parent_path());
  strata::io::write_file(tmp, text);
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw strata::IoError("cannot rename '" + tmp + "' to '" + path + "': " + ec.message());
}

inline std::string read_text(const std::string& path) { return strata::io::read_file(path); }

}  // namespace geolam
