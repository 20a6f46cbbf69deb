#pragma once
// The exported latent-action encoder: everything that maps (I^t, I^{t+k})
// to the compact 4×32 code, and nothing else — the shallow GFM (patch
// embedding, positions, levels 0 and 1), E_s, the IDM with its action
// queries, and the bottleneck's compression. The FDM, the lift, h_geo and
// the GFM's deep propagator, heads and decoder stay behind: the world-action
// model and the probes need only the code.
//
// One safetensors file, F32 tensors
//   gfm.<name>   the GFM's shallow parameters (its own names, gfm/geometric_model.hpp)
//   lam.<name>   state_encoder.*, idm.*, bottleneck.norm.*, bottleneck.compress.*
// and metadata
//   format "geolam-lam-encoder", format_version "1",
//   gfm_config, lam_config   the architectures, as JSON
//   content_hash             FNV-1a 64 of the configs and every tensor (name, shape, bytes), hex
// plus whatever the caller adds (the training run's options). Loading is
// strict: the format, both configs, every tensor's presence, shape, dtype
// and finiteness, no extra tensor, and the content hash; each failure says
// which.
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <strata/io.hpp>
#include <utility>
#include <vector>

#include "../common/content_hash.hpp"
#include "../common/module_file.hpp"
#include "../gfm/gfm_io.hpp"
#include "latent_action_model.hpp"

namespace geolam {

inline constexpr const char* kLamEncoderFormat = "geolam-lam-encoder";
inline constexpr const char* kLamEncoderFormatVersion = "1";

namespace lam_export_detail {

inline bool starts_with(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

inline bool is_shallow_gfm(const std::string& name) {
  return starts_with(name, "patch_embed.") || name == "pos_embed" || starts_with(name, "levels.");
}
inline bool is_encoder_part(const std::string& name) {
  return starts_with(name, "state_encoder.") || starts_with(name, "idm.") || starts_with(name, "bottleneck.norm.") ||
         starts_with(name, "bottleneck.compress.");
}

}  // namespace lam_export_detail

// The encoder's tensors under their file names (handles sharing the model's storage).
inline std::vector<std::pair<std::string, strata::Tensor<float>>> encoder_tensors(const LatentActionModel<float>& model) {
  std::vector<std::pair<std::string, strata::Tensor<float>>> out;
  for (const auto& [name, t] : model.gfm().named_parameters())
    if (lam_export_detail::is_shallow_gfm(name)) out.emplace_back("gfm." + name, t);
  for (const auto& [name, t] : model.named_parameters())
    if (lam_export_detail::is_encoder_part(name)) out.emplace_back("lam." + name, t);
  return out;
}

// The content hash of an encoder: both configs, then each tensor (name,
// shape, float bytes in row-major order) in the order encoder_tensors gives.
inline std::string encoder_content_hash(const LatentActionModel<float>& model) {
  Fnv1a64 h;
  h.text(kLamEncoderFormat);
  h.text(nlohmann::json(model.gfm().config()).dump());
  h.text(nlohmann::json(model.config()).dump());
  for (const auto& [name, t] : encoder_tensors(model)) {
    h.text(name);
    h.tensor(t);
  }
  return h.hex();
}

// Writes the encoder part of `model` to `path` atomically (temp file, fsync,
// rename). `extra` adds metadata keys; the format keys, configs and hash win.
// Returns the content hash.
inline std::string save_latent_action_encoder(const std::string& path, const LatentActionModel<float>& model,
                                              strata::io::Metadata extra = {}) {
  const std::string hash = encoder_content_hash(model);
  module_file::save(path, encoder_tensors(model), std::move(extra),
                    {{"format", kLamEncoderFormat},
                     {"format_version", kLamEncoderFormatVersion},
                     {"gfm_config", nlohmann::json(model.gfm().config()).dump()},
                     {"lam_config", nlohmann::json(model.config()).dump()},
                     {"content_hash", hash}});
  return hash;
}

// (I^t, I^{t+k}) -> the 4×32 code, from an exported file; inference only.
class LatentActionEncoder {
 public:
  using Tensor = strata::Tensor<float>;

  // Throws std::runtime_error (or strata::IoError for bytes that are not
  // safetensors) saying what is wrong with the file.
  static LatentActionEncoder load(const std::string& path) {
    const std::string where = "LatentActionEncoder::load: '" + path + "': ";
    strata::io::SafetensorsFile file(path);
    const auto& meta = file.metadata();
    const std::string kind = "a latent-action encoder file";
    module_file::check_format(file, kLamEncoderFormat, kLamEncoderFormatVersion, where, kind,
                              "save_latent_action_encoder");
    const GfmConfig gcfg =
        module_file::parse_config<GfmConfig>(module_file::required(file, "gfm_config", where, kind), "gfm_config", where);
    const LamConfig lcfg =
        module_file::parse_config<LamConfig>(module_file::required(file, "lam_config", where, kind), "lam_config", where);

    LatentActionEncoder enc;
    strata::Generator gen(0);  // every value the encoder uses is overwritten below
    auto gfm = std::make_shared<GeometricModel<float>>(gcfg, gen);
    enc.model_ = std::make_shared<LatentActionModel<float>>(lcfg, gfm, gen);

    module_file::TensorRules rules;
    rules.shape_source = "the configs give";
    rules.missing_hint = "expected shape";
    rules.unexpected_hint = "not part of the latent-action encoder";
    rules.f32_note = "the encoder is stored as F32";
    const auto targets = encoder_tensors(*enc.model_);
    const auto values = module_file::read_tensors(file, targets, where, rules);
    strata::NoGradGuard ng;
    for (std::size_t i = 0; i < targets.size(); ++i) {
      Tensor dst = targets[i].second;
      dst.copy_(values[i].second);
    }
    enc.hash_ = encoder_content_hash(*enc.model_);
    const std::string& stored_hash = module_file::required(file, "content_hash", where, kind);
    if (enc.hash_ != stored_hash)
      throw std::runtime_error(where + "content hash mismatch: the file says " + module_file::printable(stored_hash) +
                               ", its tensors hash to '" + enc.hash_ + "'; the file is corrupted or was edited");
    enc.metadata_ = meta;
    return enc;
  }

  // image_t, image_tk: [B, 3, S, S] in [0, 1] -> code [B, A, code_dim]; builds no graph.
  Tensor encode(const Tensor& image_t, const Tensor& image_tk) const {
    strata::NoGradGuard ng;
    return model_->encode(image_t, image_tk);
  }

  const std::string& hash() const { return hash_; }
  const LamConfig& config() const { return model_->config(); }
  const GfmConfig& gfm_config() const { return model_->gfm().config(); }
  const strata::io::Metadata& metadata() const { return metadata_; }
  int64_t image_size() const { return gfm_config().image_size; }

 private:
  LatentActionEncoder() = default;

  // A whole model whose encoder part holds the file's values; its FDM, lift
  // and h_geo (and the GFM's deep part) are never used. Sharing the model's
  // code path is what makes the codes bit-identical to the trained model's.
  std::shared_ptr<LatentActionModel<float>> model_;
  std::string hash_;
  strata::io::Metadata metadata_;
};

}  // namespace geolam
