#pragma once
// The deployed state-conditioned model (state_action_model.hpp), one
// safetensors file as the WAM's (wam_artifact.hpp):
//   model.<name>   the StateActionModel's state (the EMA weights)
//   stats.<name>   StateStandardization::named_tensors() (state, action, proprio)
// and metadata: format "geolam-state-policy", format_version "1",
// state_model_config and clip_spec as JSON, cache_hash (the feature cache
// whose demonstrations it learned from), plus the writer's extras. Loading is
// strict (common/module_file.hpp).
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <strata/io.hpp>
#include <utility>

#include "geolam/common/module_file.hpp"
#include "geolam/wam/state_action_model.hpp"
#include "geolam/wam/state_data.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_clips.hpp"

namespace geolam {

inline constexpr const char* kStateArtifactFormat = "geolam-state-policy";
inline constexpr const char* kStateArtifactFormatVersion = "1";

struct StateArtifact {
  std::shared_ptr<StateActionModel<float>> model;  // eval mode, frozen
  StateStandardization stats;
  WamClipSpec spec;
  std::string cache_hash;
  strata::io::Metadata metadata;
};

namespace state_artifact_detail {
inline module_file::NamedTensors expected_stats(const StateModelConfig& cfg) {
  module_file::NamedTensors out;
  for (const auto& [name, dims] : {std::pair<const char*, int64_t>{"state", kStateDim},
                                   {"action", cfg.action.action_dim},
                                   {"proprio", cfg.action.proprio_dim}})
    for (const char* part : {".mean", ".std"})
      out.emplace_back(std::string(name) + part, strata::zeros<float>(strata::Shape{dims}));
  return out;
}
}  // namespace state_artifact_detail

inline void save_state_artifact(const std::string& path, const StateActionModel<float>& model,
                                const StateStandardization& stats, const WamClipSpec& spec,
                                const std::string& cache_hash, strata::io::Metadata extra = {}) {
  const std::string where = "save_state_artifact: '" + path + "': ";
  if (spec.horizon != model.config().action.horizon)
    throw std::runtime_error(where + "the clip spec's horizon differs from the model's");
  module_file::NamedTensors tensors;
  for (const auto& [name, t] : model.state_dict()) tensors.emplace_back("model." + name, t);
  const module_file::NamedTensors have = stats.named_tensors();
  const module_file::NamedTensors want = state_artifact_detail::expected_stats(model.config());
  for (std::size_t i = 0; i < want.size(); ++i) {
    if (i >= have.size() || have[i].first != want[i].first || !have[i].second.defined() ||
        have[i].second.shape() != want[i].second.shape())
      throw std::runtime_error(where + "the standardization lacks a fitted '" + want[i].first + "' of shape " +
                               want[i].second.shape().str());
    tensors.emplace_back("stats." + have[i].first, have[i].second);
  }
  module_file::save(path, tensors, std::move(extra),
                    {{"format", kStateArtifactFormat},
                     {"format_version", kStateArtifactFormatVersion},
                     {"state_model_config", nlohmann::json(model.config()).dump()},
                     {"clip_spec", nlohmann::json(spec).dump()},
                     {"cache_hash", cache_hash}});
}

inline StateArtifact load_state_artifact(const std::string& path) {
  const std::string where = "load_state_artifact: '" + path + "': ";
  const std::string kind = "a state-policy artifact (state.safetensors)";
  strata::io::SafetensorsFile file(path);
  module_file::check_format(file, kStateArtifactFormat, kStateArtifactFormatVersion, where, kind,
                            "save_state_artifact");
  const auto cfg = module_file::parse_config<StateModelConfig>(
      module_file::required(file, "state_model_config", where, kind), "state_model_config", where);
  StateArtifact a;
  a.spec = module_file::parse_config<WamClipSpec>(module_file::required(file, "clip_spec", where, kind), "clip_spec",
                                                  where);
  a.cache_hash = module_file::required(file, "cache_hash", where, kind);
  if (a.spec.horizon != cfg.action.horizon)
    throw std::runtime_error(where + "the clip spec's horizon differs from the model's");
  strata::Generator gen(0);  // every value is overwritten below
  a.model = std::make_shared<StateActionModel<float>>(cfg, gen);
  module_file::TensorRules rules;
  rules.shape_source = "the artifact's state_model_config gives";
  rules.missing_hint = "expected shape";
  rules.unexpected_hint = "not part of a state-policy artifact of this config";
  const std::map<std::string, strata::Tensor<float>> stats = wam_artifact_detail::read_model_and_stats(
      file, *a.model, state_artifact_detail::expected_stats(cfg), where, rules);
  try {
    a.stats.state = Standardizer<float>::from_tensors(stats.at("state.mean"), stats.at("state.std"), "state");
    a.stats.action = Standardizer<float>::from_tensors(stats.at("action.mean"), stats.at("action.std"), "action");
    a.stats.proprio = Standardizer<float>::from_tensors(stats.at("proprio.mean"), stats.at("proprio.std"), "proprio");
  } catch (const std::exception& e) {
    throw std::runtime_error(where + e.what());
  }
  a.model->eval();
  a.model->freeze();
  a.metadata = file.metadata();
  return a;
}

}  // namespace geolam
