#pragma once
// The frozen features of the world-action model, computed once: E_v and E_la
// are frozen ("sg" in the paper), so their outputs are fixed and WAM training
// never runs the GFM or the IDM:
//   every episode   E_v tokens of every frame        V^t = sg(E_v(I^t))   [T, Nv, Cv]
//   robot episodes  actions, proprioception, task    (copied from the episode)
//                   for each named LAM encoder       Z*^t = sg(E_la(I^t, I^{min(t+k, last)}))  [T, L, 32]
// The paper's V_0^t and V_+^t are rows of `video` (each frame is encoded
// alone); its Z*^t is row t of `latents[name]`. Nothing here is standardized:
// the statistics belong to the training split (wam_data.hpp).
//
// One safetensors file holds it all, with the identities of its inputs in
// the metadata (dataset hash, E_v hash, each E_la's content hash, k) and a
// content hash of its own, so the closed-loop comparison can check that its
// rows share one cache and that row 3's E_la differs from row 1's.
//
// The file (format "geolam-feature-cache", format_version "1"), F32 tensors
//   episode.<i>.video            [T, Nv, Cv]   i = position in episodes() (= manifest index when built)
//   episode.<i>.actions          [T, 4]        robot only
//   episode.<i>.proprio          [T, 4]        robot only
//   episode.<i>.latent.<name>    [T, L, 32]    robot only, one per LAM
// and metadata
//   feature_cache_info   FeatureCacheInfo as JSON
//   episodes             [{"index", "kind", "task", "domain", "frames"}, ...] as JSON
//   content_hash         hash() (below)
// The content hash is FNV-1a 64 (common/content_hash.hpp) of the format, the
// info without its `dataset` path (informative only: the same data moved
// elsewhere is the same cache), the episode list, then every tensor (name,
// shape, values) in the order above.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

#include "geolam/common/content_hash.hpp"
#include "geolam/common/module_file.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/data/episode.hpp"
#include "geolam/gfm/images.hpp"
#include "geolam/lam/lam_export.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/world/config_json.hpp"
#include "geolam/world/frame_size.hpp"

namespace geolam {

inline constexpr const char* kFeatureCacheFormat = "geolam-feature-cache";
inline constexpr const char* kFeatureCacheFormatVersion = "1";

struct CachedEpisode {
  int64_t index = 0;        // position in the dataset manifest
  EpisodeKind kind = EpisodeKind::Video;
  int task = -1;            // robot: 0 bowl onto plate, 1 bowl beside plate; else -1
  std::string domain;       // "id", "ood" or empty
  strata::Tensor<float> video;    // [T, Nv, Cv] E_v tokens of every frame
  strata::Tensor<float> actions;  // [T, 4] robot only (undefined otherwise)
  strata::Tensor<float> proprio;  // [T, 4] robot only
  std::map<std::string, strata::Tensor<float>> latents;  // robot only: LAM name -> [T, L, 32]

  int64_t num_frames() const { return video.defined() ? video.size(0) : 0; }
  bool is_robot() const { return kind == EpisodeKind::Robot; }
};

struct FeatureCacheInfo {
  std::string dataset;       // the dataset folder it was built from (informative only)
  std::string dataset_hash;  // of the episode files' bytes
  std::string ev_hash;       // of E_v's parameters
  std::map<std::string, std::string> lam_hash;  // LAM name -> LatentActionEncoder::hash()
  int64_t k = 10;            // stride of Z*
  int64_t image_size = kFrameSize;
  int64_t grid_h = 4, grid_w = 4, channels = 32;  // E_v token grid and channels
  int64_t latent_tokens = 4, latent_dim = 32;     // Z* shape (0 when no LAM was given)

  bool operator==(const FeatureCacheInfo&) const = default;
  // The JSON fields (config_json.hpp), listed once for both directions.
  template <class Self, class Visit>
  static void fields(Self& c, Visit&& v) {
    v("dataset", c.dataset);
    v("dataset_hash", c.dataset_hash);
    v("ev_hash", c.ev_hash);
    v("lam_hash", c.lam_hash);
    v("k", c.k);
    v("image_size", c.image_size);
    v("grid_h", c.grid_h);
    v("grid_w", c.grid_w);
    v("channels", c.channels);
    v("latent_tokens", c.latent_tokens);
    v("latent_dim", c.latent_dim);
  }
};
void to_json(nlohmann::json& j, const FeatureCacheInfo& info);
// Strict: every key present, none unknown, values of the right type.
void from_json(const nlohmann::json& j, FeatureCacheInfo& info);

// E_v's identity (FeatureCacheInfo::ev_hash): common/content_hash.hpp's
// module_fingerprint of its state_dict. A consumer of the cache (the WAM
// policy) checks the E_v it is given against it.
std::string frame_autoencoder_hash(const FrameAutoencoder<float>& ev);

// FeatureCacheInfo::dataset_hash: FNV-1a 64 over the episode files' bytes, in
// manifest order (each file's length, then its bytes).
std::string dataset_content_hash(const Dataset& data);

struct FeatureCacheBuildOptions {
  int64_t k = 10;
  // LAM name -> exported encoder file (lam_export.hpp), e.g. {"geolam", ...}, {"pixel", ...}
  std::vector<std::pair<std::string, std::string>> lams;
  int64_t batch = 32;  // frames per encoder call
  // progress(done, total) in frame encodings (each frame through E_v, each
  // robot frame's pair through each LAM), after every batch (may be empty)
  std::function<void(int64_t, int64_t)> progress;
};

class FeatureCache {
 public:
  // Encodes every episode of the dataset at `dataset_dir` with the E_v file at
  // `ev_path` and each LAM encoder. Throws std::runtime_error naming the file
  // and the problem: missing/corrupt dataset or encoder, frame size unlike the
  // encoders' image size, a robot episode without actions, LAM encoders whose
  // code shapes differ, a duplicate or empty LAM name.
  static FeatureCache build(const std::string& dataset_dir, const std::string& ev_path,
                            const FeatureCacheBuildOptions& options);
  // A cache from parts (tests, and synthetic data of known statistics):
  // checks shapes against `info` as load() does and computes the hash. The
  // tensors are made contiguous (readers may use data()).
  static FeatureCache from_parts(FeatureCacheInfo info, std::vector<CachedEpisode> episodes);
  // Atomic write (temp file + rename).
  void save(const std::string& path) const;
  // Strict read: format, version, every tensor's presence, shape and
  // finiteness; the content hash must match.
  static FeatureCache load(const std::string& path);

  const FeatureCacheInfo& info() const { return info_; }
  const std::vector<CachedEpisode>& episodes() const { return episodes_; }
  std::vector<std::string> lam_names() const;
  bool has_lam(const std::string& name) const { return info_.lam_hash.count(name) > 0; }
  // Over the info and every tensor: equal caches have equal hashes.
  const std::string& hash() const { return hash_; }

 private:
  FeatureCacheInfo info_;
  std::vector<CachedEpisode> episodes_;
  std::string hash_;
};

// ---------------------------------------------------------------- inline definitions

inline void to_json(nlohmann::json& j, const FeatureCacheInfo& info) { j = config_json::write_fields(info); }

inline void from_json(const nlohmann::json& j, FeatureCacheInfo& info) {
  FeatureCacheInfo out;
  config_json::read_fields(j, out, "FeatureCacheInfo");  // unknown keys and wrong types
  const nlohmann::json keys = config_json::write_fields(out);
  for (const auto& item : keys.items())
    if (!j.contains(item.key())) throw std::invalid_argument("FeatureCacheInfo: '" + item.key() + "' is missing");
  info = std::move(out);
}

inline std::string frame_autoencoder_hash(const FrameAutoencoder<float>& ev) {
  return module_fingerprint(ev.state_dict());
}

inline std::string dataset_content_hash(const Dataset& data) {
  Fnv1a64 h;
  for (int64_t i = 0; i < data.size(); ++i) {
    const std::string bytes = strata::io::read_file(data.path(i));
    h.integer(static_cast<int64_t>(bytes.size()));
    h.bytes(bytes.data(), bytes.size());
  }
  return h.hex();
}

namespace feature_cache_detail {

using Tensor = strata::Tensor<float>;

inline std::string tensor_name(std::size_t i, const std::string& what) {
  return "episode." + std::to_string(i) + "." + what;
}

// A LAM name becomes part of tensor names ("episode.<i>.latent.<name>").
inline void check_lam_name(const std::string& name, const std::string& where) {
  if (name.empty())
    throw std::runtime_error(where + "a LAM name is empty; name each encoder (e.g. \"geolam\", \"pixel\")");
  for (char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-'))
      throw std::runtime_error(where + "LAM name " + module_file::printable(name) +
                               " may hold only letters, digits, '_' and '-' (it is part of the cache's tensor names)");
}

// Every tensor of the cache in file order, as (name, tensor) to f; Eps is
// const or not, so one function both reads and fills the episodes.
template <class Eps, class F>
void for_each_tensor(Eps& episodes, F&& f) {
  for (std::size_t i = 0; i < episodes.size(); ++i) {
    auto& e = episodes[i];
    f(tensor_name(i, "video"), e.video);
    if (!e.is_robot()) continue;
    f(tensor_name(i, "actions"), e.actions);
    f(tensor_name(i, "proprio"), e.proprio);
    for (auto& [name, z] : e.latents) f(tensor_name(i, "latent." + name), z);
  }
}

// What the metadata says about each episode (the tensors say the rest).
inline nlohmann::json episodes_json(const std::vector<CachedEpisode>& episodes) {
  nlohmann::json a = nlohmann::json::array();
  for (const CachedEpisode& e : episodes)
    a.push_back({{"index", e.index},
                 {"kind", to_string(e.kind)},
                 {"task", e.task},
                 {"domain", e.domain},
                 {"frames", e.num_frames()}});
  return a;
}

inline std::string content_hash(const FeatureCacheInfo& info, const std::vector<CachedEpisode>& episodes) {
  FeatureCacheInfo identity = info;
  identity.dataset.clear();  // informative only
  Fnv1a64 h;
  h.text(kFeatureCacheFormat);
  h.text(nlohmann::json(identity).dump());
  h.text(episodes_json(episodes).dump());
  for_each_tensor(episodes, [&](const std::string& name, const Tensor& t) {
    h.text(name);
    h.tensor(t);
  });
  return h.hex();
}

inline std::string shape_text(std::initializer_list<int64_t> s) { return strata::Shape(std::vector<int64_t>(s)).str(); }

// The info's own ranges (a file's info is input: sizes are bounded so that
// products of them cannot overflow).
inline void check_info(const FeatureCacheInfo& info, const std::string& where) {
  constexpr int64_t kMax = int64_t{1} << 20;
  auto need = [&](bool ok, const std::string& what) {
    if (!ok) throw std::runtime_error(where + what);
  };
  auto in_range = [&](int64_t v, int64_t lo) { return v >= lo && v <= kMax; };
  need(in_range(info.k, 1), "k must be at least 1, got " + std::to_string(info.k));
  need(in_range(info.image_size, 1), "image_size must be positive, got " + std::to_string(info.image_size));
  need(in_range(info.grid_h, 1) && in_range(info.grid_w, 1) && in_range(info.channels, 1),
       "the E_v token grid and channels must be positive, got " + std::to_string(info.grid_h) + "x" +
           std::to_string(info.grid_w) + " tokens of " + std::to_string(info.channels));
  for (const auto& [name, hash] : info.lam_hash) check_lam_name(name, where);
  const int64_t lo = info.lam_hash.empty() ? 0 : 1;
  need(in_range(info.latent_tokens, lo) && in_range(info.latent_dim, lo),
       "the Z* shape must be positive when the cache has LAMs, got " + std::to_string(info.latent_tokens) + "x" +
           std::to_string(info.latent_dim));
}

// Everything from_parts and load require of the parts: the shapes the info
// gives, the per-kind tensors, finite values. Messages name the tensor.
inline void check_parts(const FeatureCacheInfo& info, const std::vector<CachedEpisode>& episodes,
                        const std::string& where) {
  check_info(info, where);
  const int64_t nv = info.grid_h * info.grid_w;
  for (std::size_t i = 0; i < episodes.size(); ++i) {
    const CachedEpisode& e = episodes[i];
    const std::string ep = "episode " + std::to_string(i) + " (" + to_string(e.kind) + "): ";
    auto fail = [&](const std::string& what) { throw std::runtime_error(where + ep + what); };
    auto shaped = [&](const Tensor& t, const std::string& what, std::initializer_list<int64_t> want,
                      const std::string& why) {
      const std::string name = "'" + tensor_name(i, what) + "'";
      if (!t.defined()) fail("tensor " + name + " is missing (expected " + shape_text(want) + ")");
      if (t.shape() != strata::Shape(std::vector<int64_t>(want)))
        fail("tensor " + name + " has shape " + t.shape().str() + ", expected " + shape_text(want) + " (" + why + ")");
    };
    if (e.index < 0) fail("index must be non-negative, got " + std::to_string(e.index));
    if (!e.domain.empty() && e.domain != "id" && e.domain != "ood")
      fail("domain must be \"id\", \"ood\" or empty, got " + module_file::printable(e.domain));
    if (!e.video.defined() || e.video.ndim() != 3 || e.video.size(0) < 1)
      fail("tensor '" + tensor_name(i, "video") + "' must be [T, Nv, Cv] with T >= 1, got " +
           (e.video.defined() ? e.video.shape().str() : std::string("none")));
    const int64_t T = e.video.size(0);
    shaped(e.video, "video", {T, nv, info.channels},
           "the info's " + std::to_string(info.grid_h) + "x" + std::to_string(info.grid_w) + " tokens of " +
               std::to_string(info.channels) + " channels");
    if (e.is_robot()) {
      if (e.task < 0 || e.task >= kRobotTasks)
        fail("task must be in [0, " + std::to_string(kRobotTasks) + "), got " + std::to_string(e.task));
      shaped(e.actions, "actions", {T, 4}, "one action per frame");
      shaped(e.proprio, "proprio", {T, 4}, "one proprioception row per frame");
      for (const auto& [name, hash] : info.lam_hash)
        if (!e.latents.count(name))
          fail("has no Z* of LAM '" + name + "' (tensor '" + tensor_name(i, "latent." + name) + "')");
      for (const auto& [name, z] : e.latents) {
        if (!info.lam_hash.count(name))
          fail("has Z* of LAM " + module_file::printable(name) + ", which the info does not list");
        shaped(z, "latent." + name, {T, info.latent_tokens, info.latent_dim}, "one code per frame");
      }
    } else {
      if (e.task != -1) fail("only robot episodes have a task (-1 otherwise), got " + std::to_string(e.task));
      if (e.actions.defined() || e.proprio.defined() || !e.latents.empty())
        fail("only robot episodes have actions, proprioception and Z*");
    }
  }
  for_each_tensor(episodes, [&](const std::string& name, const Tensor& t) {
    const Tensor c = t.contiguous();
    const float* d = c.data();
    for (int64_t j = 0; j < c.numel(); ++j)
      if (!std::isfinite(d[j]))
        throw std::runtime_error(where + "tensor '" + name + "' holds a non-finite value at element " +
                                 std::to_string(j));
  });
}

// The episode list of a cache file's metadata, as episodes whose tensors are
// placeholders of the shapes the file must hold (zero-stride views: nothing
// is allocated for them).
inline std::vector<CachedEpisode> episodes_from_json(const std::string& text, const FeatureCacheInfo& info,
                                                     const std::string& where) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_array())
    throw std::runtime_error(where + "the 'episodes' metadata is not a JSON array");
  auto placeholder = [](std::initializer_list<int64_t> shape) {
    return strata::scalar<float>(0.0f).expand(strata::Shape(std::vector<int64_t>(shape)));
  };
  std::vector<CachedEpisode> out;
  for (std::size_t i = 0; i < j.size(); ++i) {
    const nlohmann::json& x = j[i];
    const std::string at = where + "'episodes' metadata, entry " + std::to_string(i) + ": ";
    if (!x.is_object()) throw std::runtime_error(at + "expected an object, got " + x.dump());
    for (const auto& item : x.items())
      if (item.key() != "index" && item.key() != "kind" && item.key() != "task" && item.key() != "domain" &&
          item.key() != "frames")
        throw std::runtime_error(at + "unknown key " + module_file::printable(item.key()));
    auto integer = [&](const char* key, int64_t lo, int64_t hi) {
      if (!x.contains(key) || !x.at(key).is_number_integer() || x.at(key).get<int64_t>() < lo ||
          x.at(key).get<int64_t>() > hi)
        throw std::runtime_error(at + "'" + key + "' must be an integer in [" + std::to_string(lo) + ", " +
                                 std::to_string(hi) + "], got " + (x.contains(key) ? x.at(key).dump() : "nothing"));
      return x.at(key).get<int64_t>();
    };
    auto text_of = [&](const char* key) {
      if (!x.contains(key) || !x.at(key).is_string())
        throw std::runtime_error(at + "'" + key + "' must be a string, got " +
                                 (x.contains(key) ? x.at(key).dump() : "nothing"));
      return x.at(key).get<std::string>();
    };
    CachedEpisode e;
    e.index = integer("index", 0, INT64_MAX);
    try {
      e.kind = episode_kind_from_string(text_of("kind"));
    } catch (const EpisodeError& err) {
      throw std::runtime_error(at + err.what());
    }
    e.task = static_cast<int>(integer("task", -1, kRobotTasks - 1));
    e.domain = text_of("domain");
    const int64_t T = integer("frames", 1, int64_t{1} << 30);
    e.video = placeholder({T, info.grid_h * info.grid_w, info.channels});
    if (e.is_robot()) {
      e.actions = placeholder({T, 4});
      e.proprio = placeholder({T, 4});
      for (const auto& [name, hash] : info.lam_hash)
        e.latents[name] = placeholder({T, info.latent_tokens, info.latent_dim});
    }
    out.push_back(std::move(e));
  }
  return out;
}

// images [T, 3, S, S] -> their E_v tokens [T, Nv, Cv], `batch` frames per call.
inline Tensor encode_video(const FrameAutoencoder<float>& ev, const Tensor& images, int64_t batch,
                           const std::function<void(int64_t)>& advance) {
  std::vector<Tensor> parts;
  const int64_t T = images.size(0);
  for (int64_t t0 = 0; t0 < T; t0 += batch) {
    const int64_t n = std::min(batch, T - t0);
    parts.push_back(ev.encode(images.narrow(0, t0, n).contiguous()));  // [n, Nv, Cv]
    advance(n);
  }
  return strata::cat(parts, 0);
}

// Z*^t = E_la(I^t, I^{min(t+k, T-1)}) for every t (frames are clamped to the
// last one at the episode's end, as the clips are) -> [T, L, D].
inline Tensor encode_latents(const LatentActionEncoder& enc, const Tensor& images, int64_t k, int64_t batch,
                             const std::function<void(int64_t)>& advance) {
  std::vector<Tensor> parts;
  const int64_t T = images.size(0);
  for (int64_t t0 = 0; t0 < T; t0 += batch) {
    const int64_t n = std::min(batch, T - t0);
    strata::Tensor<int64_t> ends({n});
    for (int64_t j = 0; j < n; ++j) ends.data()[j] = std::min(t0 + j + k, T - 1);
    parts.push_back(enc.encode(images.narrow(0, t0, n).contiguous(), strata::index_select(images, 0, ends)));
    advance(n);
  }
  return strata::cat(parts, 0);
}

}  // namespace feature_cache_detail

inline std::vector<std::string> FeatureCache::lam_names() const {
  std::vector<std::string> out;
  for (const auto& [name, hash] : info_.lam_hash) out.push_back(name);
  return out;
}

inline FeatureCache FeatureCache::from_parts(FeatureCacheInfo info, std::vector<CachedEpisode> episodes) {
  using namespace feature_cache_detail;
  // Consumers read the tensors through data(): make them dense once here.
  for_each_tensor(episodes, [](const std::string&, Tensor& t) {
    if (t.defined()) t = t.contiguous();
  });
  check_parts(info, episodes, "FeatureCache::from_parts: ");
  FeatureCache c;
  c.hash_ = content_hash(info, episodes);
  c.info_ = std::move(info);
  c.episodes_ = std::move(episodes);
  return c;
}

inline void FeatureCache::save(const std::string& path) const {
  using namespace feature_cache_detail;
  module_file::NamedTensors tensors;
  for_each_tensor(episodes_, [&](const std::string& name, const Tensor& t) { tensors.emplace_back(name, t); });
  module_file::save(path, tensors, {},
                    {{"format", kFeatureCacheFormat},
                     {"format_version", kFeatureCacheFormatVersion},
                     {"feature_cache_info", nlohmann::json(info_).dump()},
                     {"episodes", episodes_json(episodes_).dump()},
                     {"content_hash", hash_}});
}

inline FeatureCache FeatureCache::load(const std::string& path) {
  using namespace feature_cache_detail;
  const std::string where = "FeatureCache::load: '" + path + "': ";
  const std::string kind = "a feature cache file (FeatureCache::save)";
  std::optional<strata::io::SafetensorsFile> file;
  try {
    file.emplace(path);
  } catch (const strata::Error& e) {  // missing, unreadable, truncated or not safetensors
    throw std::runtime_error("FeatureCache::load: " + std::string(e.what()));
  }
  module_file::check_format(*file, kFeatureCacheFormat, kFeatureCacheFormatVersion, where, kind, "FeatureCache::save");
  const auto info = module_file::parse_config<FeatureCacheInfo>(
      module_file::required(*file, "feature_cache_info", where, kind), "feature_cache_info", where);
  check_info(info, where);
  std::vector<CachedEpisode> episodes =
      episodes_from_json(module_file::required(*file, "episodes", where, kind), info, where);
  module_file::NamedTensors expected;
  for_each_tensor(episodes, [&](const std::string& name, const Tensor& t) { expected.emplace_back(name, t); });
  module_file::TensorRules rules;
  rules.shape_source = "the cache's metadata gives";
  rules.missing_hint = "expected shape";
  rules.unexpected_hint = "not part of this feature cache";
  rules.f32_note = "a feature cache is stored as F32";
  const module_file::NamedTensors values = module_file::read_tensors(*file, expected, where, rules);
  std::size_t next = 0;
  for_each_tensor(episodes, [&](const std::string&, Tensor& t) { t = values[next++].second; });
  check_parts(info, episodes, where);
  const std::string& stored = module_file::required(*file, "content_hash", where, kind);
  FeatureCache c;
  c.hash_ = content_hash(info, episodes);
  if (c.hash_ != stored)
    throw std::runtime_error(where + "content hash mismatch: the file says " + module_file::printable(stored) +
                             ", its contents hash to '" + c.hash_ + "'; the file is corrupted or was edited");
  c.info_ = info;
  c.episodes_ = std::move(episodes);
  return c;
}

inline FeatureCache FeatureCache::build(const std::string& dataset_dir, const std::string& ev_path,
                                        const FeatureCacheBuildOptions& options) {
  using namespace feature_cache_detail;
  const std::string who = "FeatureCache::build: ";
  if (options.k < 1) throw std::runtime_error(who + "k must be at least 1, got " + std::to_string(options.k));
  if (options.batch < 1)
    throw std::runtime_error(who + "batch must be at least 1, got " + std::to_string(options.batch));
  std::set<std::string> names;
  for (const auto& [name, path] : options.lams) {
    check_lam_name(name, who);
    if (!names.insert(name).second)
      throw std::runtime_error(who + "duplicate LAM name '" + name + "'; give each encoder its own name");
  }

  // ---- inputs, all opened and checked before anything is encoded
  const Dataset data = [&] {
    try {
      return Dataset(dataset_dir);
    } catch (const std::exception& e) {
      throw std::runtime_error(who + "cannot read the dataset '" + dataset_dir + "': " + e.what());
    }
  }();
  if (data.size() == 0) throw std::runtime_error(who + "the dataset '" + dataset_dir + "' holds no episodes");
  std::shared_ptr<FrameAutoencoder<float>> ev;
  try {
    ev = load_frame_autoencoder(ev_path);
  } catch (const std::exception& e) {
    throw std::runtime_error(who + "cannot load E_v from '" + ev_path + "': " + e.what());
  }
  std::vector<std::pair<std::string, LatentActionEncoder>> lams;
  for (const auto& [name, path] : options.lams) {
    try {
      lams.emplace_back(name, LatentActionEncoder::load(path));
    } catch (const std::exception& e) {
      throw std::runtime_error(who + "cannot load the LAM encoder '" + name + "' from '" + path + "': " + e.what());
    }
  }
  const Manifest& m = data.manifest();
  const int64_t size = ev->config().image_size;
  auto size_text = [](int64_t w, int64_t h) { return std::to_string(w) + "x" + std::to_string(h); };
  if (m.width != size || m.height != size)
    throw std::runtime_error(who + "the dataset '" + dataset_dir + "' has " + size_text(m.width, m.height) +
                             " frames but E_v '" + ev_path + "' reads " + size_text(size, size) +
                             " images; generate the dataset at that frame size or pretrain E_v on it");
  for (std::size_t j = 0; j < lams.size(); ++j) {
    const auto& [name, enc] = lams[j];
    const std::string& path = options.lams[j].second;
    if (enc.image_size() != size)
      throw std::runtime_error(who + "the LAM encoder '" + name + "' ('" + path + "') reads " +
                               size_text(enc.image_size(), enc.image_size()) + " images, but the dataset '" +
                               dataset_dir + "' has " + size_text(m.width, m.height) + " frames");
    const auto& first = lams.front().second.config();
    if (enc.config().num_actions != first.num_actions || enc.config().code_dim != first.code_dim)
      throw std::runtime_error(who + "the LAM encoders' code shapes differ: '" + lams.front().first + "' ('" +
                               options.lams.front().second + "') gives " +
                               size_text(first.num_actions, first.code_dim) +
                               ", '" + name + "' ('" + path + "') gives " +
                               size_text(enc.config().num_actions, enc.config().code_dim) +
                               "; the world-action model reads one Z* shape");
  }

  FeatureCacheInfo info;
  info.dataset = dataset_dir;
  try {
    info.dataset_hash = dataset_content_hash(data);
  } catch (const std::exception& e) {
    throw std::runtime_error(who + "cannot read the dataset '" + dataset_dir + "': " + e.what());
  }
  info.ev_hash = frame_autoencoder_hash(*ev);
  for (const auto& [name, enc] : lams) info.lam_hash[name] = enc.hash();
  info.k = options.k;
  info.image_size = size;
  info.grid_h = info.grid_w = ev->config().grid();
  info.channels = ev->config().channels;
  info.latent_tokens = lams.empty() ? 0 : lams.front().second.config().num_actions;
  info.latent_dim = lams.empty() ? 0 : lams.front().second.config().code_dim;

  // ---- encode: each frame through E_v, each robot (t, t+k) pair through each E_la
  int64_t total = 0, done = 0;
  for (const ManifestEntry& e : m.episodes)
    total += e.frames * (1 + (e.kind == EpisodeKind::Robot ? static_cast<int64_t>(lams.size()) : 0));
  const std::function<void(int64_t)> advance = [&](int64_t n) {
    done += n;
    if (options.progress) options.progress(done, total);
  };
  strata::NoGradGuard ng;
  std::vector<CachedEpisode> episodes;
  episodes.reserve(static_cast<std::size_t>(data.size()));
  for (int64_t i = 0; i < data.size(); ++i) {
    Episode e;
    try {
      e = data.load(i);  // validated: a robot episode without actions is an error naming the file
    } catch (const std::exception& err) {
      throw std::runtime_error(who + "episode " + std::to_string(i) + " of the dataset '" + dataset_dir +
                               "': " + err.what());
    }
    const Tensor images = to_images(e.frames);  // [T, 3, S, S] in [0, 1]
    CachedEpisode c;
    c.index = i;
    c.kind = e.kind;
    c.domain = e.domain;
    c.video = encode_video(*ev, images, options.batch, advance);
    if (e.kind == EpisodeKind::Robot) {
      c.task = e.task_id();
      c.actions = e.actions;
      c.proprio = e.proprio;
      for (const auto& [name, enc] : lams)
        c.latents[name] = encode_latents(enc, images, options.k, options.batch, advance);
    }
    episodes.push_back(std::move(c));
  }
  return from_parts(std::move(info), std::move(episodes));
}

}  // namespace geolam
