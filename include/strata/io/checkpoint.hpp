#pragma once
/// @file
/// Checkpoint files: one safetensors file holding named tensors (model,
/// optimizer moments, EMA, ...) and, in its metadata, a JSON document (step,
/// RNG and loader state, the run's config) plus a format version.
///
/// Writing is crash-safe: the bytes go to a temporary file in the same folder,
/// are flushed and fsync'ed, and the file is renamed over the target (an
/// atomic step on POSIX), then the folder is fsync'ed so the rename itself
/// survives a power cut. A process killed at any point leaves either the old
/// checkpoint or the new one, never a torn file. The temp file is named for
/// the writer's host and pid, and each write first removes the ones that dead
/// writers on this host left in the folder (temp_file.hpp).
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "safetensors.hpp"
#include "temp_file.hpp"

namespace strata::io {

inline constexpr int kCheckpointFormatVersion = 1;
inline constexpr const char* kCheckpointMetaKey = "strata.checkpoint";
inline constexpr const char* kCheckpointVersionKey = "strata.checkpoint.version";

struct CheckpointData {
  std::vector<TensorEntry> tensors{};  // names are sections: "model.fc.weight", "optim.state.0.0.exp_avg", ...
  nlohmann::json meta = nlohmann::json::object();

  template <Element T>
  void add(const std::string& prefix, const std::vector<std::pair<std::string, Tensor<T>>>& named) {
    for (const auto& [name, t] : named) tensors.push_back(TensorEntry::from(prefix + name, t));
  }
};

/// A safetensors file written crash-safely (see the header comment), with
/// exactly the metadata given: for weight files that are not checkpoints.
inline void save_safetensors_atomic(const std::string& path, const std::vector<TensorEntry>& entries,
                                    const Metadata& metadata = {}) {
  write_file_atomic(path, [&](FileWriter& w) { write_safetensors(w, entries, metadata); });
}

/// Writes `data` to `path` atomically (see the header comment).
inline void save_checkpoint(const std::string& path, const CheckpointData& data) {
  Metadata meta;
  meta[kCheckpointVersionKey] = std::to_string(kCheckpointFormatVersion);
  meta[kCheckpointMetaKey] = data.meta.dump();
  save_safetensors_atomic(path, data.tensors, meta);
}

/// A checkpoint opened for reading: its tensors by section and its JSON.
class CheckpointFile {
 public:
  explicit CheckpointFile(const std::string& path) : file_(path) {
    const Metadata& m = file_.metadata();
    auto v = m.find(kCheckpointVersionKey);
    check<IoError>(v != m.end(), "checkpoint: '", path, "' is a safetensors file but not a strata checkpoint (no ",
                   kCheckpointVersionKey, " metadata)");
    int version = 0;
    try {
      version = std::stoi(v->second);
    } catch (const std::exception&) {
      throw IoError("checkpoint: '" + path + "': format version '" + v->second + "' is not a number");
    }
    check<IoError>(version >= 1 && version <= kCheckpointFormatVersion, "checkpoint: '", path, "' has format version ",
                   version, "; this strata reads versions 1 to ", kCheckpointFormatVersion,
                   version > kCheckpointFormatVersion ? " (written by a newer strata)" : "");
    version_ = version;
    auto j = m.find(kCheckpointMetaKey);
    check<IoError>(j != m.end(), "checkpoint: '", path, "' has no ", kCheckpointMetaKey, " metadata");
    meta_ = nlohmann::json::parse(j->second, nullptr, false);
    check<IoError>(!meta_.is_discarded() && meta_.is_object(), "checkpoint: '", path,
                   "': the metadata JSON is malformed");
  }

  int version() const { return version_; }
  const nlohmann::json& meta() const { return meta_; }
  const SafetensorsFile& file() const { return file_; }

  /// The tensors whose names start with `prefix`, prefix removed (copies).
  template <Element T>
  std::vector<std::pair<std::string, Tensor<T>>> section(const std::string& prefix) const {
    std::vector<std::pair<std::string, Tensor<T>>> out;
    for (const auto& k : file_.keys())
      if (k.compare(0, prefix.size(), prefix) == 0) out.emplace_back(k.substr(prefix.size()), file_.get<T>(k));
    return out;
  }

 private:
  SafetensorsFile file_;
  nlohmann::json meta_;
  int version_ = 0;
};

/// A folder of checkpoints "checkpoint-<step>.safetensors": saves, keeps the
/// last N, and lists them. What --resume does with them is the training
/// loop's resume policy (train::plan_resume in strata/train/loop.hpp).
class CheckpointManager {
 public:
  explicit CheckpointManager(std::string dir, int keep_last = 3) : dir_(std::move(dir)), keep_(keep_last) {
    check<ValueError>(keep_last >= 1, "CheckpointManager: keep_last must be at least 1, got ", keep_last);
    std::filesystem::create_directories(dir_);
  }

  std::string path_for(int64_t step) const {
    char name[64];
    std::snprintf(name, sizeof name, "checkpoint-%09lld.safetensors", static_cast<long long>(step));
    return (std::filesystem::path(dir_) / name).string();
  }

  std::string save(int64_t step, CheckpointData data) {
    data.meta["step"] = step;
    std::string path = path_for(step);
    save_checkpoint(path, data);
    prune();
    return path;
  }

  /// Steps that have a checkpoint file, oldest first (temporary files ignored).
  std::vector<int64_t> steps() const {
    std::vector<int64_t> out;
    for (const auto& e : std::filesystem::directory_iterator(dir_)) {
      std::string n = e.path().filename().string();
      long long s = 0;
      char tail[32] = {0};
      if (std::sscanf(n.c_str(), "checkpoint-%lld.safetensor%31s", &s, tail) == 2 && std::string(tail) == "s" &&
          n == std::filesystem::path(path_for(s)).filename().string())
        out.push_back(s);
    }
    std::sort(out.begin(), out.end());
    return out;
  }

  /// The newest checkpoint that opens cleanly, if any (a query; the policy
  /// that says which ones it passed over is train::plan_resume).
  std::optional<std::string> latest() const {
    auto s = steps();
    for (auto it = s.rbegin(); it != s.rend(); ++it) {
      std::string p = path_for(*it);
      try {
        CheckpointFile f(p);
        return p;
      } catch (const Error&) {  // unreadable: fall back to an older one
      }
    }
    return std::nullopt;
  }

  const std::string& dir() const { return dir_; }

 private:
  void prune() const {
    auto s = steps();
    for (std::size_t i = 0; i + static_cast<std::size_t>(keep_) < s.size(); ++i) {
      std::error_code ec;
      std::filesystem::remove(path_for(s[i]), ec);
    }
  }
  std::string dir_;
  int keep_;
};

}  // namespace strata::io
