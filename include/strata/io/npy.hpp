#pragma once
/// @file
/// NumPy .npy files: read format versions 1.0 and 2.0, write 1.0.
///
/// Layout (numpy/lib/format.py): "\x93NUMPY", major, minor, header length
/// (u16 LE in 1.0, u32 LE in 2.0), then an ASCII Python dict literal such as
/// @verbatim
///   {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
/// @endverbatim
/// padded with spaces and ended by '\n' so the data starts at a multiple of 64,
/// then the data. Little-endian descriptors only ('<f4' '<f8' '<i8' '<i4' '<u1'
/// '<b1' '|u1' '|b1', and '<f2' read through load_npy_as), C order only.
///
/// The writer lays the header out as numpy >= 1.22 does (the same 21 spare
/// spaces for growing the first axis, then the padding), so its files match
/// np.save byte for byte. The reader parses the dict by hand and treats every
/// byte as hostile: each problem is an IoError saying what is wrong.
#include <cctype>
#include <cstdint>
#include <cstring>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "../core/error.hpp"
#include "../core/shape.hpp"
#include "../ops/tensor_ops.hpp"
#include "file.hpp"
#include "file_dtype.hpp"

namespace strata::io {

struct NpyHeader {
  FileDtype dtype = FileDtype::f32;
  std::vector<int64_t> shape;
  std::size_t data_offset = 0;  // bytes before the data
  int major = 1, minor = 0;
};

/// Headers are a few hundred bytes; numpy itself refuses more than 10000 by default.
inline constexpr std::size_t kNpyMaxHeader = 1 << 20;

namespace detail {

inline std::string_view npy_descr(FileDtype d) {
  switch (d) {
    case FileDtype::f32: return "<f4";
    case FileDtype::f64: return "<f8";
    case FileDtype::i64: return "<i8";
    case FileDtype::i32: return "<i4";
    case FileDtype::u8: return "|u1";
    case FileDtype::boolean: return "|b1";
    case FileDtype::f16: return "<f2";
    case FileDtype::bf16: return "";  // numpy has no bfloat16
  }
  return "";
}

// A tiny reader for the one Python literal numpy writes: a dict of str keys to
// str, bool or tuple-of-int values.
class NpyDictParser {
 public:
  NpyDictParser(std::string_view s, std::string where) : s_(s), where_(std::move(where)) {}

  NpyHeader parse() {
    NpyHeader h;
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (true) {
      skip_ws();
      if (peek() == '}') {
        ++i_;
        break;
      }
      std::string key = string_literal("a key");
      expect(':');
      if (key == "descr") {
        if (have_descr) fail("the header dict has 'descr' twice");
        have_descr = true;
        h.dtype = dtype_of_descr(string_literal("the 'descr' value"));
      } else if (key == "fortran_order") {
        if (have_order) fail("the header dict has 'fortran_order' twice");
        have_order = true;
        if (boolean()) fail("Fortran-order (column-major) arrays are not supported; save with C order");
      } else if (key == "shape") {
        if (have_shape) fail("the header dict has 'shape' twice");
        have_shape = true;
        h.shape = shape_tuple();
      } else {
        fail("the header dict has an unexpected key '", key, "'");
      }
      skip_ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      expect('}');
      break;
    }
    skip_ws();
    if (i_ != s_.size()) fail("the header has extra characters after the dict");
    if (!have_descr || !have_order || !have_shape)
      fail("the header dict lacks '", !have_descr ? "descr" : !have_order ? "fortran_order" : "shape", "'");
    return h;
  }

 private:
  template <class... A>
  [[noreturn]] void fail(A&&... a) const {
    throw IoError(strata::detail::cat(where_, std::forward<A>(a)...));
  }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void skip_ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  void expect(char c) {
    skip_ws();
    if (peek() != c) fail("the header dict is malformed: expected '", c, "' at character ", i_);
    ++i_;
  }
  std::string string_literal(const char* what) {
    skip_ws();
    char q = peek();
    if (q != '\'' && q != '"') fail("the header dict is malformed: expected ", what, " in quotes at character ", i_);
    std::size_t start = ++i_;
    while (i_ < s_.size() && s_[i_] != q) {
      if (s_[i_] == '\\') fail("the header dict has an escape sequence in a string, which numpy never writes");
      ++i_;
    }
    if (i_ >= s_.size()) fail("the header dict has an unterminated string");
    if (i_ - start > 64) fail("the header dict has an absurdly long string");
    return std::string(s_.substr(start, i_++ - start));
  }
  bool boolean() {
    skip_ws();
    if (s_.substr(i_, 4) == "True") {
      i_ += 4;
      return true;
    }
    if (s_.substr(i_, 5) == "False") {
      i_ += 5;
      return false;
    }
    fail("'fortran_order' must be True or False");
  }
  std::vector<int64_t> shape_tuple() {
    expect('(');
    std::vector<int64_t> shape;
    bool trailing_comma = false;
    while (true) {
      skip_ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      if (peek() == '-') fail("'shape' has a negative dimension");
      if (!std::isdigit(static_cast<unsigned char>(peek()))) fail("'shape' must be a tuple of non-negative integers");
      uint64_t v = 0;
      int digits = 0;
      while (std::isdigit(static_cast<unsigned char>(peek()))) {
        if (++digits > 19) fail("'shape' has an absurdly large dimension");
        v = v * 10 + static_cast<uint64_t>(peek() - '0');
        ++i_;
      }
      if (v > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
        fail("'shape' has an absurdly large dimension");
      if (shape.size() >= static_cast<std::size_t>(kMaxDims))
        fail("'shape' has more than ", kMaxDims, " dimensions, which strata does not support");
      shape.push_back(static_cast<int64_t>(v));
      skip_ws();
      trailing_comma = false;
      if (peek() == ',') {
        ++i_;
        trailing_comma = true;
        continue;
      }
      if (peek() != ')') fail("'shape' must be a tuple of non-negative integers");
    }
    // Python: (3) is the int 3, not a tuple; numpy rejects it, and so do we.
    if (shape.size() == 1 && !trailing_comma) fail("'shape' must be a tuple; (n) is not one, (n,) is");
    return shape;
  }
  FileDtype dtype_of_descr(const std::string& d) {
    if (d == "<f4") return FileDtype::f32;
    if (d == "<f8") return FileDtype::f64;
    if (d == "<i8") return FileDtype::i64;
    if (d == "<i4") return FileDtype::i32;
    if (d == "<u1" || d == "|u1") return FileDtype::u8;
    if (d == "<b1" || d == "|b1") return FileDtype::boolean;
    if (d == "<f2") return FileDtype::f16;
    if (!d.empty() && d[0] == '>') fail("big-endian data ('", d, "') is not supported");
    fail("unsupported dtype descriptor '", d, "' (strata reads <f4 <f8 <i8 <i4 |u1 |b1 <f2)");
  }

  std::string_view s_;
  std::string where_;
  std::size_t i_ = 0;
};

}  // namespace detail

/// Parses and checks the header, including that the data that follows has
/// exactly the bytes the dtype and shape need.
inline NpyHeader parse_npy_header(std::span<const std::byte> file, const std::string& name = "<memory>") {
  const std::string where = strata::detail::cat("npy: '", name, "': ");
  auto fail = [&](auto&&... a) { throw IoError(strata::detail::cat(where, a...)); };
  auto byte = [&](std::size_t i) { return static_cast<uint8_t>(file[i]); };
  if (file.size() < 10) fail("the file is ", file.size(), " bytes, too short for an .npy header");
  static constexpr unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (std::memcmp(file.data(), magic, 6) != 0) fail("not an .npy file (the magic string \\x93NUMPY is missing)");
  NpyHeader h;
  h.major = byte(6);
  h.minor = byte(7);
  std::size_t len = 0, prefix = 0;
  if (h.major == 1 && h.minor == 0) {
    len = byte(8) | (static_cast<std::size_t>(byte(9)) << 8);
    prefix = 10;
  } else if (h.major == 2 && h.minor == 0) {
    if (file.size() < 12) fail("the file is ", file.size(), " bytes, too short for a version 2.0 header");
    for (int i = 3; i >= 0; --i) len = (len << 8) | byte(8 + static_cast<std::size_t>(i));
    prefix = 12;
  } else {
    fail("format version ", h.major, ".", h.minor, " is not supported (1.0 and 2.0 are)");
  }
  if (len > kNpyMaxHeader) fail("header length ", len, " is larger than the ", kNpyMaxHeader, "-byte limit");
  if (len > file.size() - prefix)
    fail("header length ", len, " runs past the end of the file (", file.size(), " bytes); truncated?");
  std::string_view text(reinterpret_cast<const char*>(file.data()) + prefix, len);
  NpyHeader parsed = detail::NpyDictParser(text, where).parse();
  h.dtype = parsed.dtype;
  h.shape = std::move(parsed.shape);
  h.data_offset = prefix + len;

  uint64_t numel = 0;
  if (!detail::dims_fit(h.shape, file_dtype_size(h.dtype), &numel))
    fail("shape ", Shape(h.shape), " has too many elements (the byte count overflows)");
  const uint64_t want = numel * file_dtype_size(h.dtype);
  const uint64_t have = file.size() - h.data_offset;
  if (have < want) fail("the data is truncated: shape ", Shape(h.shape), " needs ", want, " bytes, the file has ", have);
  if (have > want) fail("the file has ", have - want, " bytes after the array data");
  return h;
}

/// The array as T; T must be the file's dtype (DtypeError otherwise).
template <Element T>
Tensor<T> npy_from_bytes(std::span<const std::byte> file, const std::string& name = "<memory>") {
  NpyHeader h = parse_npy_header(file, name);
  check<DtypeError>(h.dtype == file_dtype_of<T>(), "npy: '", name, "': the array is ", detail::npy_descr(h.dtype),
                    ", not ", dtype_name(dtype_of<T>()), "; load_npy_as<T>() converts");
  Tensor<T> out{Shape(h.shape)};
  const std::byte* p = file.data() + h.data_offset;
  std::size_t n = static_cast<std::size_t>(out.numel()) * sizeof(T);
  if constexpr (std::is_same_v<T, bool>) detail::check_bool_bytes(p, n, strata::detail::cat("npy: '", name, "'"));
  if (n > 0) std::memcpy(static_cast<void*>(out.data()), p, n);
  return out;
}

/// The array converted to U from whatever the file holds.
template <Element U>
Tensor<U> npy_from_bytes_as(std::span<const std::byte> file, const std::string& name = "<memory>") {
  NpyHeader h = parse_npy_header(file, name);
  Tensor<U> out{Shape(h.shape)};
  detail::convert_elements(h.dtype, file.data() + h.data_offset, static_cast<std::size_t>(out.numel()), out.data(),
                           strata::detail::cat("npy: '", name, "'"));
  return out;
}

template <Element T>
Tensor<T> load_npy(const std::string& path) {
  MappedFile m(path);
  return npy_from_bytes<T>(m.bytes(), path);
}
template <Element U>
Tensor<U> load_npy_as(const std::string& path) {
  MappedFile m(path);
  return npy_from_bytes_as<U>(m.bytes(), path);
}

/// Format 1.0, numpy's exact layout.
template <Element T>
std::string npy_to_bytes(const Tensor<T>& t) {
  static_assert(!std::is_same_v<T, bfloat16>, "npy: numpy has no bfloat16; convert with .to<float>() first");
  Tensor<T> c = t.detach().contiguous();
  std::string dict = "{'descr': '";
  dict += detail::npy_descr(file_dtype_of<T>());
  dict += "', 'fortran_order': False, 'shape': (";
  for (int i = 0; i < c.ndim(); ++i) {
    if (i) dict += ", ";
    dict += std::to_string(c.shape()[i]);
  }
  dict += c.ndim() == 1 ? ",), }" : "), }";
  // numpy leaves room for the first axis to grow to 21 digits in place.
  if (c.ndim() > 0) dict.append(21 - std::to_string(c.shape()[0]).size(), ' ');
  const std::size_t hlen = dict.size() + 1;  // + '\n'
  const std::size_t pad = 64 - (10 + hlen) % 64;
  dict.append(pad, ' ');
  dict += '\n';
  check<ShapeError>(dict.size() <= 0xffff, "save_npy: the header of shape ", c.shape(), " is too long for format 1.0");
  std::string out = "\x93NUMPY";
  out += '\x01';
  out += '\x00';
  out += static_cast<char>(dict.size() & 0xff);
  out += static_cast<char>((dict.size() >> 8) & 0xff);
  out += dict;
  out.append(reinterpret_cast<const char*>(c.data()), static_cast<std::size_t>(c.numel()) * sizeof(T));
  return out;
}

template <Element T>
void save_npy(const std::string& path, const Tensor<T>& t) {
  write_file(path, npy_to_bytes(t));
}

}  // namespace strata::io
