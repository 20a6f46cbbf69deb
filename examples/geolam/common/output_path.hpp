#pragma once
// Checks of an output before any work starts, so a run that would fail to
// save its result fails in its first second, not after its training: for a
// file, the folder exists and can be written, and the path is not a folder
// itself; for a folder, it is new or empty (or replaced, when forced).
#include <unistd.h>

#include <filesystem>
#include <stdexcept>
#include <string>
#include <system_error>

#include <strata/io/staged_folder.hpp>

namespace geolam {

// `flag` names the option in the message ("--out").
inline void check_output_file(const std::string& path, const std::string& flag) {
  namespace fs = std::filesystem;
  if (path.empty()) throw std::runtime_error(flag + ": the path is empty");
  const fs::path p(path), parent = p.parent_path().empty() ? fs::path(".") : p.parent_path();
  if (!fs::is_directory(parent))
    throw std::runtime_error(flag + ": folder '" + parent.string() + "' does not exist; create it first");
  if (fs::is_directory(p))
    throw std::runtime_error(flag + ": '" + path + "' is a folder; give the path of the file to write");
  if (::access(parent.c_str(), W_OK) != 0)
    throw std::runtime_error(flag + ": folder '" + parent.string() + "' cannot be written");
}

// An output folder built beside `path` and renamed into place by commit()
// (strata/io/staged_folder.hpp). `force` replaces an existing one, all of it,
// but only a folder this tool wrote (it holds `index_name`, the index the
// tool writes last): never a dataset or another tool's output by mistake.
inline strata::io::StagedFolder stage_output_folder(const std::string& path, bool force, const std::string& flag,
                                                    const std::string& index_name) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(path, ec) && !fs::is_empty(path, ec)) {
    if (!force)
      throw std::runtime_error(flag + ": '" + path + "' is not empty; pass --force to replace it (all of it) once the "
                               "new one is complete");
    if (!fs::exists(fs::path(path) / index_name))
      throw std::runtime_error(flag + ": '" + path + "' has no " + index_name +
                               ", so this tool did not write it; it is not replaced, even with --force");
  }
  try {
    return strata::io::StagedFolder(path, force ? strata::io::StagedFolder::Existing::replace
                                                : strata::io::StagedFolder::Existing::refuse);
  } catch (const strata::IoError& err) {
    throw std::runtime_error(flag + ": " + err.what());
  }
}

}  // namespace geolam
