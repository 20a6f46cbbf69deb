#pragma once
// The deployed world-action model: what a WamPolicy needs besides E_v, in
// one safetensors file (paper: at inference "the future-video stream, frozen
// video decoder, and latent-action target encoder are absent", as is the teacher):
//
//   model.<name>   the WorldActionModel's state (the EMA weights when the
//                  trainer writes it; the Video DiT's future stream is in
//                  there too, unused at inference, as the anchor pass shares
//                  its blocks)
//   stats.<name>   WamStandardization::named_tensors(): "inverted exactly at
//                  inference" needs the training statistics beside the weights
//
// and metadata
//   format "geolam-wam", format_version "1"
//   wam_config     the WamConfig as JSON
//   clip_spec      the WamClipSpec as JSON (k, H, future offsets, execute; wam_clips.hpp)
//   ev_hash        E_v's parameter hash (the policy checks the E_v it is given)
//   lam, lam_hash  the cache's LAM name whose Z* was the latent target and its
//                  E_la content hash (both empty for the Fast-WAM baseline);
//                  the comparison's guard "row 3's E_la hash differs from row 1's"
//   cache_hash     the feature cache trained on ("rows share the cached-feature hash")
// plus whatever the writer adds (the run's options). No tensor of E_la, E_v,
// the GFM or the LAM is ever written: E_la only made the cached targets.
// Loading is strict (common/module_file.hpp): format, version, both configs,
// every tensor's presence, shape, dtype and finiteness, no extra tensor, and
// the hashes' agreement with the config (a latent model names its LAM).
#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <strata/io.hpp>
#include <utility>
#include <vector>

#include "geolam/common/module_file.hpp"
#include "geolam/wam/wam_clips.hpp"
#include "geolam/wam/wam_config.hpp"
#include "geolam/wam/wam_data.hpp"
#include "geolam/wam/world_action_model.hpp"

namespace geolam {

inline constexpr const char* kWamArtifactFormat = "geolam-wam";
inline constexpr const char* kWamArtifactFormatVersion = "1";
inline constexpr const char* kWamConfigKey = "wam_config";
inline constexpr const char* kWamClipSpecKey = "clip_spec";

// ---------------------------------------------------------------- the artifact

struct WamArtifact {
  std::shared_ptr<WorldActionModel<float>> model;  // eval mode, frozen
  WamStandardization stats;
  WamClipSpec spec;
  std::string ev_hash, lam, lam_hash, cache_hash;
  strata::io::Metadata metadata;  // everything the file's header holds
};

namespace wam_artifact_detail {

// The statistics' names and shapes a model of `cfg` needs ("stats." prefixed
// in the file): per channel for V, per element for Z*, per dimension for A and q.
inline module_file::NamedTensors expected_stats(const WamConfig& cfg) {
  std::vector<std::pair<std::string, strata::Shape>> streams{{"video", strata::Shape{cfg.video_channels}}};
  if (cfg.latent) streams.emplace_back("latent", strata::Shape{cfg.latent_tokens, cfg.latent_dim});
  streams.emplace_back("action", strata::Shape{cfg.action_dim});
  streams.emplace_back("proprio", strata::Shape{cfg.proprio_dim});
  module_file::NamedTensors out;
  for (const auto& [name, shape] : streams)
    for (const char* part : {".mean", ".std"}) out.emplace_back(name + part, strata::zeros<float>(shape));
  return out;
}

// What the config, the clip geometry and the provenance must agree on, for
// the writer and the reader alike. `where` prefixes the message.
inline void check_consistent(const WamConfig& cfg, const WamClipSpec& spec, const std::string& ev_hash,
                             const std::string& lam, const std::string& lam_hash, const std::string& where) {
  try {
    spec.validate();
  } catch (const std::exception& e) {
    throw std::runtime_error(where + e.what());
  }
  if (spec.horizon != cfg.horizon)
    throw std::runtime_error(where + "the clip spec's horizon H = " + std::to_string(spec.horizon) +
                             " differs from the model's " + std::to_string(cfg.horizon));
  if (static_cast<int64_t>(spec.future_offsets.size()) != cfg.future_frames)
    throw std::runtime_error(where + "the clip spec has " + std::to_string(spec.future_offsets.size()) +
                             " future frames, the model " + std::to_string(cfg.future_frames));
  if (ev_hash.empty()) throw std::runtime_error(where + "no E_v hash (the policy checks the E_v it is given against it)");
  if (cfg.latent && (lam.empty() || lam_hash.empty()))
    throw std::runtime_error(where + "a model with latent tokens needs the name and E_la hash of the LAM whose Z* it "
                                     "was trained on; got lam '" + lam + "', lam_hash '" + lam_hash + "'");
  if (!cfg.latent && (!lam.empty() || !lam_hash.empty()))
    throw std::runtime_error(where + "the baseline without latent tokens (latent = false) was trained on no Z*, but "
                                     "the artifact names LAM '" + lam + "'");
}

// The tensors of a model file in two sections: "model.<name>" for each of
// `model`'s state_dict entries (loaded into it) and "stats.<name>" for each
// of `stats` (returned by name, without the prefix); read strictly
// (module_file::read_tensors). Errors are prefixed by `where`.
template <class Model>
std::map<std::string, strata::Tensor<float>> read_model_and_stats(const strata::io::SafetensorsFile& file,
                                                                  Model& model, const module_file::NamedTensors& stats,
                                                                  const std::string& where,
                                                                  const module_file::TensorRules& rules) {
  module_file::NamedTensors expected;
  for (const auto& [name, t] : model.state_dict()) expected.emplace_back("model." + name, t);
  const std::size_t n_model = expected.size();
  for (const auto& [name, t] : stats) expected.emplace_back("stats." + name, t);
  const module_file::NamedTensors values = module_file::read_tensors(file, expected, where, rules);
  strata::nn::StateDict<float> weights;
  std::map<std::string, strata::Tensor<float>> out;
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (i < n_model) weights.emplace_back(values[i].first.substr(6), values[i].second);  // drop "model."
    else out[values[i].first.substr(6)] = values[i].second;                            // drop "stats."
  }
  try {
    model.load_state_dict(weights);
  } catch (const std::exception& e) {
    const std::string m = e.what();
    throw std::runtime_error(m.rfind(where, 0) == 0 ? m : where + m);
  }
  return out;
}

}  // namespace wam_artifact_detail

// Writes the deployed model to `path` atomically (temp file, fsync, rename).
// `model` holds the weights to deploy: the trainer passes it with the EMA
// weights swapped in. `extra` adds metadata; the keys above win. Throws
// std::runtime_error when the statistics, clip spec or hashes do not fit the
// model (a check here keeps a bad artifact from ever being written).
inline void save_wam_artifact(const std::string& path, const WorldActionModel<float>& model,
                              const WamStandardization& stats, const WamClipSpec& spec, const std::string& ev_hash,
                              const std::string& lam, const std::string& lam_hash, const std::string& cache_hash,
                              strata::io::Metadata extra = {}) {
  const std::string where = "save_wam_artifact: '" + path + "': ";
  const WamConfig& cfg = model.config();
  wam_artifact_detail::check_consistent(cfg, spec, ev_hash, lam, lam_hash, where);
  const module_file::NamedTensors want = wam_artifact_detail::expected_stats(cfg);
  const module_file::NamedTensors have = stats.named_tensors();
  std::map<std::string, strata::Tensor<float>> given;
  for (const auto& [name, t] : have) given[name] = t;
  module_file::NamedTensors tensors;
  for (const auto& [name, t] : model.state_dict()) tensors.emplace_back("model." + name, t);
  for (const auto& [name, shape_of] : want) {
    auto it = given.find(name);
    if (it == given.end() || !it->second.defined())
      throw std::runtime_error(where + "the standardization has no '" + name + "' (" +
                               (cfg.latent ? "a model with latent tokens needs the latent statistics too"
                                           : "fit it on the training split first") +
                               ")");
    if (it->second.shape() != shape_of.shape())
      throw std::runtime_error(where + "standardization '" + name + "' has shape " + it->second.shape().str() +
                               ", the model needs " + shape_of.shape().str());
    tensors.emplace_back("stats." + name, it->second);
  }
  if (given.size() != want.size())
    throw std::runtime_error(where + "the standardization has " + std::to_string(given.size()) +
                             " tensors, a model of this config uses " + std::to_string(want.size()) +
                             (cfg.latent ? "" : " (the baseline has no latent statistics)"));
  module_file::save(path, tensors, std::move(extra),
                    {{"format", kWamArtifactFormat},
                     {"format_version", kWamArtifactFormatVersion},
                     {kWamConfigKey, nlohmann::json(cfg).dump()},
                     {kWamClipSpecKey, nlohmann::json(spec).dump()},
                     {"ev_hash", ev_hash},
                     {"lam", lam},
                     {"lam_hash", lam_hash},
                     {"cache_hash", cache_hash}});
}

// Reads an artifact strictly. The model is in eval mode and frozen. Throws
// std::runtime_error (strata::IoError for bytes that are not safetensors)
// naming the file and what is wrong with it.
inline WamArtifact load_wam_artifact(const std::string& path) {
  const std::string where = "load_wam_artifact: '" + path + "': ";
  const std::string kind = "a world-action model artifact (wam.safetensors)";
  strata::io::SafetensorsFile file(path);
  module_file::check_format(file, kWamArtifactFormat, kWamArtifactFormatVersion, where, kind, "save_wam_artifact");
  const WamConfig cfg =
      module_file::parse_config<WamConfig>(module_file::required(file, kWamConfigKey, where, kind), kWamConfigKey, where);
  WamArtifact a;
  a.spec = module_file::parse_config<WamClipSpec>(module_file::required(file, kWamClipSpecKey, where, kind),
                                                  kWamClipSpecKey, where);
  a.ev_hash = module_file::required(file, "ev_hash", where, kind);
  a.lam = module_file::required(file, "lam", where, kind);
  a.lam_hash = module_file::required(file, "lam_hash", where, kind);
  a.cache_hash = module_file::required(file, "cache_hash", where, kind);
  wam_artifact_detail::check_consistent(cfg, a.spec, a.ev_hash, a.lam, a.lam_hash, where);

  strata::Generator gen(0);  // every value is overwritten below
  a.model = std::make_shared<WorldActionModel<float>>(cfg, gen);
  module_file::TensorRules rules;
  rules.shape_source = "the artifact's wam_config gives";
  rules.missing_hint = "expected shape";
  rules.unexpected_hint = "not part of a world-action model artifact of this config";
  const std::map<std::string, strata::Tensor<float>> stats = wam_artifact_detail::read_model_and_stats(
      file, *a.model, wam_artifact_detail::expected_stats(cfg), where, rules);
  try {
    a.stats = WamStandardization::from_tensors(stats, cfg.latent, where);
  } catch (const std::exception& e) {
    const std::string m = e.what();
    throw std::runtime_error(m.rfind(where, 0) == 0 ? m : where + m);
  }
  a.model->eval();
  a.model->freeze();
  a.metadata = file.metadata();
  return a;
}

}  // namespace geolam
