#pragma once
/// @file
/// The safetensors JSON header, read as a stream of SAX events straight into
/// tensor entries and metadata, checking the schema as it goes.
///
/// Why SAX rather than nlohmann's DOM: a DOM of a hostile 100 MB header (say
/// "[[[[..." or a 50-million-element shape) costs gigabytes before any check
/// can run. Here nothing is kept but the names, the metadata strings and at
/// most 8 dimensions per tensor, nesting is bounded (serde_json, which the
/// reference uses, stops at 128 levels), and a wrong value stops the parse at
/// once with a sentence saying what is wrong.
///
/// What opening a file may allocate is bounded: the names and metadata strings
/// (no more than the header's own bytes, itself at most 100 MB), plus about
/// 256 bytes per tensor entry and 128 per metadata entry, with at most
/// kSafetensorsMaxTensors tensors and kSafetensorsMaxMetadata metadata entries:
/// at most about 75 MB beyond the header. A header past either count is
/// refused with an error that says which limit it crossed.
#include <cstdint>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "../core/error.hpp"
#include "../core/shape.hpp"
#include "file_dtype.hpp"

namespace strata::io {

using Metadata = std::map<std::string, std::string>;

/// Most tensors one file may declare (2^18; the largest single-file
/// checkpoints we know of hold a few tens of thousands).
inline constexpr std::size_t kSafetensorsMaxTensors = std::size_t{1} << 18;
/// Most `__metadata__` entries one file may hold.
inline constexpr std::size_t kSafetensorsMaxMetadata = std::size_t{1} << 16;

struct SafetensorsInfo {
  FileDtype dtype = FileDtype::f32;
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // relative to the data buffer
};

/// A string read from a file, quoted for an error message: hostile values can
/// be long or hold control bytes, so at most 80 characters, control bytes as '?'.
inline std::string quote_untrusted(std::string_view s) {
  std::string out = "'";
  for (std::size_t i = 0; i < s.size() && i < 80; ++i) {
    unsigned char c = static_cast<unsigned char>(s[i]);
    out += (c < 0x20 || c == 0x7f) ? '?' : static_cast<char>(c);
  }
  if (s.size() > 80) out += "...";
  return out + "'";
}

namespace detail {

class SafetensorsHeaderSax {
 public:
  using json = nlohmann::json;
  static constexpr int kMaxSkipDepth = 64;  // nesting inside ignored (unknown) fields

  SafetensorsHeaderSax(uint64_t buffer_bytes, std::map<std::string, SafetensorsInfo>& tensors, Metadata& metadata)
      : buffer_(buffer_bytes), tensors_(tensors), metadata_(metadata) {}

  // The reason the parse stopped (empty when it succeeded).
  const std::string& error() const { return error_; }

  // ---- nlohmann SAX interface
  bool null() { return scalar("null"); }
  bool boolean(bool) { return scalar("a boolean"); }
  bool number_integer(json::number_integer_t v) {  // only negative integers arrive here
    if (state_ == State::shape_item)
      return fail(where(), ": shape has a negative dimension ", static_cast<int64_t>(v));
    return scalar("a negative integer");
  }
  bool number_unsigned(json::number_unsigned_t v) {
    if (state_ == State::shape_item) {
      if (info_.shape.size() >= static_cast<std::size_t>(kMaxDims))
        return fail(where(), ": shape has more than ", kMaxDims, " dimensions; strata supports at most ", kMaxDims);
      if (v > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
        return fail(where(), ": shape dimension ", static_cast<uint64_t>(v), " is absurdly large");
      info_.shape.push_back(static_cast<int64_t>(v));
      return true;
    }
    if (state_ == State::offset_item) {
      if (n_offsets_ >= 2) return fail(where(), ": \"data_offsets\" must be an array of two non-negative integers");
      (n_offsets_++ == 0 ? info_.begin : info_.end) = v;
      return true;
    }
    return scalar("a number");
  }
  bool number_float(json::number_float_t, const std::string&) { return scalar("a fractional number"); }
  bool binary(json::binary_t&) { return scalar("binary"); }
  bool string(std::string& s) {
    switch (state_) {
      case State::meta_value:
        metadata_.emplace(std::move(key_), std::move(s));
        state_ = State::meta_key;
        return true;
      case State::field_value:
        if (field_ == Field::dtype) {
          auto d = file_dtype_from_name(s);
          if (!d)
            return fail(where(), ": unknown or unsupported dtype ", quote_untrusted(s),
                        " (strata reads F32, F64, BF16, F16, I64, I32, U8, BOOL)");
          info_.dtype = *d;
          have_dtype_ = true;
          state_ = State::entry_key;
          return true;
        }
        return scalar("a string");
      default:
        return scalar("a string");
    }
  }
  bool key(std::string& k) {
    switch (state_) {
      case State::top_key:
        if (k == "__metadata__") {
          if (have_metadata_) return fail("the header names '__metadata__' twice");
          have_metadata_ = true;
          state_ = State::meta_open;
          return true;
        }
        if (tensors_.count(k) != 0) return fail("the header names ", quote_untrusted(k), " twice");
        if (tensors_.size() >= kSafetensorsMaxTensors)
          return fail("the header declares more than ", kSafetensorsMaxTensors,
                      " tensors, the limit that bounds what opening a file allocates");
        name_ = std::move(k);
        state_ = State::entry_open;
        return true;
      case State::meta_key:
        if (metadata_.count(k) != 0) return fail("__metadata__ has the key ", quote_untrusted(k), " twice");
        if (metadata_.size() >= kSafetensorsMaxMetadata)
          return fail("__metadata__ has more than ", kSafetensorsMaxMetadata,
                      " entries, the limit that bounds what opening a file allocates");
        key_ = std::move(k);
        state_ = State::meta_value;
        return true;
      case State::entry_key: {
        field_ = k == "dtype" ? Field::dtype : k == "shape" ? Field::shape : k == "data_offsets" ? Field::offsets
                                                                                                   : Field::other;
        bool* seen = field_ == Field::dtype ? &seen_dtype_ : field_ == Field::shape ? &seen_shape_
                     : field_ == Field::offsets ? &seen_offsets_ : nullptr;
        if (seen != nullptr) {
          if (*seen) return fail(where(), ": the entry has \"", k, "\" twice");
          *seen = true;
        }
        state_ = State::field_value;
        return true;
      }
      default:
        return true;  // inside a skipped value
    }
  }
  bool start_object(std::size_t) {
    switch (state_) {
      case State::root: state_ = State::top_key; return true;
      case State::meta_open: state_ = State::meta_key; return true;
      case State::entry_open:
        info_ = SafetensorsInfo{};
        have_dtype_ = seen_dtype_ = seen_shape_ = seen_offsets_ = false;
        n_offsets_ = -1;
        state_ = State::entry_key;
        return true;
      default: return open("an object");
    }
  }
  bool end_object() {
    switch (state_) {
      case State::top_key: state_ = State::done; return true;
      case State::meta_key: state_ = State::top_key; return true;
      case State::entry_key: return finish_entry();
      default: return close();
    }
  }
  bool start_array(std::size_t) {
    if (state_ == State::field_value && field_ == Field::shape) {
      state_ = State::shape_item;
      return true;
    }
    if (state_ == State::field_value && field_ == Field::offsets) {
      n_offsets_ = 0;
      state_ = State::offset_item;
      return true;
    }
    return open("an array");
  }
  bool end_array() {
    if (state_ == State::shape_item) {
      state_ = State::entry_key;
      return true;
    }
    if (state_ == State::offset_item) {
      if (n_offsets_ != 2) return fail(where(), ": \"data_offsets\" must be an array of two non-negative integers");
      state_ = State::entry_key;
      return true;
    }
    return close();
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& e) {
    return fail("the header is not valid JSON: ", e.what());
  }

 private:
  enum class State {
    root, top_key, meta_open, meta_key, meta_value, entry_open, entry_key, field_value,
    shape_item, offset_item, skip, done
  };
  enum class Field { dtype, shape, offsets, other };

  template <class... A>
  bool fail(A&&... a) {
    if (error_.empty()) error_ = strata::detail::cat(std::forward<A>(a)...);
    return false;  // stops the parse
  }
  std::string where() const { return "tensor " + quote_untrusted(name_); }

  // A scalar value (or the opening of a container, `what`) where the state expects something.
  bool scalar(const char* what) {
    switch (state_) {
      case State::root: return fail("the header must be a JSON object, got ", what);
      case State::meta_open: return fail("__metadata__ must be an object of strings, got ", what);
      case State::meta_value: return fail("__metadata__ value of ", quote_untrusted(key_), " must be a string, got ", what);
      case State::entry_open: return fail(where(), ": entry must be an object, got ", what);
      case State::field_value:
        switch (field_) {
          case Field::dtype: return fail(where(), ": \"dtype\" is missing or not a string");
          case Field::shape: return fail(where(), ": \"shape\" is missing or not an array");
          case Field::offsets:
            return fail(where(), ": \"data_offsets\" must be an array of two non-negative integers");
          case Field::other: state_ = State::entry_key; return true;  // unknown keys are ignored, as the reference does
        }
        return true;
      case State::shape_item: return fail(where(), ": shape entries must be non-negative integers, got ", what);
      case State::offset_item:
        return fail(where(), ": \"data_offsets\" must be an array of two non-negative integers");
      default: return true;  // inside a skipped value
    }
  }
  bool open(const char* what) {
    if (state_ == State::field_value && field_ == Field::other) {
      state_ = State::skip;
      skip_depth_ = 1;
      return true;
    }
    if (state_ == State::skip) {
      if (++skip_depth_ > kMaxSkipDepth) return fail(where(), ": an unknown field nests more than ", kMaxSkipDepth,
                                                      " levels deep");
      return true;
    }
    return scalar(what);
  }
  bool close() {
    if (state_ == State::skip && --skip_depth_ == 0) state_ = State::entry_key;
    return true;
  }

  bool finish_entry() {
    if (!have_dtype_) return fail(where(), ": \"dtype\" is missing or not a string");
    if (!seen_shape_) return fail(where(), ": \"shape\" is missing or not an array");
    if (n_offsets_ != 2) return fail(where(), ": \"data_offsets\" must be an array of two non-negative integers");
    uint64_t numel = 0;
    if (!dims_fit(info_.shape, file_dtype_size(info_.dtype), &numel))
      return fail(where(), ": shape ", Shape(info_.shape), " has too many elements (the byte count overflows)");
    const uint64_t b = info_.begin, e = info_.end;
    if (b > e) return fail(where(), ": data_offsets [", b, ",", e, "] are out of order (begin after end)");
    if (e > buffer_)
      return fail(where(), ": data_offsets [", b, ",", e, "] run past the end of the ", buffer_,
                  "-byte data buffer; truncated?");
    const uint64_t want = numel * file_dtype_size(info_.dtype);
    if (e - b != want)
      return fail(where(), ": data_offsets [", b, ",", e, "] span ", e - b, " bytes, but ",
                  file_dtype_name(info_.dtype), " ", Shape(info_.shape), " needs ", want);
    tensors_.emplace(std::move(name_), std::move(info_));
    state_ = State::top_key;
    return true;
  }

  uint64_t buffer_;
  std::map<std::string, SafetensorsInfo>& tensors_;
  Metadata& metadata_;
  std::string error_;
  State state_ = State::root;
  bool have_metadata_ = false;
  std::string key_;   // metadata key awaiting its value
  std::string name_;  // tensor being read
  SafetensorsInfo info_;
  Field field_ = Field::other;
  bool have_dtype_ = false, seen_dtype_ = false, seen_shape_ = false, seen_offsets_ = false;
  int n_offsets_ = -1;  // -1: no data_offsets array seen
  int skip_depth_ = 0;
};

}  // namespace detail
}  // namespace strata::io
