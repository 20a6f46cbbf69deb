#pragma once
// Teacher files: one safetensors file holding a TeacherOutputs (the tensor
// names are the field names of teacher_outputs.hpp) and a string metadata map:
//
//   format   "geolam-teacher"             version  "1"
//   grid_h   query grid rows (decimal)    grid_w   query grid columns (decimal)
//   teacher  who predicted: "synthetic", "d4rt", ...
//   source   the dataset the clips come from (may be empty)
//   config   free text; the synthetic teacher writes its TeacherConfig as JSON
//
// A real D4RT's predictions go into the same file: write the tensors below
// with these names, dtypes and frames (any safetensors writer will do) and
// the metadata above. Other tensors and metadata keys are ignored on load.
//
// Validation (validate(), also run by save and load) rejects, with a sentence
// naming the tensor and the first bad element: a missing tensor, a wrong
// dtype, shapes that disagree, Q != grid_h·grid_w, NaN or Inf, visibility or
// confidence outside [0,1], query_uv outside [0,1], uv outside
// [-kUvMargin, 1 + kUvMargin] (points may leave the image, but a teacher
// that puts them at ±1e6 is broken), normals that are not unit length
// where visibility > 0, k <= 0, t < 0 or episode < 0.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <system_error>
#include <utility>
#include <vector>

#include <strata/io.hpp>

#include "geolam/common/folder_index.hpp"
#include "geolam/teacher/teacher_outputs.hpp"

namespace geolam {

inline constexpr const char* kTeacherFormat = "geolam-teacher";
inline constexpr int kTeacherVersion = 1;
// A teacher folder's index (common/folder_index.hpp), written last by geolam_teacher.
inline constexpr const char* kTeacherIndexFile = "teacher.json";
inline constexpr const char* kTeacherIndexFormat = "geolam-teacher-index";
// uv may leave [0,1] by this much (a point that leaves the image is still tracked).
inline constexpr double kUvMargin = 1.0;
// | |n| - 1 | allowed for a normal where visibility > 0 (a float32 round trip is ~1e-7).
inline constexpr double kNormalTolerance = 1e-3;

struct TeacherFileInfo {
  std::string teacher = "synthetic";  // "synthetic", "d4rt", ...
  std::string source;                 // dataset the clips come from
  std::string config;                 // free text (the synthetic teacher: its TeacherConfig as JSON)
};

struct TeacherFile {
  TeacherOutputs outputs;
  TeacherFileInfo info;
};

namespace teacher_detail {

template <class... A>
std::string cat(A&&... a) {
  std::ostringstream os;
  (os << ... << std::forward<A>(a));
  return os.str();
}

template <class... A>
[[noreturn]] void fail(const std::string& where, A&&... a) {
  std::string msg = where;
  msg += ": ";
  msg += cat(std::forward<A>(a)...);
  throw std::runtime_error(msg);
}

inline std::string shape_string(const std::vector<int64_t>& s) {
  std::string out = "[";
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (i) out += ',';
    out += std::to_string(s[i]);
  }
  return out + "]";
}

// Flat row-major index -> "[b,q,e,c]" so a message points at the element.
inline std::string index_string(const std::vector<int64_t>& shape, int64_t flat) {
  std::vector<int64_t> idx(shape.size());
  for (std::size_t d = shape.size(); d-- > 0;) {
    idx[d] = shape[d] > 0 ? flat % shape[d] : 0;
    flat = shape[d] > 0 ? flat / shape[d] : 0;
  }
  return shape_string(idx);
}

template <class T>
struct Named {
  const char* name;
  const strata::Tensor<T>* t;
};

template <class T>
std::span<const T> values(const strata::Tensor<T>& t) {
  return {t.data(), static_cast<std::size_t>(t.numel())};
}

inline void check_shape(const std::string& where, const char* name, const strata::Tensor<float>& t,
                        const std::vector<int64_t>& want, const std::string& why) {
  if (!t.defined()) fail(where, "tensor '", name, "' is missing");
  if (t.shape().vec() != want)
    fail(where, "tensor '", name, "' has shape ", shape_string(t.shape().vec()), ", expected ", shape_string(want),
         " (", why, ")");
}

inline void check_finite(const std::string& where, const char* name, const strata::Tensor<float>& t) {
  auto v = values(t);
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      fail(where, "tensor '", name, "' has ", std::isnan(v[i]) ? "a NaN" : "an Inf", " at ",
           index_string(t.shape().vec(), static_cast<int64_t>(i)));
}

inline void check_range(const std::string& where, const char* name, const strata::Tensor<float>& t, double lo,
                        double hi) {
  auto v = values(t);
  for (std::size_t i = 0; i < v.size(); ++i)
    if (v[i] < lo || v[i] > hi)
      fail(where, "tensor '", name, "' has ", v[i], " at ", index_string(t.shape().vec(), static_cast<int64_t>(i)),
           ", outside [", lo, ", ", hi, "]");
}

inline int64_t parse_dim(const std::string& where, const strata::io::Metadata& m, const char* key) {
  auto it = m.find(key);
  if (it == m.end()) fail(where, "metadata has no '", key, "'");
  const std::string& s = it->second;
  int64_t v = 0;
  bool ok = !s.empty() && s.size() <= 9;
  for (char c : s) {
    ok = ok && c >= '0' && c <= '9';
    if (ok) v = v * 10 + (c - '0');
  }
  if (!ok || v <= 0)
    fail(where, "metadata '", key, "' is ", strata::io::quote_untrusted(s), ", not a positive integer");
  return v;
}

inline const std::string& meta(const std::string& where, const strata::io::Metadata& m, const char* key) {
  auto it = m.find(key);
  if (it == m.end()) fail(where, "metadata has no '", key, "'");
  return it->second;
}

template <class T>
strata::Tensor<T> read_tensor(const std::string& where, const strata::io::SafetensorsFile& f, const char* name) {
  if (!f.contains(name)) fail(where, "the file has no tensor '", name, "'");
  auto want = strata::io::file_dtype_of<T>();
  auto got = f.dtype(name);
  if (got != want)
    fail(where, "tensor '", name, "' is ", strata::io::file_dtype_name(got), ", expected ",
         strata::io::file_dtype_name(want));
  return f.get<T>(name);
}

// Copies each part's rows into one tensor along dim 0.
template <class T>
strata::Tensor<T> cat_rows(const std::vector<const strata::Tensor<T>*>& parts) {
  std::vector<int64_t> shape = parts.front()->shape().vec();
  int64_t rows = 0;
  for (const auto* p : parts) rows += p->shape()[0];
  shape[0] = rows;
  strata::Tensor<T> out{strata::Shape(shape)};
  T* dst = out.data();
  for (const auto* p : parts) {
    strata::Tensor<T> c = p->contiguous();
    if (c.numel() > 0) std::memcpy(static_cast<void*>(dst), c.data(), static_cast<std::size_t>(c.numel()) * sizeof(T));
    dst += c.numel();
  }
  return out;
}

}  // namespace teacher_detail

// Checks shapes, dtypes (by construction), value ranges and normals; throws
// std::runtime_error whose message starts with `where`.
inline void validate(const TeacherOutputs& o, const std::string& where = "teacher outputs") {
  using namespace teacher_detail;
  if (o.grid_h <= 0 || o.grid_w <= 0)
    fail(where, "the query grid is ", o.grid_h, "x", o.grid_w, "; both must be positive");
  const Named<int64_t> ints[] = {{"t", &o.t}, {"k", &o.k}, {"episode", &o.episode}};
  for (const auto& x : ints)
    if (!x.t->defined()) fail(where, "tensor '", x.name, "' is missing");
  if (o.t.ndim() != 1) fail(where, "tensor 't' has shape ", shape_string(o.t.shape().vec()), ", expected [B]");
  const int64_t B = o.t.shape()[0];
  if (!o.query_uv.defined()) fail(where, "tensor 'query_uv' is missing");
  if (o.query_uv.ndim() != 2 || o.query_uv.shape()[1] != 2)
    fail(where, "tensor 'query_uv' has shape ", shape_string(o.query_uv.shape().vec()), ", expected [Q,2]");
  const int64_t Q = o.query_uv.shape()[0];
  if (Q != o.grid_h * o.grid_w)
    fail(where, "'query_uv' has ", Q, " queries but the grid is ", o.grid_h, "x", o.grid_w, " = ", o.grid_h * o.grid_w);

  const std::string why = teacher_detail::cat("B = ", B, " clips from 't', Q = ", Q, " queries from 'query_uv'");
  for (const auto& x : ints)
    if (x.t->shape().vec() != std::vector<int64_t>{B})
      fail(where, "tensor '", x.name, "' has shape ", shape_string(x.t->shape().vec()), ", expected [", B, "] (", why,
           ")");
  check_shape(where, "points", o.points, {B, Q, 2, 3}, why);
  check_shape(where, "normals", o.normals, {B, Q, 2, 3}, why);
  check_shape(where, "uv", o.uv, {B, Q, 2, 2}, why);
  check_shape(where, "visibility", o.visibility, {B, Q, 2}, why);
  check_shape(where, "confidence", o.confidence, {B, Q, 2}, why);

  // Views handed in by a caller need not be contiguous; the checks read flat memory.
  TeacherOutputs c = o;
  for (strata::Tensor<float>* t : {&c.query_uv, &c.points, &c.normals, &c.uv, &c.visibility, &c.confidence})
    *t = t->contiguous();
  c.t = o.t.contiguous();
  c.k = o.k.contiguous();
  c.episode = o.episode.contiguous();

  const Named<float> floats[] = {{"query_uv", &c.query_uv},     {"points", &c.points}, {"normals", &c.normals},
                                 {"uv", &c.uv},                 {"visibility", &c.visibility},
                                 {"confidence", &c.confidence}};
  for (const auto& x : floats) check_finite(where, x.name, *x.t);
  check_range(where, "query_uv", c.query_uv, 0.0, 1.0);
  check_range(where, "visibility", c.visibility, 0.0, 1.0);
  check_range(where, "confidence", c.confidence, 0.0, 1.0);
  check_range(where, "uv", c.uv, -kUvMargin, 1.0 + kUvMargin);

  auto tv = values(c.t), kv = values(c.k), ev = values(c.episode);
  for (int64_t b = 0; b < B; ++b) {
    if (kv[b] <= 0) fail(where, "clip ", b, " has stride k = ", kv[b], "; k must be positive");
    if (tv[b] < 0) fail(where, "clip ", b, " has source frame t = ", tv[b], "; t must be >= 0");
    if (ev[b] < 0) fail(where, "clip ", b, " has episode ", ev[b], "; episode must be >= 0");
  }
  const float* n = c.normals.data();
  const float* vis = c.visibility.data();
  for (int64_t i = 0; i < B * Q * 2; ++i) {
    if (vis[i] <= 0.0f) continue;
    double len = std::sqrt(double(n[3 * i]) * n[3 * i] + double(n[3 * i + 1]) * n[3 * i + 1] +
                           double(n[3 * i + 2]) * n[3 * i + 2]);
    if (std::abs(len - 1.0) > kNormalTolerance)
      fail(where, "tensor 'normals' has length ", len, " at ", index_string({B, Q, 2}, i),
           " where visibility is ", vis[i], "; visible normals must be unit vectors");
  }
}

// Clips of several outputs in order (for batching). All parts must share the
// grid and query_uv. -> [sum B, ...]
inline TeacherOutputs concat(std::span<const TeacherOutputs> parts) {
  const std::string where = "concat teacher outputs";
  if (parts.empty()) teacher_detail::fail(where, "no outputs given");
  const TeacherOutputs& first = parts.front();
  for (std::size_t i = 0; i < parts.size(); ++i) {
    validate(parts[i], teacher_detail::cat(where, ": part ", i));
    if (parts[i].grid_h != first.grid_h || parts[i].grid_w != first.grid_w)
      teacher_detail::fail(where, "part ", i, " has a ", parts[i].grid_h, "x", parts[i].grid_w, " grid, part 0 has ",
                           first.grid_h, "x", first.grid_w);
    if (parts[i].query_uv.contiguous().to_vector() != first.query_uv.contiguous().to_vector())
      teacher_detail::fail(where, "part ", i, " has other query positions (query_uv) than part 0");
  }
  auto gather = [&](auto member) {
    using T = typename std::remove_reference_t<decltype(first.*member)>::value_type;
    std::vector<const strata::Tensor<T>*> ps;
    for (const auto& p : parts) ps.push_back(&(p.*member));
    return teacher_detail::cat_rows<T>(ps);
  };
  TeacherOutputs out;
  out.grid_h = first.grid_h;
  out.grid_w = first.grid_w;
  out.query_uv = first.query_uv.contiguous().clone();
  out.points = gather(&TeacherOutputs::points);
  out.normals = gather(&TeacherOutputs::normals);
  out.uv = gather(&TeacherOutputs::uv);
  out.visibility = gather(&TeacherOutputs::visibility);
  out.confidence = gather(&TeacherOutputs::confidence);
  out.t = gather(&TeacherOutputs::t);
  out.k = gather(&TeacherOutputs::k);
  out.episode = gather(&TeacherOutputs::episode);
  return out;
}

// The file's bytes (validates first: an invalid file is never written).
inline std::string serialize_teacher(const TeacherOutputs& o, const TeacherFileInfo& info) {
  validate(o, "save_teacher");
  if (info.teacher.empty()) teacher_detail::fail("save_teacher", "the teacher name is empty");
  using strata::io::TensorEntry;
  std::vector<TensorEntry> entries{
      TensorEntry::from("query_uv", o.query_uv),     TensorEntry::from("points", o.points),
      TensorEntry::from("normals", o.normals),       TensorEntry::from("uv", o.uv),
      TensorEntry::from("visibility", o.visibility), TensorEntry::from("confidence", o.confidence),
      TensorEntry::from("t", o.t),                   TensorEntry::from("k", o.k),
      TensorEntry::from("episode", o.episode)};
  strata::io::Metadata meta{{"format", kTeacherFormat},
                            {"version", std::to_string(kTeacherVersion)},
                            {"grid_h", std::to_string(o.grid_h)},
                            {"grid_w", std::to_string(o.grid_w)},
                            {"teacher", info.teacher},
                            {"source", info.source}};
  if (!info.config.empty()) meta["config"] = info.config;
  return strata::io::serialize_safetensors(entries, meta);
}

// Written crash-safely (strata/io/temp_file.hpp): a crash never leaves a
// half-written teacher file under the final name.
inline void save_teacher(const std::string& path, const TeacherOutputs& o, const TeacherFileInfo& info) {
  try {
    strata::io::write_file_atomic(path, serialize_teacher(o, info));
  } catch (const strata::IoError& err) {
    teacher_detail::fail("save_teacher", err.what());
  }
}

// Reads and validates a parsed file; `where` names it in messages.
inline TeacherFile read_teacher(const strata::io::SafetensorsFile& f, const std::string& where) {
  using namespace teacher_detail;
  const auto& m = f.metadata();
  if (m.count("format") == 0)
    fail(where, "metadata has no 'format'; a teacher file says format = '", kTeacherFormat, "'");
  if (m.at("format") != kTeacherFormat)
    fail(where, "format is ", strata::io::quote_untrusted(m.at("format")), ", expected '", kTeacherFormat, "'");
  if (meta(where, m, "version") != std::to_string(kTeacherVersion))
    fail(where, "version ", strata::io::quote_untrusted(m.at("version")), " is not supported (this reader knows ",
         kTeacherVersion, ")");
  TeacherFile out;
  out.info.teacher = meta(where, m, "teacher");
  if (out.info.teacher.empty()) fail(where, "metadata 'teacher' is empty");
  if (auto it = m.find("source"); it != m.end()) out.info.source = it->second;
  if (auto it = m.find("config"); it != m.end()) out.info.config = it->second;

  TeacherOutputs& o = out.outputs;
  o.grid_h = parse_dim(where, m, "grid_h");
  o.grid_w = parse_dim(where, m, "grid_w");
  o.query_uv = read_tensor<float>(where, f, "query_uv");
  o.points = read_tensor<float>(where, f, "points");
  o.normals = read_tensor<float>(where, f, "normals");
  o.uv = read_tensor<float>(where, f, "uv");
  o.visibility = read_tensor<float>(where, f, "visibility");
  o.confidence = read_tensor<float>(where, f, "confidence");
  o.t = read_tensor<int64_t>(where, f, "t");
  o.k = read_tensor<int64_t>(where, f, "k");
  o.episode = read_tensor<int64_t>(where, f, "episode");
  validate(o, where);
  return out;
}

// A teacher file from bytes in memory (tests, network buffers).
inline TeacherFile parse_teacher(std::string bytes, const std::string& name = "<memory>") {
  const std::string where = teacher_detail::cat("load_teacher: '", name, "'");
  try {
    auto f = strata::io::SafetensorsFile::from_bytes(std::move(bytes), name);
    return read_teacher(f, where);
  } catch (const strata::Error& e) {  // the container is broken: say so as a teacher-file error
    teacher_detail::fail("load_teacher", e.what());
  }
}

inline TeacherFile load_teacher(const std::string& path) {
  const std::string where = teacher_detail::cat("load_teacher: '", path, "'");
  try {
    strata::io::SafetensorsFile f(path);
    return read_teacher(f, where);
  } catch (const strata::Error& e) {
    teacher_detail::fail("load_teacher", e.what());
  }
}

// The teacher files of a complete geolam_teacher folder, as its index lists them.
inline std::vector<std::string> teacher_folder_files(const std::string& dir) {
  return read_folder_index(dir, kTeacherIndexFile, kTeacherIndexFormat, "geolam_teacher").files;
}

}  // namespace geolam
