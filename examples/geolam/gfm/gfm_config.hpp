#pragma once
// The architecture of the geometric foundation model (GFM) stand-in, its
// presets, and JSON. A config is what a weights file needs besides its
// tensors: the loader rebuilds the module from it and then checks every
// tensor's name and shape against that module.
//
// Layout (see geometric_model.hpp):
//   image [B,3,S,S] -> patch_embed (P×P patches, N = (S/P)² tokens of width C)
//     -> levels.0 (level_blocks blocks) = F0 -> levels.1 (level_blocks blocks) = F1
//     -> deep (deep_blocks blocks, final norm) = Fdeep -> heads.depth, heads.normal
//   decoder(F0, F1, Fdeep): per-level norm + projection to decoder_width, summed,
//     decoder_blocks blocks, linear to P·P·3 pixels per token, unpatchify, sigmoid.
#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "../world/config_json.hpp"
#include "../world/frame_size.hpp"

namespace geolam {

struct GfmConfig {
  int64_t image_size = kFrameSize;     // S: square RGB input, S×S pixels
  int64_t patch_size = kFrameSize / 8;  // P: must divide image_size; an 8×8 token grid at the default size
  int64_t width = 64;       // C: token width of the encoder (divisible by 4 and by num_heads)
  int64_t num_heads = 4;
  int64_t mlp_ratio = 4;     // MLP hidden width = mlp_ratio · width
  int64_t level_blocks = 1;  // blocks per shallow level (levels 0 and 1)
  int64_t deep_blocks = 2;   // blocks of the deep propagator
  int64_t decoder_width = 64;
  int64_t decoder_heads = 4;
  int64_t decoder_blocks = 1;

  int64_t grid() const { return image_size / patch_size; }     // tokens per side
  int64_t tokens() const { return grid() * grid(); }           // N
  int64_t patch_pixels() const { return patch_size * patch_size; }

  // Throws std::invalid_argument naming the first field that is out of range.
  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("GfmConfig: " + what);
    };
    need(patch_size > 0, "patch_size must be positive, got " + std::to_string(patch_size));
    need(image_size > 0 && image_size % patch_size == 0, "image_size (" + std::to_string(image_size) +
                                                             ") must be a positive multiple of patch_size (" +
                                                             std::to_string(patch_size) + ")");
    need(width > 0 && width % 4 == 0, "width must be a positive multiple of 4 (for the 2-D position table), got " +
                                          std::to_string(width));
    need(num_heads > 0 && width % num_heads == 0,
         "num_heads (" + std::to_string(num_heads) + ") must be positive and divide width (" + std::to_string(width) + ")");
    need(mlp_ratio > 0, "mlp_ratio must be positive, got " + std::to_string(mlp_ratio));
    need(level_blocks >= 1, "level_blocks must be at least 1, got " + std::to_string(level_blocks));
    need(deep_blocks >= 1, "deep_blocks must be at least 1, got " + std::to_string(deep_blocks));
    need(decoder_heads > 0 && decoder_width > 0 && decoder_width % decoder_heads == 0,
         "decoder_heads (" + std::to_string(decoder_heads) + ") must be positive and divide decoder_width (" +
             std::to_string(decoder_width) + ")");
    need(decoder_blocks >= 0, "decoder_blocks must be non-negative, got " + std::to_string(decoder_blocks));
  }
  bool operator==(const GfmConfig&) const = default;

  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& c, Visit&& v) {
    v("image_size", c.image_size);
    v("patch_size", c.patch_size);
    v("width", c.width);
    v("num_heads", c.num_heads);
    v("mlp_ratio", c.mlp_ratio);
    v("level_blocks", c.level_blocks);
    v("deep_blocks", c.deep_blocks);
    v("decoder_width", c.decoder_width);
    v("decoder_heads", c.decoder_heads);
    v("decoder_blocks", c.decoder_blocks);
  }
};

// `tiny`: CI and the README demo (a minute of pretraining on two cores).
// `small`: the default of the LAM runs that are meant to be looked at.
inline GfmConfig gfm_preset(const std::string& name) {
  GfmConfig c;
  if (name == "tiny") return c;
  if (name == "small") {
    c.width = 128;
    c.level_blocks = 2;
    c.deep_blocks = 4;
    c.decoder_width = 128;
    c.decoder_blocks = 2;
    return c;
  }
  throw std::invalid_argument("gfm_preset: unknown preset '" + name + "'; expected tiny or small");
}

inline void to_json(nlohmann::json& j, const GfmConfig& c) { j = config_json::write_fields(c); }
// Overlays the keys present in j on c (a partial JSON edits a preset); an
// unknown key, a value of the wrong type or a result failing validate() is an error.
inline void from_json(const nlohmann::json& j, GfmConfig& c) {
  config_json::read_fields(j, c, "GfmConfig");
  c.validate();
}

}  // namespace geolam
