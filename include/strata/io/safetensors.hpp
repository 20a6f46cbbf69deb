#pragma once
/// @file
/// safetensors: read (memory-mapped, zero-copy views or copies) and write.
///
/// The format: 8 bytes little-endian u64 N, then N bytes of JSON
/// @verbatim
///   {"__metadata__": {"k": "v"}, "name": {"dtype": "F32", "shape": [2, 3], "data_offsets": [begin, end]}, ...}
/// @endverbatim
/// then the data buffer; offsets are relative to the buffer's start, tensors are
/// row-major little-endian, and the tensors must cover the buffer exactly.
///
/// The writer follows the Rust reference implementation (huggingface/safetensors,
/// safetensors/src/tensor.rs, `prepare` and `Metadata::serialize`), so that its
/// files match the reference byte for byte:
///   - tensors are sorted by dtype alignment, largest first, then by name; the
///     rank is the reference's Dtype enum order (I64 > F64 > F32 > I32 > BF16 >
///     F16 > U8 > BOOL), and the data buffer is laid out in that order;
///   - the header is compact JSON: "__metadata__" first (left out when empty, as
///     the reference does for None), then the tensors in buffer order, each
///     {"dtype":..,"shape":[..],"data_offsets":[b,e]} in that key order;
///   - the header is padded with spaces to a multiple of 8 bytes.
/// One deliberate choice where the reference has none: metadata keys are
/// written sorted (the reference's HashMap order is unspecified).
///
/// Checksums. Unless WriteOptions::checksums is false, the writer adds two
/// metadata entries (CRC32C, crc32c.hpp, as 8 lowercase hex digits):
///   "strata.crc32c.tensors"  each tensor's data, comma-separated, tensors in
///                            name order (keys());
///   "strata.crc32c.header"   the 8-byte length prefix and the padded header,
///                            computed with this entry's value "00000000".
/// Any reader of safetensors still reads such a file (they are metadata).
/// SafetensorsFile checks both when they are present, by default before
/// anything is read; a file without them (PyTorch's, or ours written without)
/// opens unchecked. The two keys are reserved and do not appear in metadata().
///
/// The reader treats every byte as hostile: each way a file can be wrong is an
/// IoError saying what is wrong, before anything is allocated from its numbers
/// (the header is checked as it streams by: safetensors_header.hpp).
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "../core/shape.hpp"
#include "../ops/tensor_ops.hpp"
#include "crc32c.hpp"
#include "file.hpp"
#include "file_dtype.hpp"
#include "safetensors_header.hpp"

namespace strata::io {

/// Largest header the reader accepts (the reference's limit).
inline constexpr uint64_t kSafetensorsMaxHeader = 100'000'000;

/// The metadata keys of the checksums (reserved).
inline constexpr const char* kCrc32cHeaderKey = "strata.crc32c.header";
inline constexpr const char* kCrc32cTensorsKey = "strata.crc32c.tensors";

/// How a file is written.
struct WriteOptions {
  bool checksums = true;  ///< add the CRC32C entries; false writes the reference's bytes exactly
};

/// How a file is read.
struct ReadOptions {
  /// Check the checksums a file carries when it is opened. false skips the
  /// data's (the header's is always checked: it costs one pass over the
  /// header): for large files mapped to be read in part, at the risk of
  /// reading corrupt data.
  bool verify = true;
};

/// A tensor for the writer, type-erased: name, dtype, shape and its row-major
/// bytes. `keep` owns whatever `bytes` points into.
struct TensorEntry {
  std::string name;
  FileDtype dtype = FileDtype::f32;
  std::vector<int64_t> shape;
  std::span<const std::byte> bytes;
  std::shared_ptr<const void> keep;

  /// No copy when `t` is already contiguous; the entry keeps its storage alive.
  template <Element T>
  static TensorEntry from(std::string name, const Tensor<T>& t) {
    Tensor<T> c = t.detach().contiguous();
    TensorEntry e;
    e.name = std::move(name);
    e.dtype = file_dtype_of<T>();
    e.shape = c.shape().vec();
    e.bytes = {reinterpret_cast<const std::byte*>(c.data()), static_cast<std::size_t>(c.numel()) * sizeof(T)};
    e.keep = c.storage();
    return e;
  }
  /// Bytes given as they are to be stored (e.g. F16, which has no tensor type).
  static TensorEntry raw(std::string name, FileDtype dtype, std::vector<int64_t> shape, std::vector<std::byte> bytes) {
    auto owned = std::make_shared<std::vector<std::byte>>(std::move(bytes));
    TensorEntry e;
    e.name = std::move(name);
    e.dtype = dtype;
    e.shape = std::move(shape);
    e.bytes = {owned->data(), owned->size()};
    e.keep = owned;
    return e;
  }
};

template <Element T>
std::vector<TensorEntry> to_entries(const std::vector<std::pair<std::string, Tensor<T>>>& named) {
  std::vector<TensorEntry> out;
  out.reserve(named.size());
  for (const auto& [name, t] : named) out.push_back(TensorEntry::from(name, t));
  return out;
}

namespace detail {

// The reference's Dtype enum position: its files sort by it, descending.
constexpr int safetensors_rank(FileDtype d) {
  switch (d) {
    case FileDtype::boolean: return 0;
    case FileDtype::u8: return 1;
    case FileDtype::f16: return 7;
    case FileDtype::bf16: return 8;
    case FileDtype::i32: return 9;
    case FileDtype::f32: return 11;
    case FileDtype::f64: return 12;
    case FileDtype::i64: return 13;
  }
  return -1;
}

inline std::string json_string(const std::string& s, const char* what) {
  try {
    return nlohmann::json(s).dump();  // same escaping as serde_json: \" \\ \b \f \n \r \t \u00xx, UTF-8 kept
  } catch (const nlohmann::json::exception&) {
    throw ValueError(strata::detail::cat("save_safetensors: ", what, " ", quote_untrusted(s), " is not valid UTF-8"));
  }
}

struct Prepared {
  std::string header;  // padded JSON
  std::vector<const TensorEntry*> order;
};

inline Prepared prepare_safetensors(const std::vector<TensorEntry>& entries, const Metadata& metadata) {
  Prepared p;
  std::set<std::string_view> names;
  for (const auto& e : entries) {
    check<ValueError>(e.name != "__metadata__", "save_safetensors: '__metadata__' is reserved and cannot name a tensor");
    check<ValueError>(names.insert(e.name).second, "save_safetensors: duplicate tensor name ", quote_untrusted(e.name));
    check<ShapeError>(e.shape.size() <= static_cast<std::size_t>(kMaxDims), "save_safetensors: tensor ",
                      quote_untrusted(e.name), " has ", e.shape.size(), " dimensions; at most ", kMaxDims, " are supported");
    uint64_t numel = 0;
    check<ShapeError>(dims_fit(e.shape, file_dtype_size(e.dtype), &numel), "save_safetensors: tensor ",
                      quote_untrusted(e.name), " has a negative or too large dimension");
    check<ShapeError>(numel * file_dtype_size(e.dtype) == e.bytes.size(), "save_safetensors: tensor ",
                      quote_untrusted(e.name), " of ", numel, " ", file_dtype_name(e.dtype), " elements has ",
                      e.bytes.size(), " bytes");
    p.order.push_back(&e);
  }
  std::sort(p.order.begin(), p.order.end(), [](const TensorEntry* a, const TensorEntry* b) {
    int ra = safetensors_rank(a->dtype), rb = safetensors_rank(b->dtype);
    if (ra != rb) return ra > rb;
    return a->name < b->name;  // bytewise, as Rust's str ordering
  });

  std::string& h = p.header;
  h = "{";
  if (!metadata.empty()) {
    h += "\"__metadata__\":{";
    bool first = true;
    for (const auto& [k, v] : metadata) {
      if (!first) h += ',';
      first = false;
      h += json_string(k, "metadata key");
      h += ':';
      h += json_string(v, "metadata value");
    }
    h += '}';
  }
  uint64_t offset = 0;
  for (const TensorEntry* e : p.order) {
    if (h.size() > 1) h += ',';
    h += json_string(e->name, "tensor name");
    h += ":{\"dtype\":\"";
    h += file_dtype_name(e->dtype);
    h += "\",\"shape\":[";
    for (std::size_t i = 0; i < e->shape.size(); ++i) {
      if (i) h += ',';
      h += std::to_string(e->shape[i]);
    }
    h += "],\"data_offsets\":[";
    h += std::to_string(offset);
    h += ',';
    offset += e->bytes.size();
    h += std::to_string(offset);
    h += "]}";
  }
  h += '}';
  h.append((8 - h.size() % 8) % 8, ' ');
  return p;
}

inline std::string le_u64(uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[static_cast<std::size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xffu);
  return s;
}

// The header's checksum entry as it appears in the header's bytes, with the
// given value. Its value is 8 hex digits and its key needs no escaping, so
// this byte string occurs exactly there: anywhere else in the header, inside
// a JSON string, its quotes would be escaped.
inline std::string crc32c_header_entry(std::string_view value) {
  return strata::detail::cat('"', kCrc32cHeaderKey, "\":\"", value, '"');
}

// The prefix and header with the checksum entries filled in.
inline Prepared prepare_checked(const std::vector<TensorEntry>& entries, Metadata metadata, const WriteOptions& o) {
  if (!o.checksums) return prepare_safetensors(entries, metadata);
  for (const char* k : {kCrc32cHeaderKey, kCrc32cTensorsKey})
    check<ValueError>(metadata.count(k) == 0, "save_safetensors: the metadata key '", k,
                      "' is reserved for the file's checksums");
  std::vector<const TensorEntry*> by_name;
  for (const auto& e : entries) by_name.push_back(&e);
  std::sort(by_name.begin(), by_name.end(), [](const TensorEntry* a, const TensorEntry* b) { return a->name < b->name; });
  std::string list;
  for (const TensorEntry* e : by_name) {
    if (!list.empty()) list += ',';
    list += crc32c_hex(crc32c(e->bytes));
  }
  metadata[kCrc32cTensorsKey] = list;
  metadata[kCrc32cHeaderKey] = "00000000";
  Prepared p = prepare_safetensors(entries, metadata);
  const std::string blank = crc32c_header_entry("00000000");
  const std::size_t at = p.header.find(blank);
  check<ValueError>(at != std::string::npos, "save_safetensors: internal error: the checksum entry is missing");
  const uint32_t crc = crc32c(p.header, crc32c(le_u64(p.header.size())));
  p.header.replace(at, blank.size(), crc32c_header_entry(crc32c_hex(crc)));
  return p;
}

}  // namespace detail

/// Writes the file's bytes through `w` (checkpoints pass a temp file they sync and rename).
inline void write_safetensors(FileWriter& w, const std::vector<TensorEntry>& entries, const Metadata& metadata = {},
                              const WriteOptions& options = {}) {
  auto p = detail::prepare_checked(entries, metadata, options);
  w.write(detail::le_u64(p.header.size()));
  w.write(p.header);
  for (const TensorEntry* e : p.order) w.write(e->bytes);
}

inline std::string serialize_safetensors(const std::vector<TensorEntry>& entries, const Metadata& metadata = {},
                                         const WriteOptions& options = {}) {
  auto p = detail::prepare_checked(entries, metadata, options);
  std::string out = detail::le_u64(p.header.size()) + p.header;
  for (const TensorEntry* e : p.order) out.append(reinterpret_cast<const char*>(e->bytes.data()), e->bytes.size());
  return out;
}

inline void save_safetensors(const std::string& path, const std::vector<TensorEntry>& entries,
                             const Metadata& metadata = {}, const WriteOptions& options = {}) {
  FileWriter w(path);
  write_safetensors(w, entries, metadata, options);
  w.close();
}

/// A module's state_dict() (or any named tensors of one type).
template <Element T>
void save_safetensors(const std::string& path, const std::vector<std::pair<std::string, Tensor<T>>>& named,
                      const Metadata& metadata = {}, const WriteOptions& options = {}) {
  save_safetensors(path, to_entries(named), metadata, options);
}

/// A parsed safetensors file. Views it hands out share ownership of the bytes,
/// so they stay valid after the SafetensorsFile is gone.
class SafetensorsFile {
 public:
  /// Maps the file (copy-on-write: views may be modified in place; the file never changes).
  explicit SafetensorsFile(const std::string& path, const ReadOptions& options = {}) : path_(path) {
    auto m = std::make_shared<MappedFile>(path, MappedFile::Access::copy_on_write);
    base_ = m->mutable_data();
    size_ = m->size();
    owner_ = std::move(m);
    parse(options);
  }
  /// Parses bytes held in memory (the fuzzer and tests use this).
  static SafetensorsFile from_bytes(std::string bytes, std::string name = "<memory>", const ReadOptions& options = {}) {
    auto s = std::make_shared<std::string>(std::move(bytes));
    return SafetensorsFile(s, reinterpret_cast<std::byte*>(s->data()), s->size(), std::move(name), options);
  }

  /// Whether the file carries checksums (and so was checked when opened).
  bool has_checksums() const { return checked_header_; }
  /// Checks every tensor's data against its checksum now (after opening with
  /// ReadOptions::verify false); an IoError names the first that differs.
  void verify() const {
    for (const auto& [name, crc] : tensor_crc_) {
      const uint32_t got = crc32c(bytes(name));
      if (got != crc)
        fail("tensor ", quote_untrusted(name), ": its data does not match its checksum (stored ", crc32c_hex(crc),
             ", computed ", crc32c_hex(got), "): the file is corrupt");
    }
  }

  const std::string& path() const { return path_; }
  /// Tensor names, sorted.
  std::vector<std::string> keys() const {
    std::vector<std::string> k;
    k.reserve(tensors_.size());
    for (const auto& kv : tensors_) k.push_back(kv.first);
    return k;
  }
  std::size_t size() const { return tensors_.size(); }
  bool contains(const std::string& name) const { return tensors_.count(name) != 0; }
  const Metadata& metadata() const { return metadata_; }
  const SafetensorsInfo& info(const std::string& name) const {
    auto it = tensors_.find(name);
    check<ValueError>(it != tensors_.end(), "safetensors: '", path_, "' has no tensor ", quote_untrusted(name));
    return it->second;
  }
  FileDtype dtype(const std::string& name) const { return info(name).dtype; }
  const std::vector<int64_t>& shape(const std::string& name) const { return info(name).shape; }
  /// The tensor's bytes inside the file (row-major, little-endian).
  std::span<const std::byte> bytes(const std::string& name) const {
    const auto& i = info(name);
    return {data_ + i.begin, static_cast<std::size_t>(i.end - i.begin)};
  }
  /// The whole file's bytes (the mapping, for a file).
  std::span<const std::byte> file_bytes() const { return {base_, size_}; }
  /// Byte offset of the data buffer in the file.
  uint64_t data_offset() const { return static_cast<uint64_t>(data_ - base_); }

  /// Zero-copy: the tensor's storage is the file's memory (copy-on-write pages).
  template <Element T>
  Tensor<T> view(const std::string& name) const {
    const auto& i = info(name);
    check_dtype<T>(name, i, "view");
    std::byte* p = data_ + i.begin;
    check<IoError>(reinterpret_cast<uintptr_t>(p) % alignof(T) == 0, "safetensors: '", path_, "': tensor ",
                   quote_untrusted(name), " starts at byte ", data_offset() + i.begin,
                   ", not aligned for its type; get<T>() reads a copy");
    std::size_t n = static_cast<std::size_t>(i.end - i.begin);
    if constexpr (std::is_same_v<T, bool>) detail::check_bool_bytes(p, n, what(name));
    auto storage = std::make_shared<Storage>(static_cast<void*>(p), n, [keep = owner_](void*) {});
    Shape s(i.shape);
    return Tensor<T>(std::move(storage), s, contiguous_strides(s), 0);
  }
  /// A copy in fresh memory; T must be the file's dtype.
  template <Element T>
  Tensor<T> get(const std::string& name) const {
    const auto& i = info(name);
    check_dtype<T>(name, i, "get");
    Tensor<T> out{Shape(i.shape)};
    std::size_t n = static_cast<std::size_t>(i.end - i.begin);
    if constexpr (std::is_same_v<T, bool>) detail::check_bool_bytes(data_ + i.begin, n, what(name));
    if (n > 0) std::memcpy(static_cast<void*>(out.data()), data_ + i.begin, n);
    return out;
  }
  /// A copy converted to U from whatever the file holds (F16 -> float, F64 -> float, ...).
  /// Floating values that do not fit an integer U are an IoError.
  template <Element U>
  Tensor<U> get_as(const std::string& name) const {
    const auto& i = info(name);
    Tensor<U> out{Shape(i.shape)};
    detail::convert_elements(i.dtype, data_ + i.begin, static_cast<std::size_t>(out.numel()), out.data(), what(name));
    return out;
  }
  /// Every tensor converted to T, in keys() order: for Module::load_state_dict.
  template <Element T>
  std::vector<std::pair<std::string, Tensor<T>>> state_dict() const {
    std::vector<std::pair<std::string, Tensor<T>>> out;
    out.reserve(tensors_.size());
    for (const auto& kv : tensors_) out.emplace_back(kv.first, get_as<T>(kv.first));
    return out;
  }
  /// All tensors as writer entries over this file's bytes (no copy), to re-save or merge.
  std::vector<TensorEntry> entries() const {
    std::vector<TensorEntry> out;
    out.reserve(tensors_.size());
    for (const auto& [name, i] : tensors_) {
      TensorEntry e;
      e.name = name;
      e.dtype = i.dtype;
      e.shape = i.shape;
      e.bytes = bytes(name);
      e.keep = owner_;
      out.push_back(std::move(e));
    }
    return out;
  }

 private:
  SafetensorsFile(std::shared_ptr<void> owner, std::byte* base, std::size_t size, std::string name,
                  const ReadOptions& options)
      : path_(std::move(name)), owner_(std::move(owner)), base_(base), size_(size) {
    parse(options);
  }

  std::string what(const std::string& name) const {
    return strata::detail::cat("safetensors: '", path_, "': tensor ", quote_untrusted(name));
  }
  template <Element T>
  void check_dtype(const std::string& name, const SafetensorsInfo& i, const char* op) const {
    check<DtypeError>(i.dtype == file_dtype_of<T>(), what(name), " is ", file_dtype_name(i.dtype), ", not ",
                      file_dtype_name(file_dtype_of<T>()), " as ", op, "<", dtype_name(dtype_of<T>()),
                      "> asks; get_as<T>() converts");
  }
  template <class... A>
  [[noreturn]] void fail(A&&... a) const {
    throw IoError(strata::detail::cat("safetensors: '", path_, "': ", std::forward<A>(a)...));
  }

  void parse(const ReadOptions& options) {
    if (size_ < 8) fail("the file is ", size_, " bytes, shorter than the 8-byte header length");
    uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<uint8_t>(base_[i]);
    if (n > kSafetensorsMaxHeader)
      fail("header length ", n, " is larger than the ", kSafetensorsMaxHeader, "-byte limit");
    if (n > size_ - 8) fail("header length ", n, " runs past the end of the file (", size_, " bytes); truncated?");
    const auto* hb = reinterpret_cast<const char*>(base_ + 8);
    data_ = base_ + 8 + n;
    const uint64_t buffer = size_ - 8 - n;

    // nlohmann stops at a NUL as if the input ended there; the reference (and JSON) reject it.
    if (std::memchr(hb, '\0', static_cast<std::size_t>(n)) != nullptr)
      fail("the header contains a NUL byte, which JSON does not allow");
    detail::SafetensorsHeaderSax sax(buffer, tensors_, metadata_);
    bool ok = false;
    try {
      ok = nlohmann::json::sax_parse(hb, hb + n, &sax);
    } catch (const nlohmann::json::exception& e) {
      fail("the header is not valid JSON: ", e.what());
    }
    if (!ok) fail(sax.error().empty() ? std::string("the header is not valid JSON") : sax.error());

    struct Span {
      uint64_t begin, end;
      const std::string* name;
    };
    std::vector<Span> spans;
    spans.reserve(tensors_.size());
    for (const auto& [name, info] : tensors_) spans.push_back({info.begin, info.end, &name});

    // The tensors must tile the buffer: no overlap, no hole, nothing after.
    std::sort(spans.begin(), spans.end(), [](const Span& a, const Span& b) {
      return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
    });
    uint64_t at = 0;
    const std::string* prev = nullptr;
    for (const Span& s : spans) {
      if (s.begin < at)
        fail("tensor ", quote_untrusted(*s.name), " (bytes ", s.begin, "..", s.end, ") overlaps tensor ",
             quote_untrusted(*prev), " (ending at ", at, ")");
      if (s.begin > at)
        fail("the data buffer has a hole: bytes ", at, "..", s.begin, " before tensor ", quote_untrusted(*s.name),
             " belong to no tensor");
      at = s.end;
      prev = s.name;
    }
    if (at != buffer)
      fail("the data buffer has ", buffer - at, " bytes after the last tensor (ends at ", at, " of ", buffer,
           ") that belong to no tensor");
    check_checksums(std::string_view(hb, static_cast<std::size_t>(n)));
    if (options.verify) verify();
  }

  static bool parse_hex(std::string_view s, uint32_t& out) {
    if (s.size() != 8) return false;
    out = 0;
    for (char c : s) {
      const int d = c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
      if (d < 0) return false;
      out = (out << 4) | static_cast<uint32_t>(d);
    }
    return true;
  }

  // The header's checksum now, the tensors' stored ones kept for verify();
  // both entries leave metadata_.
  void check_checksums(std::string_view header) {
    const auto h = metadata_.find(kCrc32cHeaderKey), t = metadata_.find(kCrc32cTensorsKey);
    if (h == metadata_.end() && t == metadata_.end()) return;  // written without checksums
    if (h == metadata_.end() || t == metadata_.end())
      fail("the header has '", h == metadata_.end() ? kCrc32cTensorsKey : kCrc32cHeaderKey, "' but not '",
           h == metadata_.end() ? kCrc32cHeaderKey : kCrc32cTensorsKey, "': the file is corrupt");
    uint32_t stored = 0;
    if (!parse_hex(h->second, stored))
      fail("the header checksum ", quote_untrusted(h->second), " is not 8 lowercase hex digits: the file is corrupt");
    std::string blanked(header);
    const std::string entry = detail::crc32c_header_entry(h->second);
    const std::size_t at = blanked.find(entry);
    if (at == std::string::npos) fail("the header checksum entry is not where it is written: the file is corrupt");
    blanked.replace(at, entry.size(), detail::crc32c_header_entry("00000000"));
    const uint32_t got = crc32c(blanked, crc32c(std::span<const std::byte>(base_, 8)));
    if (got != stored)
      fail("the header does not match its checksum (stored ", h->second, ", computed ", crc32c_hex(got),
           "): the file is corrupt");
    checked_header_ = true;
    std::vector<uint32_t> crcs;
    const std::string& list = t->second;
    for (std::size_t b = 0; b <= list.size() && !list.empty();) {
      const std::size_t e = std::min(list.find(',', b), list.size());
      uint32_t v = 0;
      if (!parse_hex(std::string_view(list).substr(b, e - b), v))
        fail("the tensor checksums are not comma-separated 8-digit hex numbers: the file is corrupt");
      crcs.push_back(v);
      b = e + 1;
    }
    if (crcs.size() != tensors_.size())
      fail("the header lists ", crcs.size(), " tensor checksums for ", tensors_.size(), " tensors: the file is corrupt");
    std::size_t i = 0;
    for (const auto& kv : tensors_) tensor_crc_.emplace_back(kv.first, crcs[i++]);
    metadata_.erase(kCrc32cHeaderKey);
    metadata_.erase(kCrc32cTensorsKey);
  }

  std::string path_;
  std::shared_ptr<void> owner_;
  std::byte* base_ = nullptr;
  std::byte* data_ = nullptr;
  std::size_t size_ = 0;
  std::map<std::string, SafetensorsInfo> tensors_;
  Metadata metadata_;
  std::vector<std::pair<std::string, uint32_t>> tensor_crc_;  // stored data checksums, in name order
  bool checked_header_ = false;
};

/// Every tensor of a file converted to T (names as saved: a module's state_dict names).
template <Element T>
std::vector<std::pair<std::string, Tensor<T>>> load_safetensors(const std::string& path) {
  return SafetensorsFile(path).state_dict<T>();
}

}  // namespace strata::io
