#pragma once
// Pieces the GeoLAM test files share.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <string>
#include <system_error>
#include <vector>

#include "geolam/gfm/gfm_config.hpp"
#include "strata/io.hpp"
#include "strata/strata.hpp"

namespace geolam::test {

// A geometric model narrow enough for finite differences and sub-second
// training: image×image frames cut into patch×patch patches, tokens of
// `width`, 2 heads, one block per stage.
inline GfmConfig narrow_gfm_config(int64_t image, int64_t patch, int64_t width) {
  GfmConfig c;
  c.image_size = image;
  c.patch_size = patch;
  c.width = width;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.level_blocks = 1;
  c.deep_blocks = 1;
  c.decoder_width = width;
  c.decoder_heads = 2;
  c.decoder_blocks = 1;
  return c;
}

// Parameters of one nn::TransformerBlock of width d and MLP hidden width h,
// counted from its description (two norms, qkv, projection, two MLP layers).
inline int64_t block_params(int64_t d, int64_t h) {
  return 2 * d + (3 * d * d + 3 * d) + (d * d + d) + 2 * d + (d * h + h) + (h * d + d);
}

// <tmp>/geolam-<suite>-<pid>-<name>: per process, so parallel ctest runs do not collide.
inline std::filesystem::path temp_path(const std::string& suite, const std::string& name) {
  return std::filesystem::temp_directory_path() / ("geolam-" + suite + "-" + std::to_string(::getpid()) + "-" + name);
}

// Same shape and the same bits (NaN payloads and the sign of zero included).
// Two undefined tensors are equal; an undefined and a defined one are not.
inline bool bitwise_equal(const strata::Tensor<float>& a, const strata::Tensor<float>& b) {
  if (a.defined() != b.defined()) return false;
  if (!a.defined()) return true;
  if (a.shape() != b.shape()) return false;
  const strata::Tensor<float> x = a.contiguous(), y = b.contiguous();
  return std::memcmp(x.data(), y.data(), static_cast<std::size_t>(x.numel()) * sizeof(float)) == 0;
}

// The largest |a - b| over elements, in double; infinity when the shapes
// differ, so a tolerance check on it fails.
inline double max_abs_diff(const strata::Tensor<float>& a, const strata::Tensor<float>& b) {
  if (a.shape() != b.shape()) return std::numeric_limits<double>::infinity();
  const strata::Tensor<float> x = a.contiguous(), y = b.contiguous();
  double m = 0;
  for (int64_t i = 0; i < x.numel(); ++i)
    m = std::max(m, std::abs(static_cast<double>(x.data()[i]) - static_cast<double>(y.data()[i])));
  return m;
}

// The message of the std::exception `f` throws, "" if it throws none.
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

// A whole file's bytes ("" if it cannot be read).
inline std::string read_bytes(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// Flips `trials` single bits of the file at `path`, one at a time (the file
// restored after each), half of them in a safetensors file's length prefix
// and header and half in its data (anywhere, for other files), and expects
// `load(path)` to throw every time with a message naming the file. Returns
// the number of flips refused.
template <class Load>
int expect_bit_flips_refused(const std::string& path, int trials, Load load, uint64_t seed = 1) {
  const std::string good = read_bytes(path);
  EXPECT_FALSE(good.empty()) << path;
  if (good.empty()) return 0;
  std::size_t header_end = good.size();
  if (good.size() > 8) {  // safetensors: u64 little-endian header length, then the header
    uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(good[static_cast<std::size_t>(i)]);
    if (n > 0 && n < good.size() - 8) header_end = static_cast<std::size_t>(8 + n);
  }
  strata::Generator gen(seed);
  const uint64_t base = gen.reserve(static_cast<uint64_t>(2 * trials));
  int refused = 0;
  for (int i = 0; i < trials; ++i) {
    const bool in_header = header_end == good.size() || i % 2 == 0;
    const std::size_t lo = in_header ? 0 : header_end, span = (in_header ? header_end : good.size()) - lo;
    const auto at = lo + std::min(span - 1, static_cast<std::size_t>(gen.uniform_at(base, 2 * i) * span));
    const int bit = std::min(7, static_cast<int>(gen.uniform_at(base, 2 * i + 1) * 8));
    std::string bad = good;
    bad[at] = static_cast<char>(bad[at] ^ (1 << bit));
    strata::io::write_file(path, bad);
    const std::string message = error_of([&] { load(path); });
    if (message.empty()) {
      ADD_FAILURE() << path << ": byte " << at << " bit " << bit << (in_header ? " (header)" : " (data)")
                    << " flipped, and the file loaded";
    } else {
      ++refused;
      EXPECT_NE(message.find(path), std::string::npos) << "the message does not name the file: " << message;
    }
  }
  strata::io::write_file(path, good);
  return refused;
}

// The float tensors of one section of a training checkpoint ("model.",
// "ema.shadow.", "optim."), by name without the prefix.
inline std::map<std::string, std::vector<float>> checkpoint_section(const std::string& checkpoint,
                                                                    const std::string& prefix) {
  std::map<std::string, std::vector<float>> out;
  for (const auto& [name, t] : strata::io::CheckpointFile(checkpoint).section<float>(prefix)) out[name] = t.to_vector();
  return out;
}

// A fresh folder <tmp>/geolam-<suite>-<pid>-<n>, removed with everything in it
// when the object goes.
class TempDir {
 public:
  explicit TempDir(const std::string& suite) : path_(temp_path(suite, std::to_string(counter()++))) {
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  std::string str() const { return path_.string(); }

 private:
  static int& counter() {
    static int n = 0;
    return n;
  }
  std::filesystem::path path_;
};

}  // namespace geolam::test
