#pragma once
// The index of a tool's output folder (teacher.json of geolam_teacher,
// tokens.json of geolam_tokenizer): a JSON object with its own digest
// (strata/io/json_file.hpp) that names its format and lists the folder's
// files, {"format": ..., "version": 1, ..., "files": [{"file": "a.safetensors", ...}]}.
// The tools write it last, inside a staged folder (strata/io/staged_folder.hpp),
// so a folder with a valid index is complete; readers take the files from the
// index, never from a directory listing, and refuse a folder without one.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/io/json_file.hpp>

namespace geolam {

struct FolderIndex {
  nlohmann::json doc;              // the index, without its digest
  std::vector<std::string> files;  // the listed files' paths, in the index's order
};

// Writes `dir`/`index_name`: {"format", "version": 1, the keys of `extra`,
// "files"}, with its digest, crash-safely. `files` is an array of objects,
// each with at least "file" (a plain name in `dir`).
inline void write_folder_index(const std::string& dir, const std::string& index_name, const std::string& format,
                               const nlohmann::json& files, const nlohmann::json& extra = nlohmann::json::object()) {
  nlohmann::ordered_json doc{{"format", format}, {"version", 1}};
  for (const auto& [key, value] : extra.items()) doc[key] = value;
  doc["files"] = files;
  strata::io::write_json_file((std::filesystem::path(dir) / index_name).string(), doc);
}

// Reads `dir`/`index_name` and checks its format and that every listed file
// is a plain name of a file in `dir`. `tool` names the writer in messages.
inline FolderIndex read_folder_index(const std::string& dir, const std::string& index_name, const std::string& format,
                                     const std::string& tool) {
  namespace fs = std::filesystem;
  const fs::path path = fs::path(dir) / index_name;
  if (!fs::exists(path))
    throw std::runtime_error("'" + dir + "' has no " + index_name + ": not a " + tool +
                             " folder, or one whose run did not finish (" + tool + " writes it last)");
  FolderIndex out;
  out.doc = strata::io::read_json_file(path.string());
  const std::string where = "'" + path.string() + "'";
  if (!out.doc.contains("format") || out.doc["format"] != format)
    throw std::runtime_error(where + ": format is not \"" + format + "\"");
  if (!out.doc.contains("version") || out.doc["version"] != 1)
    throw std::runtime_error(where + ": only version 1 is known");
  if (!out.doc.contains("files") || !out.doc["files"].is_array())
    throw std::runtime_error(where + ": \"files\" must be an array");
  for (const nlohmann::json& f : out.doc["files"]) {
    if (!f.is_object() || !f.contains("file") || !f["file"].is_string())
      throw std::runtime_error(where + ": every entry of \"files\" needs a \"file\" name");
    const std::string name = f["file"].get<std::string>();
    if (name.empty() || name[0] == '.' || name.find('/') != std::string::npos || name.find('\0') != std::string::npos)
      throw std::runtime_error(where + ": \"" + name + "\" is not a plain file name");
    const fs::path p = fs::path(dir) / name;
    if (!fs::is_regular_file(p))
      throw std::runtime_error(where + " lists '" + name + "', which is missing from the folder");
    out.files.push_back(p.string());
  }
  return out;
}

}  // namespace geolam
