#pragma once
/// @file
/// Temp files of atomic writers, the crash-safe write built on them, and the
/// removal of those that dead writers left behind. A writer writes `<target>.tmp-<host>-<pid>`, syncs it and
/// renames it over the target; a writer killed before the rename leaves the
/// temp file. A folder built whole (staged_folder.hpp) is staged under the
/// same kind of name. The next writer in the same folder removes every temp
/// file and staged folder whose host is this machine and whose process no
/// longer exists. Those of other hosts are left alone: on a filesystem shared
/// between machines, their pid says nothing here.
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <concepts>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>

#include "file.hpp"

namespace strata::io {

/// This machine's host name, as temp names carry it ("localhost" if it has none).
inline const std::string& temp_host_name() {
  static const std::string host = [] {
    char buf[256] = {};
    if (::gethostname(buf, sizeof buf - 1) != 0 || buf[0] == '\0') return std::string("localhost");
    std::string h(buf);
    for (char& c : h)
      if (c == '/') c = '_';
    return h;
  }();
  return host;
}

/// The temp file a writer of `target` in this process uses.
inline std::filesystem::path temp_path_for(const std::filesystem::path& target) {
  std::filesystem::path tmp = target;
  tmp += ".tmp-" + temp_host_name() + "-" + std::to_string(::getpid());
  return tmp;
}

namespace detail {
// The pid of a temp file of this host, or 0 when `name` is not one.
inline pid_t stale_candidate_pid(const std::string& name) {
  const std::string tag = ".tmp-" + temp_host_name() + "-";
  const std::size_t at = name.rfind(tag);
  if (at == std::string::npos || at == 0) return 0;
  const std::string digits = name.substr(at + tag.size());
  if (digits.empty() || digits.size() > 9 || digits.find_first_not_of("0123456789") != std::string::npos) return 0;
  return static_cast<pid_t>(std::strtol(digits.c_str(), nullptr, 10));
}
}  // namespace detail

/// Removes the temp files and staged folders in `dir` of writers on this host
/// that no longer run, and returns how many it removed. A folder that cannot
/// be listed removes nothing: this is hygiene, never a reason for a write to
/// fail.
inline int remove_stale_temp_files(const std::filesystem::path& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  int removed = 0;
  fs::directory_iterator it(dir.empty() ? fs::path(".") : dir, ec);
  if (ec) return 0;
  for (const fs::directory_entry& e : it) {
    std::error_code type_ec;
    if (e.is_symlink(type_ec)) continue;  // never ours
    const bool file = e.is_regular_file(type_ec), folder = !file && e.is_directory(type_ec);
    if (!file && !folder) continue;
    const pid_t pid = detail::stale_candidate_pid(e.path().filename().string());
    if (pid <= 0 || pid == ::getpid()) continue;
    if (::kill(pid, 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to signal): keep
    std::error_code rm_ec;
    const std::uintmax_t gone = file ? static_cast<std::uintmax_t>(fs::remove(e.path(), rm_ec))
                                     : fs::remove_all(e.path(), rm_ec);
    if (!rm_ec && gone > 0) ++removed;
  }
  return removed;
}

/// Writes `path` crash-safely: `fill(FileWriter&)` writes the bytes into this
/// process's temp file beside it (temp_path_for), which is synced and renamed
/// over `path`, and the folder is synced; temp files of dead writers in the
/// folder go first. A failure removes the temp file and leaves `path` as it was.
template <class Fill>
  requires std::invocable<Fill, FileWriter&>
void write_file_atomic(const std::string& path, Fill&& fill) {
  namespace fs = std::filesystem;
  const fs::path target(path), tmp = temp_path_for(target);
  remove_stale_temp_files(target.parent_path());
  try {
    FileWriter w(tmp.string());
    std::forward<Fill>(fill)(w);
    w.sync();
    w.close();
    if (std::rename(tmp.c_str(), target.c_str()) != 0) detail::throw_errno("cannot rename into", path, errno);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
  detail::fsync_directory(target.parent_path());
}
inline void write_file_atomic(const std::string& path, std::string_view bytes) {
  write_file_atomic(path, [&](FileWriter& w) { w.write(bytes); });
}

}  // namespace strata::io
