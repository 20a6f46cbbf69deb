#pragma once
// Malformed and valid .npy files, shared by the unit test (each malformed file
// must be an IoError whose message contains `expect`) and the fuzz seed corpus
// generator (make_corpus.cpp).
#include <strata/io.hpp>
#include <strata/strata.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "safetensors_cases.hpp"  // Case

namespace strata_cases {

// Magic, version, header length (2 bytes for 1.0, 4 for 2.0) and the header text as given.
inline std::string npy_file(int major, const std::string& header, const std::string& data) {
  std::string s = "\x93NUMPY";
  s += static_cast<char>(major);
  s += '\0';
  std::size_t n = header.size();
  s += static_cast<char>(n & 0xff);
  s += static_cast<char>((n >> 8) & 0xff);
  if (major == 2) {
    s += static_cast<char>((n >> 16) & 0xff);
    s += static_cast<char>((n >> 24) & 0xff);
  }
  return s + header + data;
}
inline std::string npy_dict(const std::string& descr, const std::string& order, const std::string& shape) {
  return "{'descr': '" + descr + "', 'fortran_order': " + order + ", 'shape': " + shape + ", }\n";
}

inline std::vector<Case> npy_malformed() {
  const std::string d8(8, '\0');
  const std::string good = npy_file(1, npy_dict("<f4", "False", "(2,)"), d8);
  return {
      {"empty", "", "too short"},
      {"short", "\x93NUMPY\x01", "too short"},
      {"bad_magic", std::string("\x93NUMPZ\x01\x00\x00\x00", 10), "magic string"},
      {"version_3", npy_file(3, npy_dict("<f4", "False", "(2,)"), d8), "version 3.0 is not supported"},
      {"version_1_1", "\x93NUMPY\x01\x01" + std::string(4, '\0'), "version 1.1 is not supported"},
      {"v2_too_short", std::string("\x93NUMPY\x02\x00\x00\x00", 10), "too short for a version 2.0"},
      {"header_len_past_end", std::string("\x93NUMPY\x01\x00\xff\x00{}", 12), "runs past the end"},
      {"v2_header_len_huge", std::string("\x93NUMPY\x02\x00\xff\xff\xff\x7f{}", 14), "larger than the"},
      {"not_a_dict", npy_file(1, "['descr']\n", ""), "expected '{'"},
      {"missing_key", npy_file(1, "{'descr': '<f4', 'fortran_order': False}\n", d8), "lacks 'shape'"},
      {"extra_key", npy_file(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}\n", d8),
       "unexpected key 'x'"},
      {"duplicate_key", npy_file(1, "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2,)}\n", d8),
       "'descr' twice"},
      {"fortran_order", npy_file(1, npy_dict("<f4", "True", "(2,)"), d8), "Fortran-order"},
      {"fortran_order_bad", npy_file(1, npy_dict("<f4", "0", "(2,)"), d8), "must be True or False"},
      {"big_endian", npy_file(1, npy_dict(">f4", "False", "(2,)"), d8), "big-endian"},
      {"unsupported_descr", npy_file(1, npy_dict("<c8", "False", "(1,)"), d8), "unsupported dtype descriptor '<c8'"},
      {"descr_not_string", npy_file(1, "{'descr': 4, 'fortran_order': False, 'shape': (2,)}\n", d8), "in quotes"},
      {"unterminated_string", npy_file(1, "{'descr: 4}\n", d8), "unterminated string"},
      {"escape_in_string", npy_file(1, "{'de\\scr': '<f4'}\n", d8), "escape sequence"},
      {"long_string", npy_file(1, "{'" + std::string(100, 'a') + "': 1}\n", d8), "absurdly long string"},
      {"shape_negative", npy_file(1, npy_dict("<f4", "False", "(-2,)"), d8), "negative dimension"},
      {"shape_not_tuple", npy_file(1, npy_dict("<f4", "False", "[2]"), d8), "expected '('"},
      {"shape_int_in_parens", npy_file(1, npy_dict("<f4", "False", "(2)"), d8), "(n,) is"},
      {"shape_float", npy_file(1, npy_dict("<f4", "False", "(2.0,)"), d8), "tuple of non-negative integers"},
      {"shape_word", npy_file(1, npy_dict("<f4", "False", "(two,)"), d8), "tuple of non-negative integers"},
      {"shape_too_many_dims", npy_file(1, npy_dict("<u1", "False", "(1, 1, 1, 1, 1, 1, 1, 1, 1)"), "x"),
       "more than 8 dimensions"},
      {"shape_many_digits", npy_file(1, npy_dict("<f4", "False", "(00000000000000000000000000002,)"), d8),
       "absurdly large"},
      {"shape_past_int64", npy_file(1, npy_dict("<f4", "False", "(9999999999999999999,)"), d8), "absurdly large"},
      {"shape_overflow", npy_file(1, npy_dict("<f8", "False", "(4294967296, 4294967296)"), d8), "too many elements"},
      {"shape_overflow_with_zero", npy_file(1, npy_dict("<f8", "False", "(0, 4611686018427387904, 4)"), ""),
       "too many elements"},
      {"garbage_after_dict", npy_file(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,)} x\n", d8),
       "extra characters after the dict"},
      {"missing_comma", npy_file(1, "{'descr': '<f4' 'fortran_order': False, 'shape': (2,)}\n", d8), "expected '}'"},
      {"truncated_data", good.substr(0, good.size() - 1), "truncated"},
      {"truncated_header", good.substr(0, 20), "runs past the end"},
      {"trailing_bytes", good + "xyz", "3 bytes after the array data"},
  };
}

// Valid files from strata's writer, plus a hand-made version 2.0 one.
inline std::vector<Case> npy_valid() {
  using namespace strata;
  return {
      {"valid_f32", io::npy_to_bytes(from_vector<float>({1.5f, -2.0f, 3.0f, 4.0f, 5.0f, 6.0f}, {2, 3})), ""},
      {"valid_f64", io::npy_to_bytes(from_vector<double>({1.0, 2.0}, {2})), ""},
      {"valid_i64", io::npy_to_bytes(from_vector<int64_t>({-1, 7, 9}, {3, 1})), ""},
      {"valid_i32", io::npy_to_bytes(from_vector<int32_t>({5}, {})), ""},
      {"valid_u8", io::npy_to_bytes(from_vector<uint8_t>({0, 255}, {2})), ""},
      {"valid_bool", io::npy_to_bytes(from_vector<bool>({true, false, true, true}, {2, 2})), ""},
      {"valid_empty", io::npy_to_bytes(zeros<float>({0, 5})), ""},
      {"valid_v2", npy_file(2, "{\"shape\": (1, 2), \"fortran_order\": False, \"descr\": \"<i4\"}\n",
                            std::string("\x01\0\0\0\x02\0\0\0", 8)),
       ""},
  };
}

}  // namespace strata_cases
