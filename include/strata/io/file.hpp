#pragma once
/// @file
/// Files for the parsers and writers: a memory mapping with RAII (readers hand
/// out zero-copy tensors into it) and a plain writer with fsync (checkpoints
/// build their temp-file-and-rename on it). POSIX only. Every failure is an
/// IoError naming the path and the system's reason.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>

#include "../core/error.hpp"

namespace strata::io {

namespace detail {
[[noreturn]] inline void throw_errno(std::string_view what, const std::string& path, int err) {
  throw IoError(strata::detail::cat(what, " '", path, "': ", std::generic_category().message(err)));
}

// A rename or a new file survives a power cut only once its folder is synced.
inline void fsync_directory(const std::filesystem::path& dir) {
  int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw_errno("cannot open folder", dir.string(), errno);
  int rc = ::fsync(fd);
  int err = errno;
  ::close(fd);
  if (rc != 0) throw_errno("cannot sync folder", dir.string(), err);
}
}  // namespace detail

/// A whole file mapped into memory. copy_on_write maps the pages writable but
/// private: tensors handed out over them can be modified in place (strata's
/// tensors are mutable) while the file itself never changes. If another process
/// truncates the file while it is mapped, touching the lost pages raises
/// SIGBUS; that is inherent to mmap.
class MappedFile {
 public:
  enum class Access { read_only, copy_on_write };

  explicit MappedFile(std::string path, Access access = Access::read_only) : path_(std::move(path)) {
    int fd = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) detail::throw_errno("cannot open", path_, errno);
    struct stat st {};
    if (::fstat(fd, &st) != 0) {
      int err = errno;
      ::close(fd);
      detail::throw_errno("cannot stat", path_, err);
    }
    if (!S_ISREG(st.st_mode)) {
      ::close(fd);
      throw IoError(strata::detail::cat("cannot map '", path_, "': not a regular file"));
    }
    size_ = static_cast<std::size_t>(st.st_size);
    if (size_ > 0) {  // mmap rejects length 0; an empty file maps to nothing
      int prot = PROT_READ | (access == Access::copy_on_write ? PROT_WRITE : 0);
      void* p = ::mmap(nullptr, size_, prot, MAP_PRIVATE, fd, 0);
      if (p == MAP_FAILED) {
        int err = errno;
        ::close(fd);
        detail::throw_errno("cannot map", path_, err);
      }
      data_ = static_cast<std::byte*>(p);
    }
    ::close(fd);  // the mapping keeps the file open
  }
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  MappedFile(MappedFile&& o) noexcept
      : path_(std::move(o.path_)), data_(std::exchange(o.data_, nullptr)), size_(std::exchange(o.size_, 0)) {}
  MappedFile& operator=(MappedFile&& o) noexcept {
    if (this != &o) {
      unmap();
      path_ = std::move(o.path_);
      data_ = std::exchange(o.data_, nullptr);
      size_ = std::exchange(o.size_, 0);
    }
    return *this;
  }
  ~MappedFile() { unmap(); }

  const std::byte* data() const { return data_; }
  /// Writable only for Access::copy_on_write (writing a read_only mapping faults).
  std::byte* mutable_data() const { return data_; }
  std::size_t size() const { return size_; }
  std::span<const std::byte> bytes() const { return {data_, size_}; }
  const std::string& path() const { return path_; }

 private:
  void unmap() {
    if (data_ != nullptr) ::munmap(data_, size_);
    data_ = nullptr;
    size_ = 0;
  }
  std::string path_;
  std::byte* data_ = nullptr;
  std::size_t size_ = 0;
};

/// Writes a file from the start (created or truncated). close() reports the
/// errors a lazy filesystem only reports there; the destructor closes quietly,
/// so a writer dropped by an exception never throws a second time.
class FileWriter {
 public:
  explicit FileWriter(std::string path) : path_(std::move(path)) {
    fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
    if (fd_ < 0) detail::throw_errno("cannot create", path_, errno);
  }
  FileWriter(const FileWriter&) = delete;
  FileWriter& operator=(const FileWriter&) = delete;
  ~FileWriter() {
    if (fd_ >= 0) ::close(fd_);
  }

  void write(const void* data, std::size_t n) {
    check<IoError>(fd_ >= 0, "cannot write '", path_, "': the file is already closed");
    auto p = static_cast<const char*>(data);
    while (n > 0) {
      ssize_t w = ::write(fd_, p, n);
      if (w < 0) {
        if (errno == EINTR) continue;
        detail::throw_errno("cannot write", path_, errno);
      }
      p += w;
      n -= static_cast<std::size_t>(w);
      written_ += static_cast<uint64_t>(w);
    }
  }
  void write(std::span<const std::byte> b) { write(b.data(), b.size()); }
  void write(std::string_view s) { write(s.data(), s.size()); }

  /// Data and metadata on the disk (fsync) before returning.
  void sync() {
    check<IoError>(fd_ >= 0, "cannot sync '", path_, "': the file is already closed");
    if (::fsync(fd_) != 0) detail::throw_errno("cannot sync", path_, errno);
  }
  void close() {
    if (fd_ < 0) return;
    int fd = std::exchange(fd_, -1);
    if (::close(fd) != 0) detail::throw_errno("cannot close", path_, errno);
  }

  uint64_t bytes_written() const { return written_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
  uint64_t written_ = 0;
};

inline void write_file(const std::string& path, std::span<const std::byte> bytes) {
  FileWriter w(path);
  w.write(bytes);
  w.close();
}
inline void write_file(const std::string& path, std::string_view bytes) {
  FileWriter w(path);
  w.write(bytes);
  w.close();
}

/// The whole file as bytes in a string (for small files; large ones are mapped).
inline std::string read_file(const std::string& path) {
  MappedFile m(path);
  return std::string(reinterpret_cast<const char*>(m.data()), m.size());
}

}  // namespace strata::io
