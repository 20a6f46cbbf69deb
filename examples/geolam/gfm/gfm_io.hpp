#pragma once
// GFM weight files: plain safetensors, tensor names = the module's parameter
// names (geometric_model.hpp), metadata
//   "format"         "geolam-gfm"
//   "format_version" "1"
//   "gfm_config"     the GfmConfig as JSON (the architecture)
// plus whatever the writer adds (the pretraining run's options and losses).
//
// Any safetensors file with the same names and shapes loads the same way —
// converted weights of a compatible architecture replace the stand-in. A file
// without "gfm_config" loads when the caller says which config it is.
// Loading checks every parameter (present, same shape, a floating dtype,
// finite values) and that the file holds nothing else; each failure names
// the tensor.
#include <cmath>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <strata/io.hpp>

#include "geometric_model.hpp"

namespace geolam {

inline constexpr const char* kGfmFormat = "geolam-gfm";
inline constexpr const char* kGfmFormatVersion = "1";
inline constexpr const char* kGfmConfigKey = "gfm_config";

namespace gfm_detail {
// A name read from a file, printable whatever its bytes are.
inline std::string printable(const std::string& s) {
  std::string out = "'";
  for (std::size_t i = 0; i < s.size() && i < 80; ++i) {
    auto u = static_cast<unsigned char>(s[i]);
    if (u >= 0x20 && u < 0x7f) {
      out += s[i];
    } else {
      const char* hex = "0123456789abcdef";
      out += "\\x";
      out += hex[u >> 4];
      out += hex[u & 15];
    }
  }
  return out + (s.size() > 80 ? "...'" : "'");
}
inline std::string shape_text(const std::vector<int64_t>& v) { return strata::Shape(v).str(); }
}  // namespace gfm_detail

// Writes the model's parameters and config to `path` atomically (a temp
// file, fsync, rename). `extra` adds metadata keys; the three above win.
template <class T>
void save_geometric_model(const std::string& path, const GeometricModel<T>& model, strata::io::Metadata extra = {}) {
  extra["format"] = kGfmFormat;
  extra["format_version"] = kGfmFormatVersion;
  extra[kGfmConfigKey] = nlohmann::json(model.config()).dump();
  strata::io::save_safetensors_atomic(path, strata::io::to_entries(model.state_dict()), extra);
}

// The architecture stored in a GFM file's metadata (nullopt if it has none).
inline std::optional<GfmConfig> read_gfm_config(const strata::io::SafetensorsFile& file) {
  const auto& meta = file.metadata();
  auto it = meta.find(kGfmConfigKey);
  if (it == meta.end()) return std::nullopt;
  auto j = nlohmann::json::parse(it->second, nullptr, false);
  if (j.is_discarded())
    throw std::runtime_error("load_geometric_model: '" + file.path() + "': the '" + kGfmConfigKey +
                             "' metadata is not valid JSON");
  GfmConfig c;
  try {
    from_json(j, c);
  } catch (const std::exception& e) {
    throw std::runtime_error("load_geometric_model: '" + file.path() + "': bad '" + kGfmConfigKey +
                             "' metadata: " + e.what());
  }
  return c;
}

struct GfmLoadOptions {
  std::optional<GfmConfig> config;  // required for files without "gfm_config"; must agree with it otherwise
  bool freeze = true;               // GeoLAM's use; pretraining --resume loads unfrozen
};

// Reads a GFM weights file (see the top of this file). The model is in
// eval mode, and frozen unless options.freeze is false.
inline std::shared_ptr<GeometricModel<float>> load_geometric_model(const std::string& path,
                                                                   const GfmLoadOptions& options = {}) {
  namespace io = strata::io;
  const std::string where = "load_geometric_model: '" + path + "': ";
  io::SafetensorsFile file(path);  // throws strata::IoError naming what is wrong with the bytes
  std::optional<GfmConfig> stored = read_gfm_config(file);
  if (!stored && !options.config)
    throw std::runtime_error(where + "the file has no '" + kGfmConfigKey +
                             "' metadata; pass the architecture (GfmLoadOptions::config) to load converted weights");
  if (stored && options.config && !(*stored == *options.config))
    throw std::runtime_error(where + "the file's architecture " + nlohmann::json(*stored).dump() +
                             " differs from the one requested " + nlohmann::json(*options.config).dump());
  const GfmConfig cfg = stored ? *stored : *options.config;
  strata::Generator gen(0);  // every value is overwritten below
  auto model = std::make_shared<GeometricModel<float>>(cfg, gen);

  strata::nn::StateDict<float> values;
  for (const auto& [name, p] : model->state_dict()) {
    if (!file.contains(name))
      throw std::runtime_error(where + "missing tensor '" + name + "' (the model expects shape " + p.shape().str() + ")");
    const auto& shape = file.shape(name);
    if (strata::Shape(shape) != p.shape())
      throw std::runtime_error(where + "tensor '" + name + "' has shape " + gfm_detail::shape_text(shape) +
                               " but the model expects " + p.shape().str());
    io::FileDtype dt = file.dtype(name);
    if (dt != io::FileDtype::f32 && dt != io::FileDtype::f16 && dt != io::FileDtype::bf16 && dt != io::FileDtype::f64)
      throw std::runtime_error(where + "tensor '" + name + "' is " + std::string(io::file_dtype_name(dt)) +
                               "; expected a floating type (F32, F16, BF16, F64)");
    strata::Tensor<float> v = file.get_as<float>(name);
    const float* d = v.data();
    for (int64_t i = 0; i < v.numel(); ++i)
      if (!std::isfinite(d[i]))
        throw std::runtime_error(where + "tensor '" + name + "' holds a non-finite value at element " +
                                 std::to_string(i));
    values.emplace_back(name, v);
  }
  if (file.size() != values.size())
    for (const auto& k : file.keys()) {
      bool known = false;
      for (const auto& nv : values) known = known || nv.first == k;
      if (!known)
        throw std::runtime_error(where + "unexpected tensor " + gfm_detail::printable(k) +
                                 " (not a parameter of this architecture)");
    }
  model->load_state_dict(values);
  model->eval();
  if (options.freeze) model->freeze();
  return model;
}

}  // namespace geolam
