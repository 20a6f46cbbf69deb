#pragma once
// Token files: one safetensors file holding a GeometryTokens.
//
//   tokens            f32 [B, R, 7]  channels d3d_x d3d_y d3d_z d2d_u d2d_v dn dm; 0 where !valid
//   valid             u8  [B, R]     0 or 1
//   t, k, episode     i64 [B]        the clips, as in the teacher file
//   mean_reliability  f32 [B]        in [0, 1]
//   scale             f32 [B]        scene scale, metres (> 0)
//   median_motion     f32 [B, 2]     median image displacement (u, v)
//
// Metadata: format "geolam-tokens", version "1", config (TokenizerConfig as
// JSON), regions "RhxRw", grid "HxW" (the teacher's query grid), channels
// (comma-separated names), source (the teacher file, may be empty).
//
// validate() (run by save and load) rejects, with a sentence naming the
// tensor and the first bad element: a missing tensor, a wrong dtype or
// shape, R != Rh·Rw, NaN/Inf, a channel out of its bound ([-1, 1] for δ3d
// and δ2d, [0, 1] for δn and δm), valid not 0/1, an invalid region with a
// nonzero token, stats out of range, k <= 0, t < 0 or episode < 0.
#include <cmath>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <strata/io.hpp>

#include "geolam/teacher/teacher_file.hpp"
#include "geolam/tokenizer/tokenizer.hpp"

namespace geolam {

inline constexpr const char* kTokenFormat = "geolam-tokens";
inline constexpr int kTokenVersion = 1;

struct TokenFile {
  GeometryTokens tokens;
  std::string source;  // the teacher file they came from (may be empty)
};

namespace tokenizer_detail {

inline std::string channel_list() {
  std::string s;
  for (int64_t c = 0; c < kTokenChannels; ++c) {
    if (c) s += ',';
    s += kTokenChannelNames[c];
  }
  return s;
}

// "4x4" -> {4, 4}; throws unless both parts are positive integers.
inline std::pair<int64_t, int64_t> parse_grid(const std::string& where, const std::string& key, const std::string& s) {
  auto x = s.find('x');
  auto number = [&](const std::string& part, int64_t* v) {
    if (part.empty() || part.size() > 6) return false;
    *v = 0;
    for (char c : part) {
      if (c < '0' || c > '9') return false;
      *v = *v * 10 + (c - '0');
    }
    return *v > 0;
  };
  int64_t a = 0, b = 0;
  if (x == std::string::npos || !number(s.substr(0, x), &a) || !number(s.substr(x + 1), &b))
    teacher_detail::fail(where, "metadata '", key, "' is ", strata::io::quote_untrusted(s),
                         ", expected ROWSxCOLS (e.g. 4x4)");
  return {a, b};
}

inline std::string grid_string(int64_t a, int64_t b) {
  std::string s = std::to_string(a);
  s += 'x';
  s += std::to_string(b);
  return s;
}

}  // namespace tokenizer_detail

// Checks shapes and value ranges; throws std::runtime_error whose message starts with `where`.
inline void validate(const GeometryTokens& m, const std::string& where = "geometry tokens") {
  using namespace teacher_detail;
  validate(m.config);
  if (m.grid_h <= 0 || m.grid_w <= 0) fail(where, "the query grid is ", m.grid_h, "x", m.grid_w, "; both must be positive");
  if (!m.t.defined()) fail(where, "tensor 't' is missing");
  if (m.t.ndim() != 1) fail(where, "tensor 't' has shape ", shape_string(m.t.shape().vec()), ", expected [B]");
  const int64_t B = m.t.shape()[0], R = m.config.regions();
  const std::string why = strata::str("B = ", B, " clips from 't', R = ", m.config.regions_h, "x",
                                              m.config.regions_w, " = ", R, " regions from the config");
  const Named<int64_t> ints[] = {{"t", &m.t}, {"k", &m.k}, {"episode", &m.episode}};
  for (const auto& x : ints) {
    if (!x.t->defined()) fail(where, "tensor '", x.name, "' is missing");
    if (x.t->shape().vec() != std::vector<int64_t>{B})
      fail(where, "tensor '", x.name, "' has shape ", shape_string(x.t->shape().vec()), ", expected [", B, "] (", why, ")");
  }
  check_shape(where, "tokens", m.tokens, {B, R, kTokenChannels}, why);
  if (!m.valid.defined()) fail(where, "tensor 'valid' is missing");
  if (m.valid.shape().vec() != std::vector<int64_t>{B, R})
    fail(where, "tensor 'valid' has shape ", shape_string(m.valid.shape().vec()), ", expected [", B, ",", R, "] (", why, ")");
  check_shape(where, "mean_reliability", m.mean_reliability, {B}, why);
  check_shape(where, "scale", m.scale, {B}, why);
  check_shape(where, "median_motion", m.median_motion, {B, 2}, why);

  const strata::Tensor<float> tok = m.tokens.contiguous(), rel = m.mean_reliability.contiguous(),
                              scale = m.scale.contiguous(), med = m.median_motion.contiguous();
  const strata::Tensor<uint8_t> valid = m.valid.contiguous();
  for (const auto& [name, t] : {std::pair<const char*, const strata::Tensor<float>*>{"tokens", &tok},
                                {"mean_reliability", &rel},
                                {"scale", &scale},
                                {"median_motion", &med}})
    check_finite(where, name, *t);
  check_range(where, "mean_reliability", rel, 0.0, 1.0);
  // Image displacements between two points of [-kUvMargin, 1 + kUvMargin].
  check_range(where, "median_motion", med, -1.0 - 2 * kUvMargin, 1.0 + 2 * kUvMargin);
  for (int64_t b = 0; b < B; ++b)
    if (!(scale.data()[b] > 0)) fail(where, "clip ", b, " has scale ", scale.data()[b], "; the scene scale must be > 0");
  const float* tp = tok.data();
  const uint8_t* vp = valid.data();
  for (int64_t i = 0; i < B * R; ++i) {
    if (vp[i] > 1) fail(where, "tensor 'valid' has ", int(vp[i]), " at ", index_string({B, R}, i), "; expected 0 or 1");
    for (int64_t c = 0; c < kTokenChannels; ++c) {
      const float v = tp[i * kTokenChannels + c];
      const double lo = c < 5 ? -1.0 : 0.0;
      if (v < lo || v > 1.0)
        fail(where, "tensor 'tokens' has ", v, " at ", index_string({B, R, kTokenChannels}, i * kTokenChannels + c),
             " (channel ", kTokenChannelNames[c], "), outside [", lo, ", 1]");
      if (!vp[i] && v != 0.0f)
        fail(where, "tensor 'tokens' has ", v, " at ", index_string({B, R, kTokenChannels}, i * kTokenChannels + c),
             " in a region marked invalid; invalid regions hold the zero token");
    }
  }
  const strata::Tensor<int64_t> tc = m.t.contiguous(), kc = m.k.contiguous(), ec = m.episode.contiguous();
  auto tv = values(tc), kv = values(kc), ev = values(ec);
  for (int64_t b = 0; b < B; ++b) {
    if (kv[b] <= 0) fail(where, "clip ", b, " has stride k = ", kv[b], "; k must be positive");
    if (tv[b] < 0) fail(where, "clip ", b, " has source frame t = ", tv[b], "; t must be >= 0");
    if (ev[b] < 0) fail(where, "clip ", b, " has episode ", ev[b], "; episode must be >= 0");
  }
}

// The file's bytes (validates first: an invalid file is never written).
inline std::string serialize_tokens(const GeometryTokens& m, const std::string& source = "") {
  validate(m, "save_tokens");
  using strata::io::TensorEntry;
  std::vector<TensorEntry> entries{TensorEntry::from("tokens", m.tokens),
                                   TensorEntry::from("valid", m.valid),
                                   TensorEntry::from("t", m.t),
                                   TensorEntry::from("k", m.k),
                                   TensorEntry::from("episode", m.episode),
                                   TensorEntry::from("mean_reliability", m.mean_reliability),
                                   TensorEntry::from("scale", m.scale),
                                   TensorEntry::from("median_motion", m.median_motion)};
  strata::io::Metadata meta{{"format", kTokenFormat},
                            {"version", std::to_string(kTokenVersion)},
                            {"config", nlohmann::json(m.config).dump()},
                            {"regions", tokenizer_detail::grid_string(m.config.regions_h, m.config.regions_w)},
                            {"grid", tokenizer_detail::grid_string(m.grid_h, m.grid_w)},
                            {"channels", tokenizer_detail::channel_list()},
                            {"source", source}};
  return strata::io::serialize_safetensors(entries, meta);
}

inline void save_tokens(const std::string& path, const GeometryTokens& m, const std::string& source = "") {
  strata::io::write_file_atomic(path, serialize_tokens(m, source));
}

// Reads and validates a parsed file; `where` names it in messages.
inline TokenFile read_tokens(const strata::io::SafetensorsFile& f, const std::string& where) {
  using namespace teacher_detail;
  const auto& m = f.metadata();
  if (m.count("format") == 0) fail(where, "metadata has no 'format'; a token file says format = '", kTokenFormat, "'");
  if (m.at("format") != kTokenFormat)
    fail(where, "format is ", strata::io::quote_untrusted(m.at("format")), ", expected '", kTokenFormat, "'");
  if (meta(where, m, "version") != std::to_string(kTokenVersion))
    fail(where, "version ", strata::io::quote_untrusted(m.at("version")), " is not supported (this reader knows ",
         kTokenVersion, ")");
  TokenFile out;
  GeometryTokens& g = out.tokens;
  try {
    g.config = nlohmann::json::parse(meta(where, m, "config")).get<TokenizerConfig>();
  } catch (const std::exception& e) {
    fail(where, "metadata 'config' is not a valid tokenizer config: ", e.what());
  }
  auto [rh, rw] = tokenizer_detail::parse_grid(where, "regions", meta(where, m, "regions"));
  if (rh != g.config.regions_h || rw != g.config.regions_w)
    fail(where, "metadata 'regions' is ", rh, "x", rw, " but the config says ", g.config.regions_h, "x",
         g.config.regions_w);
  std::tie(g.grid_h, g.grid_w) = tokenizer_detail::parse_grid(where, "grid", meta(where, m, "grid"));
  if (meta(where, m, "channels") != tokenizer_detail::channel_list())
    fail(where, "metadata 'channels' is ", strata::io::quote_untrusted(m.at("channels")), ", expected '",
         tokenizer_detail::channel_list(), "'");
  if (auto it = m.find("source"); it != m.end()) out.source = it->second;
  g.tokens = read_tensor<float>(where, f, "tokens");
  g.valid = read_tensor<uint8_t>(where, f, "valid");
  g.t = read_tensor<int64_t>(where, f, "t");
  g.k = read_tensor<int64_t>(where, f, "k");
  g.episode = read_tensor<int64_t>(where, f, "episode");
  g.mean_reliability = read_tensor<float>(where, f, "mean_reliability");
  g.scale = read_tensor<float>(where, f, "scale");
  g.median_motion = read_tensor<float>(where, f, "median_motion");
  validate(g, where);
  return out;
}

// A token file from bytes in memory (tests, network buffers).
inline TokenFile parse_tokens(std::string bytes, const std::string& name = "<memory>") {
  const std::string where = strata::str("load_tokens: '", name, "'");
  try {
    auto f = strata::io::SafetensorsFile::from_bytes(std::move(bytes), name);
    return read_tokens(f, where);
  } catch (const strata::Error& e) {  // the container itself is broken
    teacher_detail::fail("load_tokens", e.what());
  }
}

inline TokenFile load_tokens(const std::string& path) {
  const std::string where = strata::str("load_tokens: '", path, "'");
  try {
    strata::io::SafetensorsFile f(path);
    return read_tokens(f, where);
  } catch (const strata::Error& e) {
    teacher_detail::fail("load_tokens", e.what());
  }
}

// A token folder's index (common/folder_index.hpp), written last by geolam_tokenizer.
inline constexpr const char* kTokensIndexFile = "tokens.json";
inline constexpr const char* kTokensIndexFormat = "geolam-tokens-index";

// Writes a token folder's index: `files` as geolam_tokenizer lists them
// ({"file", "source", "clips", ...} per token file), the config they were made with.
inline void write_token_index(const std::string& dir, const nlohmann::json& files, const TokenizerConfig& cfg) {
  write_folder_index(dir, kTokensIndexFile, kTokensIndexFormat, files,
                     {{"config", cfg}, {"channels", kTokenChannelNames}});
}

// The token files of a complete geolam_tokenizer folder, as its index lists them.
inline std::vector<std::string> token_folder_files(const std::string& dir) {
  return read_folder_index(dir, kTokensIndexFile, kTokensIndexFormat, "geolam_tokenizer").files;
}

}  // namespace geolam
