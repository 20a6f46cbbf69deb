#pragma once
// The world-action model's framewise visual encoder E_v: a small RGB
// autoencoder, the stand-in for the paper's Wan2.2 video VAE (paper, "Transition
// Targets and Visual Context"). It is deliberately not the geometric model, so the
// Fast-WAM-style baseline that reads only E_v tokens inherits no geometry.
// Each frame is encoded alone into a small token grid:
//   image [B, 3, S, S] -> P×P patches -> Linear + 2-D sincos position -> blocks
//     -> LayerNorm -> Linear -> tokens [B, (S/P)², C]   (default 4×4 tokens × 32)
// and the decoder mirrors it back to pixels (sigmoid). The world-action model
// only ever reads the encoder; the decoder exists to pretrain it and to show
// predicted futures.
//
// Parameter names: {encoder,decoder}.{embed,stage.blocks.K,stage.norm,out}.*
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <strata/strata.hpp>

#include "geolam/gfm/geometric_model.hpp"
#include "geolam/gfm/patches.hpp"
#include "geolam/world/config_json.hpp"
#include "geolam/world/frame_size.hpp"

namespace geolam {

struct FrameAutoencoderConfig {
  int64_t image_size = kFrameSize;      // S
  int64_t patch_size = kFrameSize / 4;  // P: (S/P)² tokens per frame; a 4×4 grid at the default size
  int64_t width = 64;       // transformer width inside encoder and decoder
  int64_t num_heads = 4;
  int64_t mlp_ratio = 4;
  int64_t blocks = 1;    // blocks in each of encoder and decoder
  int64_t channels = 32;  // C: channels of a token, what the world-action model reads

  int64_t grid() const { return image_size / patch_size; }
  int64_t tokens() const { return grid() * grid(); }

  void validate() const {
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("FrameAutoencoderConfig: " + what);
    };
    need(patch_size > 0 && image_size > 0 && image_size % patch_size == 0,
         "image_size (" + std::to_string(image_size) + ") must be a positive multiple of patch_size (" +
             std::to_string(patch_size) + ")");
    need(width > 0 && width % 4 == 0, "width must be a positive multiple of 4, got " + std::to_string(width));
    need(num_heads > 0 && width % num_heads == 0, "num_heads must divide width");
    need(mlp_ratio > 0, "mlp_ratio must be positive");
    need(blocks >= 0, "blocks must be non-negative");
    need(channels > 0, "channels must be positive, got " + std::to_string(channels));
  }
  bool operator==(const FrameAutoencoderConfig&) const = default;

  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& c, Visit&& v) {
    v("image_size", c.image_size);
    v("patch_size", c.patch_size);
    v("width", c.width);
    v("num_heads", c.num_heads);
    v("mlp_ratio", c.mlp_ratio);
    v("blocks", c.blocks);
    v("channels", c.channels);
  }
};

inline void to_json(nlohmann::json& j, const FrameAutoencoderConfig& c) { j = config_json::write_fields(c); }
// Overlays the keys present in j on c (a partial JSON edits a preset); an
// unknown key, a value of the wrong type or a result failing validate() is an error.
inline void from_json(const nlohmann::json& j, FrameAutoencoderConfig& c) {
  config_json::read_fields(j, c, "FrameAutoencoderConfig");
  c.validate();
}

// One half of the autoencoder: tokens of width `in` -> Linear + position -> blocks -> LayerNorm -> Linear to `out`.
template <class T = float>
class FrameCoder : public strata::nn::Module<T> {
 public:
  FrameCoder(const FrameAutoencoderConfig& c, int64_t in, int64_t out, strata::Generator& gen) {
    namespace nn = strata::nn;
    embed_ = this->register_module("embed", std::make_shared<nn::Linear<T>>(in, c.width, gen));
    pos_ = nn::sincos_2d<T>(c.width, c.grid(), c.grid()).reshape({1, c.tokens(), c.width});  // fixed, not learned
    stage_ = this->register_module("stage", std::make_shared<GfmStage<T>>(
                                                gfm_block_config(c.width, c.num_heads, c.mlp_ratio), c.blocks, true, gen));
    out_ = this->register_module("out", std::make_shared<nn::Linear<T>>(c.width, out, gen));
  }
  // x: [B, N, in] -> [B, N, out]
  strata::Tensor<T> forward(const strata::Tensor<T>& x) const {
    return out_->forward(stage_->forward(strata::add(embed_->forward(x), pos_)));
  }

 private:
  std::shared_ptr<strata::nn::Linear<T>> embed_, out_;
  std::shared_ptr<GfmStage<T>> stage_;
  strata::Tensor<T> pos_;
};

template <class T = float>
class FrameAutoencoder : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;

  FrameAutoencoder(const FrameAutoencoderConfig& config, strata::Generator& gen) : cfg_(config) {
    cfg_.validate();
    const int64_t pix = 3 * cfg_.patch_size * cfg_.patch_size;
    encoder_ = this->register_module("encoder", std::make_shared<FrameCoder<T>>(cfg_, pix, cfg_.channels, gen));
    decoder_ = this->register_module("decoder", std::make_shared<FrameCoder<T>>(cfg_, cfg_.channels, pix, gen));
  }

  const FrameAutoencoderConfig& config() const { return cfg_; }

  // img: [B, 3, S, S] in [0, 1] -> tokens [B, N, C]; E_v of the paper
  Tensor encode(const Tensor& img) const {
    if (img.ndim() != 4 || img.size(1) != 3 || img.size(2) != cfg_.image_size || img.size(3) != cfg_.image_size)
      throw std::invalid_argument("FrameAutoencoder::encode: expected images [B, 3, " +
                                  std::to_string(cfg_.image_size) + ", " + std::to_string(cfg_.image_size) +
                                  "], got " + img.shape().str());
    return encoder_->forward(patchify(img, cfg_.patch_size));
  }

  // tokens: [B, N, C] -> image [B, 3, S, S] in (0, 1)
  Tensor decode(const Tensor& tokens) const {
    if (tokens.ndim() != 3 || tokens.size(1) != cfg_.tokens() || tokens.size(2) != cfg_.channels)
      throw std::invalid_argument("FrameAutoencoder::decode: expected tokens [B, " + std::to_string(cfg_.tokens()) +
                                  ", " + std::to_string(cfg_.channels) + "], got " + tokens.shape().str());
    return strata::sigmoid(unpatchify(decoder_->forward(tokens), 3, cfg_.grid(), cfg_.grid(), cfg_.patch_size));
  }

  // img -> MSE(decode(encode(img)), img): the pretraining loss
  Tensor reconstruction_loss(const Tensor& img) const { return strata::mse_loss(decode(encode(img)), img); }

 private:
  FrameAutoencoderConfig cfg_;
  std::shared_ptr<FrameCoder<T>> encoder_, decoder_;
};

}  // namespace geolam
