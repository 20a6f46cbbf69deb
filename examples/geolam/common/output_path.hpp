#pragma once
// Checks of an output file before any work starts, so a run that would fail
// to save its result fails in its first second, not after its training: the
// folder exists and can be written, and the path is not a folder itself.
#include <unistd.h>

#include <filesystem>
#include <stdexcept>
#include <string>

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

}  // namespace geolam
