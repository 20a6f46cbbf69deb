#pragma once
// A dataset folder: episode files (episode.hpp) and manifest.json, which lists
// them so a loader can plan batches without opening every file:
//
//   {"format": "geolam-dataset", "version": 1, "width": 64, "height": 64,
//    "generator": "geolam_data generate ...",
//    "episodes": [{"file": "episode_00000.safetensors", "kind": "robot", "frames": 57,
//                  "fps": 10, "task": 0, "domain": "id", "seed": 123}, ...]}
//
// Per episode, "file", "kind", "frames" and "fps" are required; "task" (robot
// only), "domain", "seed" and "source" appear when the episode has them. The
// reader rejects anything else: a manifest is input like any file.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <system_error>
#include <vector>

#include <strata/io/file.hpp>
#include <strata/io/json_file.hpp>
#include <strata/io/staged_folder.hpp>

#include "episode.hpp"

namespace geolam {

inline constexpr const char* kManifestFile = "manifest.json";
inline constexpr const char* kManifestFormat = "geolam-dataset";
inline constexpr int kManifestVersion = 1;

struct ManifestEntry {
  std::string file;  // a plain file name inside the dataset folder
  EpisodeKind kind = EpisodeKind::Video;
  int64_t frames = 0;
  double fps = 10.0;
  int task = -1;       // robot episodes only
  std::string domain;  // "id", "ood" or empty
  std::optional<uint64_t> seed;
  std::string source;

  bool operator==(const ManifestEntry&) const = default;
};

struct Manifest {
  int64_t width = 0, height = 0;  // every episode's frame size
  std::string generator;
  std::vector<ManifestEntry> episodes;

  bool operator==(const Manifest&) const = default;
};

// "episode_00042.safetensors"
std::string episode_file_name(int64_t index);
// What the manifest says about an episode saved as `file`.
ManifestEntry manifest_entry(const Episode& e, const std::string& file);

// Keys in the order of the comment above (format first), so the file reads top-down.
nlohmann::ordered_json manifest_to_json(const Manifest& m);
// Throws EpisodeError ("<where>: ...") for anything that is not a version-1 manifest.
Manifest manifest_from_json(const nlohmann::json& j, const std::string& where = "manifest");

// dir/manifest.json with its digest, written crash-safely (strata/io/json_file.hpp);
// the reader checks the digest and names a folder without a manifest.
void write_manifest(const std::string& dir, const Manifest& m);
Manifest read_manifest(const std::string& dir);

// ---------------------------------------------------------------- inline definitions

inline std::string episode_file_name(int64_t index) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "episode_%05lld.safetensors", static_cast<long long>(index));
  return buf;
}

inline ManifestEntry manifest_entry(const Episode& e, const std::string& file) {
  ManifestEntry m;
  m.file = file;
  m.kind = e.kind;
  m.frames = e.num_frames();
  m.fps = e.fps;
  m.task = e.kind == EpisodeKind::Robot ? e.task_id() : -1;
  m.domain = e.domain;
  m.seed = e.seed;
  m.source = e.source;
  return m;
}

inline nlohmann::ordered_json manifest_to_json(const Manifest& m) {
  nlohmann::ordered_json eps = nlohmann::ordered_json::array();
  for (const ManifestEntry& e : m.episodes) {
    nlohmann::ordered_json j{{"file", e.file}, {"kind", to_string(e.kind)}, {"frames", e.frames}, {"fps", e.fps}};
    if (e.kind == EpisodeKind::Robot) j["task"] = e.task;
    if (!e.domain.empty()) j["domain"] = e.domain;
    if (e.seed) j["seed"] = *e.seed;
    if (!e.source.empty()) j["source"] = e.source;
    eps.push_back(std::move(j));
  }
  nlohmann::ordered_json j{{"format", kManifestFormat}, {"version", kManifestVersion}, {"width", m.width},
                           {"height", m.height}};
  if (!m.generator.empty()) j["generator"] = m.generator;
  j["episodes"] = std::move(eps);
  return j;
}

namespace manifest_detail {

// A file name that stays inside the dataset folder.
inline bool plain_file_name(const std::string& f) {
  const std::string ext = ".safetensors";
  return f.size() > ext.size() && f.compare(f.size() - ext.size(), ext.size(), ext) == 0 && f[0] != '.' &&
         f.find('/') == std::string::npos && f.find('\\') == std::string::npos && f.find('\0') == std::string::npos;
}

inline void check_keys(const nlohmann::json& j, std::initializer_list<const char*> known, const std::string& where) {
  for (const auto& item : j.items()) {
    bool ok = false;
    for (const char* k : known) ok = ok || item.key() == k;
    if (!ok) throw EpisodeError(where + ": unknown key \"" + item.key() + "\"");
  }
}

inline int64_t positive_int(const nlohmann::json& j, const char* key, const std::string& where) {
  auto it = j.find(key);
  if (it == j.end()) throw EpisodeError(where + ": \"" + key + "\" is missing");
  const bool ok = it->is_number_unsigned() ? it->get<uint64_t>() >= 1 && it->get<uint64_t>() <= INT64_MAX
                                           : it->is_number_integer() && it->get<int64_t>() >= 1;
  if (!ok) throw EpisodeError(where + ": \"" + key + "\" must be a positive integer, got " + it->dump());
  return it->get<int64_t>();
}

inline std::string string_field(const nlohmann::json& j, const char* key, const std::string& where) {
  const auto& v = j.at(key);
  if (!v.is_string()) throw EpisodeError(where + ": \"" + key + "\" must be a string, got " + v.dump());
  return v.get<std::string>();
}

inline ManifestEntry entry_from_json(const nlohmann::json& j, const std::string& where) {
  if (!j.is_object()) throw EpisodeError(where + ": expected an object, got " + j.dump());
  check_keys(j, {"file", "kind", "frames", "fps", "task", "domain", "seed", "source"}, where);
  for (const char* key : {"file", "kind", "fps"})
    if (!j.contains(key)) throw EpisodeError(where + ": \"" + key + "\" is missing");
  ManifestEntry e;
  e.file = string_field(j, "file", where);
  if (!plain_file_name(e.file))
    throw EpisodeError(where + ": \"file\" must be a plain *.safetensors name inside the folder, got \"" + e.file +
                       "\"");
  try {
    e.kind = episode_kind_from_string(string_field(j, "kind", where));
  } catch (const EpisodeError& err) {
    throw EpisodeError(where + ": " + err.what());
  }
  e.frames = positive_int(j, "frames", where);
  const auto& fps = j.at("fps");
  if (!fps.is_number() || !(fps.get<double>() > 0) || !std::isfinite(fps.get<double>()))
    throw EpisodeError(where + ": \"fps\" must be a positive number, got " + fps.dump());
  e.fps = fps.get<double>();
  if (e.kind == EpisodeKind::Robot) {
    if (!j.contains("task")) throw EpisodeError(where + ": a robot episode needs \"task\"");
    const auto& t = j.at("task");
    if (!t.is_number_integer() || t.get<int64_t>() < 0 || t.get<int64_t>() >= kRobotTasks)
      throw EpisodeError(where + ": \"task\" must be 0 or 1, got " + t.dump());
    e.task = static_cast<int>(t.get<int64_t>());
  } else if (j.contains("task")) {
    throw EpisodeError(where + ": only robot episodes have a \"task\"");
  }
  if (j.contains("domain")) {
    e.domain = string_field(j, "domain", where);
    if (e.domain != "id" && e.domain != "ood")
      throw EpisodeError(where + ": \"domain\" must be \"id\" or \"ood\", got \"" + e.domain + "\"");
  }
  if (j.contains("seed")) {
    const auto& s = j.at("seed");
    if (!s.is_number_unsigned() && !(s.is_number_integer() && s.get<int64_t>() >= 0))
      throw EpisodeError(where + ": \"seed\" must be a non-negative integer, got " + s.dump());
    e.seed = s.get<uint64_t>();
  }
  if (j.contains("source")) e.source = string_field(j, "source", where);
  return e;
}

}  // namespace manifest_detail

inline Manifest manifest_from_json(const nlohmann::json& j, const std::string& where) {
  using namespace manifest_detail;
  if (!j.is_object()) throw EpisodeError(where + ": expected a JSON object");
  check_keys(j, {"format", "version", "width", "height", "generator", "episodes"}, where);
  if (!j.contains("format") || j.at("format") != kManifestFormat)
    throw EpisodeError(where + ": \"format\" must be \"" + kManifestFormat + "\"; not a GeoLAM dataset manifest?");
  if (!j.contains("version") || j.at("version") != kManifestVersion)
    throw EpisodeError(where + ": unsupported \"version\" " +
                       (j.contains("version") ? j.at("version").dump() : std::string("(none)")) +
                       "; this reader knows version " + std::to_string(kManifestVersion));
  Manifest m;
  m.width = positive_int(j, "width", where);
  m.height = positive_int(j, "height", where);
  if (j.contains("generator")) m.generator = string_field(j, "generator", where);
  if (!j.contains("episodes") || !j.at("episodes").is_array())
    throw EpisodeError(where + ": \"episodes\" must be an array");
  std::set<std::string> seen;
  for (std::size_t i = 0; i < j.at("episodes").size(); ++i) {
    ManifestEntry e = entry_from_json(j.at("episodes")[i], where + ": episodes[" + std::to_string(i) + "]");
    if (!seen.insert(e.file).second) throw EpisodeError(where + ": \"" + e.file + "\" is listed twice");
    m.episodes.push_back(std::move(e));
  }
  return m;
}

inline void write_manifest(const std::string& dir, const Manifest& m) {
  const nlohmann::ordered_json j = manifest_to_json(m);
  manifest_from_json(nlohmann::json::parse(j.dump()), "write_manifest");  // never write what read_manifest rejects
  try {
    strata::io::write_json_file((std::filesystem::path(dir) / kManifestFile).string(), j);
  } catch (const strata::Error& err) {
    throw EpisodeError(std::string("write_manifest: ") + err.what());
  }
}

inline Manifest read_manifest(const std::string& dir) {
  const std::string path = (std::filesystem::path(dir) / kManifestFile).string();
  if (std::filesystem::is_directory(dir) && !std::filesystem::exists(path))
    throw EpisodeError("read_manifest: '" + dir + "' has no " + kManifestFile +
                       ": not a dataset folder, or one whose writer did not finish (the manifest is written last)");
  nlohmann::json j;
  try {
    j = strata::io::read_json_file(path);  // checks the manifest's own digest
  } catch (const strata::Error& err) {
    throw EpisodeError(std::string("read_manifest: ") + err.what());
  }
  return manifest_from_json(j, "read_manifest: '" + path + "'");
}

// A dataset folder to write: staged beside `out` and published whole by
// commit(), after the manifest (strata/io/staged_folder.hpp), so a failed or
// killed run leaves no dataset, or the previous one. `force` replaces an
// existing dataset folder wholesale (everything in it, e.g. a teacher folder
// made from it, which the new episodes would make stale); a non-empty folder
// that holds no dataset is refused either way. `what` names the caller's
// option in the messages (e.g. "--out").
inline strata::io::StagedFolder stage_dataset_folder(const std::string& out, bool force,
                                                     const std::string& what = "output folder") {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec)) throw EpisodeError(what + " '" + out + "' is not a folder");
  if (fs::is_directory(out, ec) && !fs::is_empty(out, ec)) {
    if (!force)
      throw EpisodeError(what + " '" + out + "' is not empty; pass --force (or set force) to replace the dataset in it");
    bool dataset = false;
    for (const auto& entry : fs::directory_iterator(out)) {
      const std::string name = entry.path().filename().string();
      dataset = dataset || name == kManifestFile || name.rfind("episode_", 0) == 0;
    }
    if (!dataset)
      throw EpisodeError(what + " '" + out + "' holds no dataset (no " + kManifestFile +
                         ", no episode files); it is not replaced, even with force");
  }
  try {
    return strata::io::StagedFolder(out, force ? strata::io::StagedFolder::Existing::replace
                                               : strata::io::StagedFolder::Existing::refuse);
  } catch (const strata::Error& err) {
    throw EpisodeError(what + ": " + err.what());
  }
}

}  // namespace geolam
