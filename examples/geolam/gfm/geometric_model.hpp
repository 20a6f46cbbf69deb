#pragma once
// The geometric foundation model (GFM) stand-in: a small ViT whose shallow
// levels F0, F1 are GeoLAM's visual state, a deep propagator, depth and
// normal heads, and an RGB decoder that reads every level (GLD's
// multi-level reconstruction decoder, at toy scale). In GeoLAM the model is
// frozen; the latent-action model predicts F̂0, F̂1 and the pixel loss on
// decode_rgb(F̂0, F̂1, deep(F̂1)) reaches them through the frozen deep
// propagator and decoder (F0 and F1 also feed the decoder directly).
//
// Parameter names (what a converted checkpoint must provide):
//   patch_embed.proj.{weight [C,3,P,P], bias [C]}   (a Conv2d(3, C, P, stride P))
//   pos_embed [1, N, C]                             (learned, initialized to the 2-D sincos table)
//   levels.{0,1}.blocks.K.*                         (nn::TransformerBlock: norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2)
//   deep.blocks.K.*, deep.norm.{weight,bias}
//   heads.depth.{fc1,fc2}.*   heads.normal.{fc1,fc2}.*
//   decoder.inputs.{0,1,2}.{norm,proj}.*  (level 0, level 1, deep)
//   decoder.blocks.K.*, decoder.norm.*, decoder.head.*
//
// Images are float [B, 3, S, S] in [0, 1] (to_images() converts u8 frames).
// Once frozen, shallow(img) of a plain image builds no graph: the paper's
// sg(E_gfm^{0:1}(I)) costs nothing extra, while features that require grad
// (the predicted F̂ℓ) still carry gradient through deep() and decode_rgb().
#include <memory>
#include <stdexcept>
#include <string>
#include <strata/strata.hpp>

#include "gfm_config.hpp"
#include "patches.hpp"

namespace geolam {

// Pre-norm ViT blocks: LayerNorm, GELU MLP, biases everywhere.
inline strata::nn::TransformerConfig gfm_block_config(int64_t dim, int64_t heads, int64_t mlp_ratio) {
  strata::nn::TransformerConfig tc;
  tc.dim = dim;
  tc.num_heads = heads;
  tc.mlp_hidden = mlp_ratio * dim;
  return tc;
}

template <class T>
struct ShallowFeatures {
  strata::Tensor<T> f0, f1;  // each [B, N, C]
};

// A stack of transformer blocks ("blocks.K"), with an optional final LayerNorm ("norm").
template <class T = float>
class GfmStage : public strata::nn::Module<T> {
 public:
  std::shared_ptr<strata::nn::ModuleList<strata::nn::TransformerBlock<T>, T>> blocks;
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;  // null without a final norm

  GfmStage(const strata::nn::TransformerConfig& tc, int64_t depth, bool final_norm, strata::Generator& gen) {
    blocks = this->register_module("blocks", std::make_shared<strata::nn::ModuleList<strata::nn::TransformerBlock<T>, T>>());
    for (int64_t k = 0; k < depth; ++k) blocks->push_back(std::make_shared<strata::nn::TransformerBlock<T>>(tc, gen));
    if (final_norm) norm = this->register_module("norm", std::make_shared<strata::nn::LayerNorm<T>>(tc.dim));
  }
  // x: [B, N, C] -> [B, N, C]
  strata::Tensor<T> forward(strata::Tensor<T> x) const {
    for (const auto& b : *blocks) x = b->forward(x);
    return norm ? norm->forward(x) : x;
  }
};

// One input of the multi-level decoder: LayerNorm then Linear to the decoder width.
template <class T = float>
class GfmLevelProjection : public strata::nn::Module<T> {
 public:
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;
  std::shared_ptr<strata::nn::Linear<T>> proj;

  GfmLevelProjection(int64_t in, int64_t out, strata::Generator& gen) {
    norm = this->register_module("norm", std::make_shared<strata::nn::LayerNorm<T>>(in));
    proj = this->register_module("proj", std::make_shared<strata::nn::Linear<T>>(in, out, gen));
  }
  // x: [B, N, in] -> [B, N, out]
  strata::Tensor<T> forward(const strata::Tensor<T>& x) const { return proj->forward(norm->forward(x)); }
};

// GLD's multi-level reconstruction decoder at toy scale: every level is
// normalized and projected to the decoder width, the projections are summed,
// a few blocks mix them, and a Linear gives each token its P×P×3 pixels.
template <class T = float>
class GfmDecoder : public strata::nn::Module<T> {
 public:
  static constexpr int kInputs = 3;  // F0, F1, Fdeep
  std::shared_ptr<strata::nn::ModuleList<GfmLevelProjection<T>, T>> inputs;
  std::shared_ptr<strata::nn::ModuleList<strata::nn::TransformerBlock<T>, T>> blocks;
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;
  std::shared_ptr<strata::nn::Linear<T>> head;

  GfmDecoder(const GfmConfig& cfg, strata::Generator& gen) {
    namespace nn = strata::nn;
    const int64_t d = cfg.decoder_width;
    inputs = this->register_module("inputs", std::make_shared<nn::ModuleList<GfmLevelProjection<T>, T>>());
    for (int l = 0; l < kInputs; ++l) inputs->push_back(std::make_shared<GfmLevelProjection<T>>(cfg.width, d, gen));
    nn::TransformerConfig tc = gfm_block_config(d, cfg.decoder_heads, cfg.mlp_ratio);
    blocks = this->register_module("blocks", std::make_shared<nn::ModuleList<nn::TransformerBlock<T>, T>>());
    for (int64_t k = 0; k < cfg.decoder_blocks; ++k) blocks->push_back(std::make_shared<nn::TransformerBlock<T>>(tc, gen));
    norm = this->register_module("norm", std::make_shared<nn::LayerNorm<T>>(d));
    head = this->register_module("head", std::make_shared<nn::Linear<T>>(d, 3 * cfg.patch_pixels(), gen));
  }
  // f0, f1, fdeep: [B, N, C] -> pixel tokens [B, N, 3·P·P] (logits)
  strata::Tensor<T> forward(const strata::Tensor<T>& f0, const strata::Tensor<T>& f1, const strata::Tensor<T>& fdeep) const {
    strata::Tensor<T> h = strata::add(strata::add((*inputs)[0]->forward(f0), (*inputs)[1]->forward(f1)),
                                      (*inputs)[2]->forward(fdeep));
    for (const auto& b : *blocks) h = b->forward(h);
    return head->forward(norm->forward(h));
  }
};

template <class T = float>
class GeometricModel : public strata::nn::Module<T> {
 public:
  using Tensor = strata::Tensor<T>;

  GeometricModel(const GfmConfig& config, strata::Generator& gen) : cfg_(config) {
    namespace nn = strata::nn;
    cfg_.validate();
    const int64_t c = cfg_.width, p = cfg_.patch_size;
    auto pe = this->register_module("patch_embed", std::make_shared<nn::Module<T>>());
    auto proj = pe->register_module("proj", std::make_shared<nn::Module<T>>());
    // A Conv2d's default init: U(±1/sqrt(fan_in)), fan_in = 3·P·P.
    const double fan_in = static_cast<double>(3 * p * p);
    patch_weight_ = proj->register_parameter("weight", nn::init::lecun_uniform<T>({c, 3, p, p}, fan_in, gen));
    patch_bias_ = proj->register_parameter("bias", nn::init::lecun_uniform<T>({c}, fan_in, gen));
    pos_embed_ = this->register_parameter("pos_embed",
                                          nn::sincos_2d<T>(c, cfg_.grid(), cfg_.grid()).reshape({1, cfg_.tokens(), c}));

    nn::TransformerConfig enc = gfm_block_config(c, cfg_.num_heads, cfg_.mlp_ratio);
    auto levels = this->register_module("levels", std::make_shared<nn::ModuleList<GfmStage<T>, T>>());
    for (int l = 0; l < 2; ++l) levels_[l] = levels->push_back(std::make_shared<GfmStage<T>>(enc, cfg_.level_blocks, false, gen));
    deep_ = this->register_module("deep", std::make_shared<GfmStage<T>>(enc, cfg_.deep_blocks, true, gen));

    auto heads = this->register_module("heads", std::make_shared<nn::Module<T>>());
    depth_head_ = heads->register_module("depth", std::make_shared<nn::MLP<T>>(c, c, gen, nn::MLPActivation::gelu, p * p));
    normal_head_ = heads->register_module("normal", std::make_shared<nn::MLP<T>>(c, c, gen, nn::MLPActivation::gelu, 3 * p * p));

    decoder_ = this->register_module("decoder", std::make_shared<GfmDecoder<T>>(cfg_, gen));
  }

  const GfmConfig& config() const { return cfg_; }

  // img: [B, 3, S, S] in [0, 1] -> {F0, F1}, each [B, N, C]
  ShallowFeatures<T> shallow(const Tensor& img) const {
    if (img.ndim() != 4 || img.size(1) != 3 || img.size(2) != cfg_.image_size || img.size(3) != cfg_.image_size)
      throw std::invalid_argument("GeometricModel::shallow: expected images [B, 3, " + std::to_string(cfg_.image_size) +
                                  ", " + std::to_string(cfg_.image_size) + "], got " + img.shape().str());
    const int64_t c = cfg_.width;
    Tensor x = strata::linear(patchify(img, cfg_.patch_size), patch_weight_.reshape({c, -1}), patch_bias_);
    x = strata::add(x, pos_embed_);
    Tensor f0 = levels_[0]->forward(x);
    return {f0, levels_[1]->forward(f0)};
  }

  // f1: [B, N, C] -> Fdeep [B, N, C]
  Tensor deep(const Tensor& f1) const { return deep_->forward(check_tokens(f1, "deep", "f1")); }

  // f0, f1, fdeep: [B, N, C] -> image [B, 3, S, S] in (0, 1)
  Tensor decode_rgb(const Tensor& f0, const Tensor& f1, const Tensor& fdeep) const {
    check_tokens(f0, "decode_rgb", "f0");
    check_tokens(f1, "decode_rgb", "f1");
    check_tokens(fdeep, "decode_rgb", "fdeep");
    if (f1.size(0) != f0.size(0) || fdeep.size(0) != f0.size(0))  // a batch of 1 would broadcast silently
      throw std::invalid_argument("GeometricModel::decode_rgb: f0, f1 and fdeep have batch sizes " +
                                  std::to_string(f0.size(0)) + ", " + std::to_string(f1.size(0)) + " and " +
                                  std::to_string(fdeep.size(0)));
    Tensor pix = decoder_->forward(f0, f1, fdeep);
    return strata::sigmoid(unpatchify(pix, 3, cfg_.grid(), cfg_.grid(), cfg_.patch_size));
  }

  // fdeep: [B, N, C] -> depth [B, S, S] (camera z, metres, positive)
  Tensor depth(const Tensor& fdeep) const {
    Tensor d = depth_head_->forward(check_tokens(fdeep, "depth", "fdeep"));
    Tensor img = unpatchify(d, 1, cfg_.grid(), cfg_.grid(), cfg_.patch_size);
    return strata::softplus(img.reshape({img.size(0), cfg_.image_size, cfg_.image_size}));
  }

  // fdeep: [B, N, C] -> unit normals [B, 3, S, S] (camera frame)
  Tensor normals(const Tensor& fdeep) const {
    Tensor n = unpatchify(normal_head_->forward(check_tokens(fdeep, "normals", "fdeep")), 3, cfg_.grid(), cfg_.grid(),
                          cfg_.patch_size);
    Tensor len = strata::sqrt(strata::add(strata::sum(strata::mul(n, n), 1, true), strata::scalar<T>(T(1e-8))));
    return strata::div(n, len);
  }

  // img: [B, 3, S, S] -> [B, 3, S, S]; the autoencoding path the pretraining trains.
  Tensor reconstruct(const Tensor& img) const {
    ShallowFeatures<T> f = shallow(img);
    return decode_rgb(f.f0, f.f1, deep(f.f1));
  }

 private:
  const Tensor& check_tokens(const Tensor& x, const char* fn, const char* what) const {
    if (!x.defined() || x.ndim() != 3 || x.size(1) != cfg_.tokens() || x.size(2) != cfg_.width)
      throw std::invalid_argument(std::string("GeometricModel::") + fn + ": expected " + what + " as [B, " +
                                  std::to_string(cfg_.tokens()) + ", " + std::to_string(cfg_.width) + "], got " +
                                  (x.defined() ? x.shape().str() : std::string("an undefined tensor")));
    return x;
  }

  GfmConfig cfg_;
  Tensor patch_weight_, patch_bias_, pos_embed_;
  std::shared_ptr<GfmStage<T>> levels_[2];
  std::shared_ptr<GfmStage<T>> deep_;
  std::shared_ptr<strata::nn::MLP<T>> depth_head_, normal_head_;
  std::shared_ptr<GfmDecoder<T>> decoder_;
};

}  // namespace geolam
