#pragma once
// Malformed and valid safetensors files, shared by the unit test (each
// malformed file must be an IoError whose message contains `expect`) and the
// fuzz seed corpus generator (make_corpus.cpp), so both stay in step.
#include <strata/io.hpp>
#include <strata/strata.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace strata_cases {

struct Case {
  std::string name;    // also the corpus file name
  std::string bytes;   // the whole file
  std::string expect;  // a phrase the IoError message must contain
};

inline std::string le64(uint64_t v) {
  std::string s(8, '\0');
  for (int i = 0; i < 8; ++i) s[static_cast<std::size_t>(i)] = static_cast<char>((v >> (8 * i)) & 0xffu);
  return s;
}
// A file with this header text and data buffer.
inline std::string st_file(const std::string& header, const std::string& data) {
  return le64(header.size()) + header + data;
}
inline std::string f32_entry(const std::string& name, const std::string& shape, const std::string& offsets) {
  return "\"" + name + "\":{\"dtype\":\"F32\",\"shape\":" + shape + ",\"data_offsets\":" + offsets + "}";
}

inline std::vector<Case> safetensors_malformed() {
  const std::string d8(8, '\x01'), d12(12, '\x02');
  const std::string good = st_file("{" + f32_entry("a", "[2]", "[0,8]") + "}", d8);
  return {
      {"empty", "", "shorter than the 8-byte header length"},
      {"short", std::string(5, '\0'), "shorter than the 8-byte header length"},
      {"header_len_huge", le64(uint64_t{1} << 40) + "{}", "larger than the 100000000-byte limit"},
      {"header_len_max", le64(~uint64_t{0}) + "{}", "larger than the 100000000-byte limit"},
      {"header_len_past_end", le64(1000) + "{}      ", "runs past the end of the file"},
      {"bad_json", st_file("{\"a\":", ""), "not valid JSON"},
      {"bad_json_trailing", st_file("{}x", ""), "not valid JSON"},
      {"bad_utf8", st_file("{\"\xff\":{}}", ""), "not valid JSON"},
      {"nul_padding", st_file(std::string("{}\0\0\0\0\0\0", 8), ""), "NUL byte"},
      {"nul_then_garbage", st_file(std::string("{}\0[[[[[", 8), ""), "NUL byte"},
      {"not_object", st_file("[1,2]", ""), "must be a JSON object"},
      {"metadata_not_object", st_file("{\"__metadata__\":3}", ""), "__metadata__ must be an object"},
      {"metadata_value_number", st_file("{\"__metadata__\":{\"k\":1}}", ""), "must be a string"},
      {"entry_not_object", st_file("{\"a\":[1]}", ""), "entry must be an object"},
      {"dtype_missing", st_file("{\"a\":{\"shape\":[],\"data_offsets\":[0,0]}}", ""), "\"dtype\" is missing"},
      {"dtype_number", st_file("{\"a\":{\"dtype\":4,\"shape\":[],\"data_offsets\":[0,0]}}", ""),
       "\"dtype\" is missing or not a string"},
      {"dtype_unknown", st_file("{\"a\":{\"dtype\":\"Q7\",\"shape\":[1],\"data_offsets\":[0,1]}}", "x"),
       "unknown or unsupported dtype 'Q7'"},
      {"dtype_unsupported", st_file("{\"a\":{\"dtype\":\"I8\",\"shape\":[1],\"data_offsets\":[0,1]}}", "x"),
       "unknown or unsupported dtype 'I8'"},
      {"shape_missing", st_file("{\"a\":{\"dtype\":\"F32\",\"data_offsets\":[0,0]}}", ""), "\"shape\" is missing"},
      {"shape_not_array", st_file("{" + f32_entry("a", "2", "[0,8]") + "}", d8), "\"shape\" is missing or not an array"},
      {"shape_negative", st_file("{" + f32_entry("a", "[-2]", "[0,8]") + "}", d8), "negative dimension -2"},
      {"shape_float", st_file("{" + f32_entry("a", "[1.5]", "[0,8]") + "}", d8), "non-negative integers"},
      {"shape_string", st_file("{" + f32_entry("a", "[\"2\"]", "[0,8]") + "}", d8), "non-negative integers"},
      {"shape_too_many_dims", st_file("{" + f32_entry("a", "[1,1,1,1,1,1,1,1,2]", "[0,8]") + "}", d8),
       "at most 8"},
      {"shape_dim_past_int64", st_file("{" + f32_entry("a", "[18446744073709551615]", "[0,8]") + "}", d8),
       "absurdly large"},
      {"shape_overflow", st_file("{" + f32_entry("a", "[4294967296,4294967296]", "[0,8]") + "}", d8),
       "too many elements"},
      {"shape_overflow_with_zero", st_file("{" + f32_entry("a", "[0,4611686018427387904,4]", "[0,0]") + "}", ""),
       "too many elements"},
      {"offsets_missing", st_file("{\"a\":{\"dtype\":\"F32\",\"shape\":[2]}}", d8), "\"data_offsets\" must be"},
      {"offsets_three", st_file("{" + f32_entry("a", "[2]", "[0,4,8]") + "}", d8), "\"data_offsets\" must be"},
      {"offsets_negative", st_file("{" + f32_entry("a", "[2]", "[-8,0]") + "}", d8), "\"data_offsets\" must be"},
      {"offsets_reversed", st_file("{" + f32_entry("a", "[1]", "[8,4]") + "}", d8), "out of order"},
      {"offsets_past_end", st_file("{" + f32_entry("a", "[4]", "[0,16]") + "}", d8), "run past the end"},
      {"offsets_huge", st_file("{" + f32_entry("a", "[2]", "[18446744073709551608,18446744073709551615]") + "}", d8),
       "run past the end"},
      {"byte_count_mismatch", st_file("{" + f32_entry("a", "[2]", "[0,4]") + "}", std::string(4, '\0')),
       "needs 8"},
      {"overlap", st_file("{" + f32_entry("a", "[2]", "[0,8]") + "," + f32_entry("b", "[2]", "[4,12]") + "}", d12),
       "overlaps"},
      {"overlap_same", st_file("{" + f32_entry("a", "[2]", "[0,8]") + "," + f32_entry("b", "[2]", "[0,8]") + "}", d8),
       "overlaps"},
      {"overlap_empty_inside",
       st_file("{" + f32_entry("a", "[2]", "[0,8]") + "," + f32_entry("b", "[0]", "[4,4]") + "}", d8), "overlaps"},
      {"hole", st_file("{" + f32_entry("a", "[1]", "[0,4]") + "," + f32_entry("b", "[1]", "[8,12]") + "}", d12),
       "has a hole"},
      {"hole_at_start", st_file("{" + f32_entry("a", "[1]", "[4,8]") + "}", d8), "has a hole"},
      {"trailing_bytes", st_file("{" + f32_entry("a", "[1]", "[0,4]") + "}", d8), "4 bytes after the last tensor"},
      {"truncated", good.substr(0, good.size() - 1), "truncated?"},
      {"truncated_header", good.substr(0, 12), "runs past the end of the file"},
      {"duplicate_name",
       st_file("{" + f32_entry("a", "[1]", "[0,4]") + "," + f32_entry("a", "[1]", "[4,8]") + "}", d8), "'a' twice"},
      {"duplicate_metadata", st_file("{\"__metadata__\":{},\"__metadata__\":{}}", ""), "'__metadata__' twice"},
      {"duplicate_metadata_key", st_file("{\"__metadata__\":{\"k\":\"1\",\"k\":\"2\"}}", ""), "key 'k' twice"},
      {"duplicate_field", st_file("{\"a\":{\"dtype\":\"F32\",\"dtype\":\"U8\",\"shape\":[],\"data_offsets\":[0,4]}}",
                                  std::string(4, '\0')),
       "\"dtype\" twice"},
      {"shape_nested_array", st_file("{" + f32_entry("a", "[[2]]", "[0,8]") + "}", d8), "got an array"},
      {"number_overflow", st_file("{" + f32_entry("a", "[1e400]", "[0,8]") + "}", d8), "not valid JSON"},
      {"deep_entry", st_file("{\"a\":" + std::string(5000, '[') + std::string(5000, ']') + "}", ""),
       "entry must be an object, got an array"},
      {"deep_unknown_field",
       st_file("{\"a\":{\"dtype\":\"U8\",\"shape\":[],\"data_offsets\":[0,1],\"x\":" + std::string(100, '[') +
                   std::string(100, ']') + "}}",
               "x"),
       "nests more than 64 levels"},
      {"deep_metadata", st_file("{\"__metadata__\":{\"k\":" + std::string(5000, '[') + std::string(5000, ']') + "}}", ""),
       "must be a string, got an array"},
  };
}

// Valid files made by strata's own writer: the seeds a fuzzer mutates.
inline std::vector<Case> safetensors_valid() {
  using namespace strata;
  using io::TensorEntry;
  std::vector<Case> out;
  out.push_back({"valid_empty", io::serialize_safetensors({}), ""});
  out.push_back({"valid_metadata_only", io::serialize_safetensors({}, {{"format", "pt"}, {"step", "12"}}), ""});
  std::vector<TensorEntry> all = {
      TensorEntry::from("f32", from_vector<float>({1.5f, -2.0f, 3.25f}, {3})),
      TensorEntry::from("f64", from_vector<double>({1.0, 2.0, 3.0, 4.0}, {2, 2})),
      TensorEntry::from("bf16", from_vector<bfloat16>({bfloat16(1.0f), bfloat16(-0.5f)}, {2})),
      TensorEntry::raw("f16", io::FileDtype::f16, {2}, {std::byte{0x00}, std::byte{0x3c}, std::byte{0x00}, std::byte{0xc0}}),
      TensorEntry::from("i64", from_vector<int64_t>({-1, 7}, {1, 2})),
      TensorEntry::from("i32", from_vector<int32_t>({5}, {})),
      TensorEntry::from("u8", from_vector<uint8_t>({0, 255, 7}, {3})),
      TensorEntry::from("bool", from_vector<bool>({true, false}, {2})),
      TensorEntry::from("empty", zeros<float>({0, 3})),
  };
  out.push_back({"valid_all_dtypes", io::serialize_safetensors(all, {{"note", "seed"}}), ""});
  // Unknown fields in an entry are ignored, as the reference does.
  out.push_back({"valid_unknown_field",
                 st_file("{\"a\":{\"extra\":{\"k\":[1,[2,{}]]},\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[0,1]}}",
                         "x"),
                 ""});
  out.push_back({"valid_one",
                 io::serialize_safetensors({TensorEntry::from("layer.0.weight", from_vector<float>({1, 2, 3, 4}, {2, 2}))}),
                 ""});
  return out;
}

}  // namespace strata_cases
