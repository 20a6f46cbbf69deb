// The world-action model's feature cache (examples/geolam/wam/feature_cache.hpp)
// on a tiny dataset made here (two robot demos of the two tasks, two human
// clips, 32x32 frames) with a randomly initialised E_v and two LAM encoders:
//   - shapes, and the cached values equal the frozen encoders' own outputs:
//     E_v tokens = encode(I^t); Z*^t = E_la(I^t, I^{min(t+k, T-1)}), the end
//     clamped to the last frame (with controls: Z* varies over t and by LAM);
//   - the identities: dataset, E_v and per-LAM hashes; two LAMs, two hashes;
//   - save/load round trip bitwise with the same hash; a changed tensor or
//     info changes the hash;
//   - strict load (missing/extra/edited/non-finite tensors, bad metadata,
//     missing or garbage files) and bad build input (missing dataset, E_v or
//     encoder, wrong frame size, duplicate or empty LAM names, k < 1, code
//     shapes that differ, a robot episode without actions), each failing with
//     a message that says which.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "geolam_test_helpers.hpp"
#include "geolam/common/content_hash.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/gfm/images.hpp"
#include "geolam/lam/lam_export.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"

using namespace geolam;
using strata::Tensor;
namespace fs = std::filesystem;

namespace {

using geolam::test::bitwise_equal;
using geolam::test::error_of;
using geolam::test::max_abs_diff;

constexpr int kSize = 32;  // frames, E_v and GFM input, pixels
constexpr int64_t kStride = 5;  // Z* stride: the last kStride frames of a demo use the clamped end

#define EXPECT_MESSAGE(call, ...)                                  \
  do {                                                             \
    const std::string msg_ = error_of([&] { call; });              \
    for (const char* key_ : {__VA_ARGS__})                         \
      EXPECT_NE(msg_.find(key_), std::string::npos) << "'" << key_ << "' not in: " << msg_; \
  } while (0)

FrameAutoencoderConfig ev_config(int64_t image = kSize) {
  FrameAutoencoderConfig c;
  c.image_size = image;
  c.patch_size = image / 4;  // 4×4 tokens, as the default
  c.width = 16;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.channels = 8;
  return c;
}

LamConfig lam_config(int64_t code_dim = 8) {
  LamConfig c;
  c.width = 16;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.idm_blocks = 1;
  c.fdm_blocks = 1;
  c.num_actions = 4;
  c.code_dim = code_dim;
  c.geo_width = 8;
  c.geo_heads = 2;
  c.regions_h = 2;
  c.regions_w = 2;
  return c;
}

void save_lam(const fs::path& path, uint64_t seed, int64_t code_dim = 8, int64_t image = kSize) {
  strata::Generator gen(seed);
  auto gfm = std::make_shared<GeometricModel<float>>(geolam::test::narrow_gfm_config(image, image / 4, 16), gen);
  LatentActionModel<float> lam(lam_config(code_dim), gfm, gen);
  save_latent_action_encoder(path.string(), lam);
}

void write_bytes(const fs::path& p, const std::string& bytes) { std::ofstream(p, std::ios::binary) << bytes; }

// The tensors and metadata of a safetensors file, to write edited copies.
struct FileParts {
  std::vector<std::pair<std::string, Tensor<float>>> tensors;
  strata::io::Metadata meta;
  explicit FileParts(const fs::path& p) {
    strata::io::SafetensorsFile f(p.string());
    tensors = f.state_dict<float>();
    meta = f.metadata();
  }
  void save(const fs::path& p) const { strata::io::save_safetensors(p.string(), tensors, meta); }
  Tensor<float>& at(const std::string& name) {
    for (auto& [n, t] : tensors)
      if (n == name) return t;
    throw std::runtime_error("no tensor " + name);
  }
};

class FeatureCacheTest : public ::testing::Test {
 protected:
  static fs::path root;
  static std::optional<FeatureCache> cache;
  static std::vector<std::pair<int64_t, int64_t>> progress;

  static fs::path data() { return root / "data"; }
  static fs::path ev() { return root / "ev.safetensors"; }
  static fs::path lam_a() { return root / "lam_a.safetensors"; }
  static fs::path lam_b() { return root / "lam_b.safetensors"; }
  static FeatureCacheBuildOptions options() {
    FeatureCacheBuildOptions o;
    o.k = kStride;
    o.batch = 4;  // several batches per episode, the clamped ends inside a batch
    o.lams = {{"geolam", lam_a().string()}, {"pixel", lam_b().string()}};
    return o;
  }

  static void SetUpTestSuite() {
    root = geolam::test::temp_path("wamcache", "suite");
    fs::remove_all(root);
    fs::create_directories(data());
    Manifest m;
    m.width = m.height = kSize;
    std::vector<Episode> eps;
    for (int task = 0; task < 2; ++task) {
      RobotEpisodeConfig c;
      c.max_steps = 12;
      c.scene.task = task;
      eps.push_back(to_episode(run_expert_episode(c, 17 + static_cast<uint64_t>(task)), kSize, kSize, {}, "test"));
    }
    for (int i = 0; i < 2; ++i) {
      HumanClipConfig hc;
      hc.frames = 6;
      eps.push_back(to_episode(make_human_clip(hc, 40 + static_cast<uint64_t>(i)), kSize, kSize, {}, "test"));
    }
    std::swap(eps[1], eps[2]);  // robot, human, robot, human: the cache keeps manifest order
    for (std::size_t i = 0; i < eps.size(); ++i) {
      const std::string file = episode_file_name(static_cast<int64_t>(i));
      save_episode((data() / file).string(), eps[i]);
      m.episodes.push_back(manifest_entry(eps[i], file));
    }
    write_manifest(data().string(), m);

    strata::Generator gen(3);
    save_frame_autoencoder(ev().string(), FrameAutoencoder<float>(ev_config(), gen));
    save_lam(lam_a(), 7);
    save_lam(lam_b(), 8);

    FeatureCacheBuildOptions o = options();
    o.progress = [](int64_t done, int64_t total) { progress.emplace_back(done, total); };
    cache = FeatureCache::build(data().string(), ev().string(), o);
  }
  static void TearDownTestSuite() {
    cache.reset();
    fs::remove_all(root);
  }
};

fs::path FeatureCacheTest::root;
std::optional<FeatureCache> FeatureCacheTest::cache;
std::vector<std::pair<int64_t, int64_t>> FeatureCacheTest::progress;

TEST_F(FeatureCacheTest, ShapesAndIdentities) {
  const FeatureCacheInfo& info = cache->info();
  EXPECT_EQ(info.k, kStride);
  EXPECT_EQ(info.image_size, kSize);
  EXPECT_EQ(info.grid_h, 4);
  EXPECT_EQ(info.grid_w, 4);
  EXPECT_EQ(info.channels, 8);
  EXPECT_EQ(info.latent_tokens, 4);
  EXPECT_EQ(info.latent_dim, 8);
  EXPECT_EQ(info.dataset, data().string());
  EXPECT_EQ(info.dataset_hash, dataset_content_hash(Dataset(data().string())));
  EXPECT_EQ(info.dataset_hash.size(), 16u);
  EXPECT_EQ(info.ev_hash, frame_autoencoder_hash(*load_frame_autoencoder(ev().string())));
  EXPECT_EQ(info.ev_hash, module_fingerprint(load_frame_autoencoder(ev().string())->state_dict()));
  // two LAMs, two hashes, each the encoder's own
  EXPECT_EQ(cache->lam_names(), (std::vector<std::string>{"geolam", "pixel"}));
  EXPECT_TRUE(cache->has_lam("pixel"));
  EXPECT_FALSE(cache->has_lam("other"));
  EXPECT_EQ(info.lam_hash.at("geolam"), LatentActionEncoder::load(lam_a().string()).hash());
  EXPECT_EQ(info.lam_hash.at("pixel"), LatentActionEncoder::load(lam_b().string()).hash());
  EXPECT_NE(info.lam_hash.at("geolam"), info.lam_hash.at("pixel"));

  const Dataset ds(data().string());
  ASSERT_EQ(static_cast<int64_t>(cache->episodes().size()), ds.size());
  int64_t total = 0;
  for (int64_t i = 0; i < ds.size(); ++i) {
    const Episode e = ds.load(i);
    const CachedEpisode& c = cache->episodes()[static_cast<std::size_t>(i)];
    const int64_t T = e.num_frames();
    SCOPED_TRACE("episode " + std::to_string(i));
    EXPECT_EQ(c.index, i);
    EXPECT_EQ(c.kind, e.kind);
    EXPECT_EQ(c.domain, e.domain);
    EXPECT_EQ(c.num_frames(), T);
    EXPECT_EQ(c.video.shape(), strata::Shape({T, 16, 8}));
    total += T;
    if (e.kind == EpisodeKind::Robot) {
      total += 2 * T;
      EXPECT_TRUE(c.is_robot());
      EXPECT_EQ(c.task, e.task_id());
      EXPECT_TRUE(bitwise_equal(c.actions, e.actions));
      EXPECT_TRUE(bitwise_equal(c.proprio, e.proprio));
      ASSERT_EQ(c.latents.size(), 2u);
      for (const auto& [name, z] : c.latents) EXPECT_EQ(z.shape(), strata::Shape({T, 4, 8})) << name;
    } else {
      EXPECT_EQ(c.task, -1);
      EXPECT_FALSE(c.actions.defined());
      EXPECT_FALSE(c.proprio.defined());
      EXPECT_TRUE(c.latents.empty());
    }
  }
  EXPECT_EQ(cache->episodes()[0].task, 0);
  EXPECT_EQ(cache->episodes()[2].task, 1);
  // progress: in frame encodings, ending at the total
  ASSERT_FALSE(progress.empty());
  EXPECT_EQ(progress.back(), std::make_pair(total, total));
  for (std::size_t i = 1; i < progress.size(); ++i) EXPECT_GT(progress[i].first, progress[i - 1].first);
  // the hash is a function of the parts
  EXPECT_EQ(cache->hash().size(), 16u);
  EXPECT_EQ(FeatureCache::from_parts(cache->info(), cache->episodes()).hash(), cache->hash());
}

TEST_F(FeatureCacheTest, ValuesAreTheFrozenEncodersOutputs) {
  auto enc_v = load_frame_autoencoder(ev().string());
  const LatentActionEncoder geolam_enc = LatentActionEncoder::load(lam_a().string());
  const Dataset ds(data().string());
  strata::NoGradGuard ng;
  for (int64_t i = 0; i < ds.size(); ++i) {
    SCOPED_TRACE("episode " + std::to_string(i));
    const Episode e = ds.load(i);
    const CachedEpisode& c = cache->episodes()[static_cast<std::size_t>(i)];
    const Tensor<float> images = to_images(e.frames);  // [T, 3, S, S]
    // E_v tokens, encoded here in one batch (the cache used batches of 4)
    EXPECT_LE(max_abs_diff(c.video, enc_v->encode(images)), 1e-5);
    EXPECT_GT(max_abs_diff(c.video.narrow(0, 0, 1), c.video.narrow(0, 1, 1)), 1e-4);  // frames differ
    if (!c.is_robot()) continue;
    const int64_t T = e.num_frames();
    ASSERT_GT(T, kStride + 1);
    const Tensor<float>& z = c.latents.at("geolam");
    auto frame = [&](int64_t t) { return images.narrow(0, t, 1).contiguous(); };
    // Z*^t = E_la(I^t, I^{t+k}) inside the episode and E_la(I^t, I^{T-1}) in the last k frames
    for (int64_t t : {int64_t{0}, T - kStride - 1, T - kStride, T - 2, T - 1}) {
      const int64_t end = std::min(t + kStride, T - 1);
      EXPECT_LE(max_abs_diff(z.narrow(0, t, 1), geolam_enc.encode(frame(t), frame(end))), 1e-5) << "t = " << t;
    }
    // controls: the code depends on the pair, and on which LAM made it
    EXPECT_GT(max_abs_diff(z.narrow(0, T - 1, 1), geolam_enc.encode(frame(T - 2), frame(T - 1))), 1e-4);
    EXPECT_GT(max_abs_diff(z.narrow(0, 0, 1), z.narrow(0, T - 1, 1)), 1e-4);
    EXPECT_GT(max_abs_diff(z, c.latents.at("pixel")), 1e-4);
  }
}

TEST_F(FeatureCacheTest, SaveLoadRoundTripAndHash) {
  const fs::path path = root / "cache.safetensors";
  cache->save(path.string());
  const FeatureCache back = FeatureCache::load(path.string());
  EXPECT_EQ(back.hash(), cache->hash());
  EXPECT_EQ(back.info(), cache->info());
  ASSERT_EQ(back.episodes().size(), cache->episodes().size());
  for (std::size_t i = 0; i < back.episodes().size(); ++i) {
    const CachedEpisode &a = cache->episodes()[i], &b = back.episodes()[i];
    EXPECT_EQ(b.index, a.index);
    EXPECT_EQ(b.kind, a.kind);
    EXPECT_EQ(b.task, a.task);
    EXPECT_EQ(b.domain, a.domain);
    EXPECT_TRUE(bitwise_equal(b.video, a.video));
    EXPECT_EQ(b.actions.defined(), a.actions.defined());
    if (a.is_robot()) {
      EXPECT_TRUE(bitwise_equal(b.actions, a.actions));
      EXPECT_TRUE(bitwise_equal(b.proprio, a.proprio));
      ASSERT_EQ(b.latents.size(), a.latents.size());
      for (const auto& [name, z] : a.latents) EXPECT_TRUE(bitwise_equal(b.latents.at(name), z)) << name;
    }
  }
  strata::io::SafetensorsFile file(path.string());
  EXPECT_EQ(file.metadata().at("format"), kFeatureCacheFormat);
  EXPECT_EQ(file.metadata().at("content_hash"), cache->hash());
  EXPECT_TRUE(file.contains("episode.0.video"));
  EXPECT_TRUE(file.contains("episode.0.actions"));
  EXPECT_TRUE(file.contains("episode.2.latent.pixel"));
  EXPECT_FALSE(file.contains("episode.1.actions"));  // a human clip

  // one changed value, one changed info field: other hashes; the folder name alone: the same
  std::vector<CachedEpisode> eps = cache->episodes();
  eps[2].latents["pixel"] = eps[2].latents["pixel"].clone();
  eps[2].latents["pixel"].data()[5] += 1e-3f;
  EXPECT_NE(FeatureCache::from_parts(cache->info(), eps).hash(), cache->hash());
  FeatureCacheInfo info = cache->info();
  info.k = kStride + 1;
  EXPECT_NE(FeatureCache::from_parts(info, cache->episodes()).hash(), cache->hash());
  info = cache->info();
  info.dataset = "/elsewhere";
  EXPECT_EQ(FeatureCache::from_parts(info, cache->episodes()).hash(), cache->hash());
}

TEST_F(FeatureCacheTest, StrictLoadNamesWhatIsWrong) {
  const fs::path good = root / "good.safetensors", bad = root / "bad.safetensors";
  cache->save(good.string());
  auto edited = [&](const std::function<void(FileParts&)>& edit) {
    FileParts p(good);
    edit(p);
    p.save(bad);
    return bad.string();
  };
  EXPECT_MESSAGE(FeatureCache::load((root / "absent.safetensors").string()), "absent.safetensors");
  write_bytes(bad, "not a safetensors file at all");
  EXPECT_MESSAGE(FeatureCache::load(bad.string()), "bad.safetensors");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) {
                   std::erase_if(p.tensors, [](const auto& nt) { return nt.first == "episode.2.actions"; });
                 })),
                 "bad.safetensors", "missing tensor 'episode.2.actions'");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) {
                   p.tensors.emplace_back("episode.1.latent.geolam", strata::zeros<float>(strata::Shape{6, 4, 8}));
                 })),
                 "unexpected tensor 'episode.1.latent.geolam'");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.at("episode.0.video").data()[3] += 0.5f; })),
                 "content hash mismatch");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.at("episode.0.proprio").data()[1] = std::nanf(""); })),
                 "'episode.0.proprio'", "non-finite");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) {
                   p.at("episode.3.video") = strata::zeros<float>(strata::Shape{5, 16, 8});
                 })),
                 "'episode.3.video'", "shape");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.meta["format"] = "geolam-dataset"; })), "format");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.meta.erase("content_hash"); })), "content_hash");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.meta["feature_cache_info"] = "{\"k\": 5}"; })),
                 "feature_cache_info", "missing");
  EXPECT_MESSAGE(FeatureCache::load(edited([](FileParts& p) { p.meta["episodes"] = "[{\"index\": 0}]"; })),
                 "'episodes' metadata");
  // the good file still loads: the edits above are what failed
  EXPECT_EQ(FeatureCache::load(good.string()).hash(), cache->hash());
}

// 100 single-bit flips, half in the header and half in the data: each refused, naming the file.
TEST_F(FeatureCacheTest, EveryBitFlipIsRefused) {
  const fs::path path = root / "flip.safetensors";
  cache->save(path.string());
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(path.string(), 100,
                                                   [](const std::string& p) { FeatureCache::load(p); }),
            100);
}

TEST_F(FeatureCacheTest, FromPartsChecksShapes) {
  std::vector<CachedEpisode> eps = cache->episodes();
  eps[1].video = Tensor<float>({6, 16, 7});
  EXPECT_MESSAGE(FeatureCache::from_parts(cache->info(), eps), "'episode.1.video'", "[6,16,8]");
  eps = cache->episodes();
  eps[0].latents.erase("pixel");
  EXPECT_MESSAGE(FeatureCache::from_parts(cache->info(), eps), "episode 0", "pixel");
  eps = cache->episodes();
  eps[0].actions = Tensor<float>({3, 4});
  EXPECT_MESSAGE(FeatureCache::from_parts(cache->info(), eps), "'episode.0.actions'");
  eps = cache->episodes();
  eps[1].actions = eps[0].actions;
  EXPECT_MESSAGE(FeatureCache::from_parts(cache->info(), eps), "only robot episodes");
}

TEST_F(FeatureCacheTest, BadBuildInputFailsClearly) {
  const std::string d = data().string(), e = ev().string();
  auto build = [&](const std::string& dir, const std::string& ev_path, const FeatureCacheBuildOptions& o) {
    FeatureCache::build(dir, ev_path, o);
  };
  FeatureCacheBuildOptions o = options();
  EXPECT_MESSAGE(build((root / "nodata").string(), e, o), "dataset", "nodata");
  EXPECT_MESSAGE(build(d, (root / "no_ev.safetensors").string(), o), "E_v", "no_ev.safetensors");
  write_bytes(root / "garbage.safetensors", "garbage");
  EXPECT_MESSAGE(build(d, (root / "garbage.safetensors").string(), o), "E_v", "garbage.safetensors");
  o.lams[1].second = (root / "garbage.safetensors").string();
  EXPECT_MESSAGE(build(d, e, o), "LAM encoder 'pixel'", "garbage.safetensors");
  o = options();
  o.lams[1].second = (root / "no_lam.safetensors").string();
  EXPECT_MESSAGE(build(d, e, o), "LAM encoder 'pixel'", "no_lam.safetensors");

  // frame size unlike the encoders'
  {
    strata::Generator gen(3);
    save_frame_autoencoder((root / "ev16.safetensors").string(), FrameAutoencoder<float>(ev_config(16), gen));
  }
  EXPECT_MESSAGE(build(d, (root / "ev16.safetensors").string(), options()), "32x32", "16x16", "ev16.safetensors");
  save_lam(root / "lam16.safetensors", 9, 8, 16);
  o = options();
  o.lams[0].second = (root / "lam16.safetensors").string();
  EXPECT_MESSAGE(build(d, e, o), "LAM encoder 'geolam'", "lam16.safetensors", "16x16", "32x32");

  // names and k
  o = options();
  o.lams[1].first = "geolam";
  EXPECT_MESSAGE(build(d, e, o), "duplicate LAM name 'geolam'");
  o.lams[1].first = "";
  EXPECT_MESSAGE(build(d, e, o), "LAM name is empty");
  o.lams[1].first = "a.b";
  EXPECT_MESSAGE(build(d, e, o), "'a.b'", "letters");
  o = options();
  o.k = 0;
  EXPECT_MESSAGE(build(d, e, o), "k must be at least 1");

  // encoders with different code shapes
  save_lam(root / "lam_wide.safetensors", 9, 16);
  o = options();
  o.lams[1].second = (root / "lam_wide.safetensors").string();
  EXPECT_MESSAGE(build(d, e, o), "code shapes differ", "4x8", "4x16", "lam_wide.safetensors");

  // a robot episode whose file has no actions
  const fs::path broken = root / "broken";
  fs::create_directories(broken);
  fs::copy(data() / kManifestFile, broken / kManifestFile);
  for (int64_t i = 0; i < 4; ++i) fs::copy(data() / episode_file_name(i), broken / episode_file_name(i));
  {
    strata::io::SafetensorsFile f((data() / episode_file_name(2)).string());
    std::vector<strata::io::TensorEntry> entries;
    for (auto& en : f.entries())
      if (en.name != "actions") entries.push_back(std::move(en));
    strata::io::save_safetensors((broken / episode_file_name(2)).string(), entries, f.metadata());
  }
  EXPECT_MESSAGE(build(broken.string(), e, options()), "episode 2", "episode_00002.safetensors", "actions");

  // positive control: the same call with good input works
  EXPECT_EQ(FeatureCache::build(d, e, options()).hash(), cache->hash());
}

}  // namespace
