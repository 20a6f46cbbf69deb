#pragma once
/// @file
/// An output folder that appears whole or not at all. A tool that writes a
/// folder of files (a dataset, a teacher's outputs, token files) writes them
/// under `<target>.tmp-<host>-<pid>` beside the target, and commit() syncs
/// them and renames the folder into place. A run that fails throws before
/// commit() and the destructor removes what it staged; a run killed outright
/// leaves its staged folder, which the next writer in the same parent removes
/// once that pid is gone (temp_file.hpp). Either way a reader finds the
/// previous complete folder or none, never half of one.
///
///     strata::io::StagedFolder out("data/train");              // refuses a non-empty target
///     write_episodes(out.path());                              // everything goes under path()
///     out.commit();                                            // now data/train exists, whole
///
/// With Existing::replace a non-empty target is swapped out at commit: on
/// Linux the two folders trade names in one atomic step (renameat2's
/// RENAME_EXCHANGE) and the old one, now under the staged name, is removed, so
/// a crash leaves the new folder in place and the old one for the next writer
/// to clear. Where the file system cannot exchange, the old folder is renamed
/// aside to `<target>.old-<host>-<pid>` first (a crash between the two renames
/// leaves it there, never deleted) and removed after.
///
/// A target that is a symbolic link to a folder is resolved: the folder is
/// staged beside the link's destination. A target on another file system than
/// its parent (a mount point) is refused before any work: the final rename
/// could not cross it.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <filesystem>
#include <string>
#include <system_error>
#include <utility>

#include "../core/error.hpp"
#include "file.hpp"
#include "temp_file.hpp"

namespace strata::io {

class StagedFolder {
 public:
  enum class Existing {
    refuse,   ///< a target that exists and is not an empty folder is an error, before any work
    replace,  ///< commit() swaps an existing target folder for the new one
  };

  /// Checks the target and creates the staging folder (and the target's
  /// parent folders if missing). Throws IoError naming the path.
  explicit StagedFolder(std::filesystem::path target, Existing existing = Existing::refuse)
      : target_(std::move(target)), existing_(existing) {
    namespace fs = std::filesystem;
    check<IoError>(!target_.empty(), "StagedFolder: the target path is empty");
    while (!target_.empty() && !target_.has_filename()) target_ = target_.parent_path();  // "out/" names "out"
    std::error_code ec;
    if (fs::is_symlink(fs::symlink_status(target_, ec))) {
      const fs::path resolved = fs::canonical(target_, ec);
      check<IoError>(!ec && fs::is_directory(resolved, ec), "'", target_.string(),
                     "' is a symbolic link that does not lead to a folder");
      target_ = resolved;
    }
    const fs::file_status st = fs::symlink_status(target_, ec);
    if (fs::exists(st)) {
      check<IoError>(fs::is_directory(st), "'", target_.string(), "' exists and is not a folder");
      struct stat own {}, up {};
      const fs::path above = parent_of(target_);
      check<IoError>(::stat(target_.c_str(), &own) != 0 || ::stat(above.c_str(), &up) != 0 || own.st_dev == up.st_dev,
                     "'", target_.string(), "' is a mount point: a folder built beside it could not be renamed "
                     "into it; give a folder inside it");
      check<IoError>(existing_ == Existing::replace || fs::is_empty(target_, ec), "'", target_.string(),
                     "' exists and is not empty (nothing was written; remove it, or replace it where the tool "
                     "offers that)");
    }
    const fs::path parent = parent_of(target_);
    fs::create_directories(parent, ec);
    if (ec) detail::throw_errno("cannot create folder", parent.string(), ec.value());
    check<IoError>(::access(parent.c_str(), W_OK) == 0, "folder '", parent.string(), "' cannot be written");
    remove_stale_temp_files(parent);
    staging_ = temp_path_for(target_);
    fs::remove_all(staging_, ec);  // a dead writer's, whose pid this process now has
    if (!fs::create_directory(staging_, ec) || ec)
      detail::throw_errno("cannot create folder", staging_.string(), ec ? ec.value() : EEXIST);
  }

  StagedFolder(const StagedFolder&) = delete;
  StagedFolder& operator=(const StagedFolder&) = delete;
  /// The staged folder moves with its owner; the moved-from object owns nothing.
  StagedFolder(StagedFolder&& other) noexcept
      : target_(std::move(other.target_)),
        staging_(std::move(other.staging_)),
        existing_(other.existing_),
        committed_(std::exchange(other.committed_, true)) {}
  StagedFolder& operator=(StagedFolder&&) = delete;

  /// Without commit() (an exception unwinding, an early return) the staged
  /// files are removed; the target is untouched.
  ~StagedFolder() {
    if (committed_) return;
    std::error_code ec;
    std::filesystem::remove_all(staging_, ec);
  }

  /// Where the tool writes: the staging folder until commit().
  const std::filesystem::path& path() const { return staging_; }
  /// Where the folder will be.
  const std::filesystem::path& target() const { return target_; }
  bool committed() const { return committed_; }

  /// Syncs the staged files to the disk and renames the folder into place.
  void commit() {
    namespace fs = std::filesystem;
    check<IoError>(!committed_, "StagedFolder: '", target_.string(), "' was already committed");
    sync_tree(staging_);
    std::error_code ec;
    const fs::path parent = parent_of(target_);
    fs::path aside;
    if (fs::exists(fs::symlink_status(target_, ec)) && !fs::is_empty(target_, ec)) {
      check<IoError>(existing_ == Existing::replace, "'", target_.string(),
                     "' was filled by another writer while this run wrote it; nothing was replaced");
#if defined(__linux__) && defined(RENAME_EXCHANGE)
      if (::renameat2(AT_FDCWD, staging_.c_str(), AT_FDCWD, target_.c_str(), RENAME_EXCHANGE) == 0) {
        committed_ = true;  // the old folder now has the staged name
        detail::fsync_directory(parent);
        fs::remove_all(staging_, ec);
        return;
      }
#endif
      aside = target_;
      aside += ".old-" + temp_host_name() + "-" + std::to_string(::getpid());  // not a temp name: never cleared
      fs::remove_all(aside, ec);
      if (std::rename(target_.c_str(), aside.c_str()) != 0)
        detail::throw_errno("cannot move the previous folder aside", target_.string(), errno);
    }
    if (std::rename(staging_.c_str(), target_.c_str()) != 0) {  // onto an empty folder or no folder
      const int err = errno;
      if (!aside.empty()) std::rename(aside.c_str(), target_.c_str());
      detail::throw_errno("cannot rename the new folder into", target_.string(), err);
    }
    committed_ = true;
    detail::fsync_directory(parent);
    if (!aside.empty()) fs::remove_all(aside, ec);
  }

 private:
  static std::filesystem::path parent_of(const std::filesystem::path& p) {
    return p.parent_path().empty() ? std::filesystem::path(".") : p.parent_path();
  }

  // Every file and folder of the staged tree on the disk before the rename
  // that publishes it: otherwise a power cut could publish empty files.
  static void sync_tree(const std::filesystem::path& root) {
    namespace fs = std::filesystem;
    for (const fs::directory_entry& e : fs::recursive_directory_iterator(root)) {
      if (e.is_symlink()) continue;
      if (e.is_directory()) {
        detail::fsync_directory(e.path());
      } else if (e.is_regular_file()) {
        const int fd = ::open(e.path().c_str(), O_RDONLY | O_CLOEXEC);
        if (fd < 0) detail::throw_errno("cannot open", e.path().string(), errno);
        const int rc = ::fsync(fd), err = errno;
        ::close(fd);
        if (rc != 0) detail::throw_errno("cannot sync", e.path().string(), err);
      }
    }
    detail::fsync_directory(root);
  }

  std::filesystem::path target_, staging_;
  Existing existing_;
  bool committed_ = false;
};

}  // namespace strata::io
