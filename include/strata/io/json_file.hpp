#pragma once
/// @file
/// JSON files that carry their own checksum: the manifests and indexes that
/// hold a folder together (a dataset's manifest.json, a teacher's index, a
/// comparison's results). The object's last two keys are
///
///     "strata.checksum": "crc32c",
///     "strata.crc32c": "<8 lowercase hex digits>"
///
/// the second the CRC32C (crc32c.hpp) of the whole file's bytes with those 8
/// digits read as "00000000": every byte is covered, whitespace included, the
/// same rule as a safetensors header's digest (safetensors.hpp). The first
/// says a digest must be there: a bit flipped in the digest's own key would
/// otherwise pass for a file without one. Files are written crash-safely
/// (temp file, fsync, rename; temp_file.hpp). A file with neither key (written
/// by hand, or before files had digests) loads unchecked; one whose bytes
/// disagree with its digest, or with one key and not the other, is refused,
/// naming the file.
///
///     strata::io::write_json_file("out/manifest.json", doc);
///     nlohmann::json doc = strata::io::read_json_file("out/manifest.json");
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "../core/error.hpp"
#include "crc32c.hpp"
#include "file.hpp"
#include "temp_file.hpp"

namespace strata::io {

inline constexpr const char* kJsonChecksumKey = "strata.checksum";
inline constexpr const char* kJsonCrc32cKey = "strata.crc32c";

namespace detail {
inline std::string json_crc32c_entry(std::string_view hex) {
  return std::string("\"") + kJsonCrc32cKey + "\": \"" + std::string(hex) + "\"";
}
}  // namespace detail

/// `doc` (a JSON object) as the text write_json_file stores: indented by 2,
/// its digest as the last key (a digest key already in `doc` is replaced).
inline std::string json_text_with_digest(nlohmann::ordered_json doc) {
  check<IoError>(doc.is_object(), "json_text_with_digest: the document must be a JSON object");
  doc.erase(kJsonChecksumKey);
  doc.erase(kJsonCrc32cKey);
  doc[kJsonChecksumKey] = "crc32c";
  doc[kJsonCrc32cKey] = "00000000";
  std::string text = doc.dump(2) + "\n";
  const std::string blank = detail::json_crc32c_entry("00000000");
  const std::size_t at = text.rfind(blank);
  check<IoError>(at != std::string::npos, "json_text_with_digest: the digest entry is missing from the text");
  text.replace(at, blank.size(), detail::json_crc32c_entry(crc32c_hex(crc32c(text))));
  return text;
}

/// Checks `text` (the bytes of `where`) against its digest; `marked` says the
/// document has the checksum key. Returns whether there was a digest. Throws
/// IoError naming `where` on a mismatch or a digest key without the other.
inline bool verify_json_digest(const std::string& text, bool marked, const std::string& where) {
  const std::string prefix = "\"" + std::string(kJsonCrc32cKey) + "\": \"";
  const std::size_t at = text.rfind(prefix);
  check<IoError>((at != std::string::npos) == marked, "'", where, "': it has '",
                 marked ? kJsonChecksumKey : kJsonCrc32cKey, "' but not '", marked ? kJsonCrc32cKey : kJsonChecksumKey,
                 "': the file is corrupt");
  if (at == std::string::npos) return false;
  const std::size_t digits = at + prefix.size();
  const std::string_view stored = std::string_view(text).substr(digits, 8);
  const bool hex = stored.size() == 8 && stored.find_first_not_of("0123456789abcdef") == std::string_view::npos &&
                   digits + 8 < text.size() && text[digits + 8] == '"';
  check<IoError>(hex, "'", where, "': its checksum entry is malformed: the file is corrupt");
  std::string blanked = text;
  blanked.replace(digits, 8, "00000000");
  const std::string got = crc32c_hex(crc32c(blanked));
  check<IoError>(got == stored, "'", where, "': its bytes do not match its checksum (stored ", std::string(stored),
                 ", computed ", got, "): the file is corrupt");
  return true;
}

/// Writes `doc` to `path` with its digest, crash-safely.
inline void write_json_file(const std::string& path, const nlohmann::ordered_json& doc) {
  write_file_atomic(path, json_text_with_digest(doc));
}
inline void write_json_file(const std::string& path, const nlohmann::json& doc) {
  write_json_file(path, nlohmann::ordered_json::parse(doc.dump()));
}

/// Reads a JSON object from `path`, verifying its digest when it has one.
/// Throws IoError naming the file for a missing file, a digest mismatch,
/// invalid JSON or a value that is not an object.
inline nlohmann::json read_json_file(const std::string& path) {
  const std::string text = read_file(path);
  // The marker is looked for in the bytes, not the parsed document: a flip
  // that breaks the syntax must still be reported as a checksum mismatch.
  const bool marked = text.find("\"" + std::string(kJsonChecksumKey) + "\": \"") != std::string::npos;
  verify_json_digest(text, marked, path);  // first: a damaged file says so, whatever else it breaks
  nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  check<IoError>(!j.is_discarded(), "'", path, "': not valid JSON");
  check<IoError>(j.is_object(), "'", path, "': expected a JSON object");
  check<IoError>(!marked || j[kJsonChecksumKey] == "crc32c", "'", path, "': unknown checksum ",
                 j[kJsonChecksumKey].dump(), " (this reader knows crc32c)");
  j.erase(kJsonChecksumKey);
  j.erase(kJsonCrc32cKey);
  return j;
}

}  // namespace strata::io
