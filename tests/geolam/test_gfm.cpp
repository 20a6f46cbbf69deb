// The GFM stand-in: shapes and parameter counts, the frozen-not-detached
// gradient path (residual heads get gradient, the model none, and the
// gradient through the frozen deep propagator and decoder matches finite
// differences), weight files (bitwise round trip, every bad key named,
// converted weights without metadata), and pretraining on rendered frames.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <strata/strata.hpp>

#include "geolam_test_helpers.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/gfm/frame_source.hpp"
#include "geolam/gfm/geometric_model.hpp"
#include "geolam/gfm/gfm_io.hpp"
#include "geolam/gfm/pretrain.hpp"

using namespace geolam;
using strata::Tensor;
namespace fs = std::filesystem;

namespace {

using geolam::test::bitwise_equal;
using geolam::test::block_params;

fs::path gfm_temp_path(const std::string& name) { return geolam::test::temp_path("gfm", name); }

// A config small enough for finite differences and sub-second training.
GfmConfig micro_config() { return geolam::test::narrow_gfm_config(8, 4, 8); }

GfmConfig small_test_config() { return geolam::test::narrow_gfm_config(32, 8, 32); }


// Counted from the architecture description, independently of the module.
int64_t expected_params(const GfmConfig& c) {
  const int64_t C = c.width, D = c.decoder_width, P2 = c.patch_pixels(), N = c.tokens();
  int64_t n = C * 3 * P2 + C;                                        // patch_embed.proj
  n += N * C;                                                        // pos_embed
  n += 2 * c.level_blocks * block_params(C, c.mlp_ratio * C);       // levels.0, levels.1
  n += c.deep_blocks * block_params(C, c.mlp_ratio * C) + 2 * C;    // deep.blocks, deep.norm
  n += (C * C + C) + (C * P2 + P2);                                  // heads.depth
  n += (C * C + C) + (C * 3 * P2 + 3 * P2);                          // heads.normal
  n += 3 * (2 * C + C * D + D);                                      // decoder.inputs.{0,1,2}
  n += c.decoder_blocks * block_params(D, c.mlp_ratio * D) + 2 * D;  // decoder.blocks, decoder.norm
  n += D * 3 * P2 + 3 * P2;                                          // decoder.head
  return n;
}

double max_abs(const Tensor<float>& t) { return static_cast<double>(strata::max(strata::abs(t)).item()); }

}  // namespace

TEST(GfmConfig, PresetsJsonAndValidation) {
  GfmConfig tiny = gfm_preset("tiny"), small = gfm_preset("small");
  EXPECT_EQ(tiny.image_size, geolam::kFrameSize);
  EXPECT_EQ(tiny.tokens(), 64);  // an 8×8 grid whatever the frame size
  EXPECT_GT(small.width, tiny.width);
  GfmConfig back;
  from_json(nlohmann::json(small), back);
  EXPECT_EQ(back, small);
  // a partial JSON edits the config it is read into
  GfmConfig edited = tiny;
  from_json(nlohmann::json{{"deep_blocks", 3}}, edited);
  EXPECT_EQ(edited.deep_blocks, 3);
  EXPECT_EQ(edited.width, tiny.width);
  auto message = [](const nlohmann::json& j) {
    try {
      GfmConfig c;
      from_json(j, c);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message({{"widht", 64}}).find("widht"), std::string::npos);
  EXPECT_NE(message({{"patch_size", 7}}).find("patch_size"), std::string::npos);
  EXPECT_NE(message({{"num_heads", 5}}).find("num_heads"), std::string::npos);
  EXPECT_NE(message({{"width", "64"}}).find("width"), std::string::npos);
  EXPECT_THROW(gfm_preset("huge"), std::invalid_argument);
  GfmTrainOptions o;
  from_json(nlohmann::json{{"lr", 0.5}, {"steps", 7}}, o);
  EXPECT_EQ(o.steps, 7);
  EXPECT_DOUBLE_EQ(o.lr, 0.5);
  EXPECT_THROW(from_json(nlohmann::json{{"stpes", 7}}, o), std::invalid_argument);
  EXPECT_THROW(from_json(nlohmann::json{{"batch", 0}}, o), std::invalid_argument);
}

TEST(GfmPatches, PatchifyIsTheConvLayoutAndUnpatchifyInvertsIt) {
  Tensor<float> img = strata::arange<float>(2 * 3 * 8 * 8).reshape({2, 3, 8, 8});
  Tensor<float> tok = patchify(img, 4);
  ASSERT_EQ(tok.shape(), (strata::Shape{2, 4, 48}));
  // token 1 = patch row 0, column 1; feature (c, py, px) = pixel (c, py, 4 + px)
  EXPECT_EQ(tok(1, 1, 2 * 16 + 3 * 4 + 1), img(1, 2, 3, 5));
  EXPECT_EQ(tok(0, 2, 0), img(0, 0, 4, 0));  // token 2 = patch row 1, column 0
  EXPECT_TRUE(bitwise_equal(unpatchify(tok, 3, 2, 2, 4), img));
  EXPECT_THROW(patchify(img, 3), std::invalid_argument);
}

TEST(GeometricModel, TinyShapesNamesAndParameterCount) {
  GfmConfig c = gfm_preset("tiny");
  strata::Generator gen(3);
  GeometricModel<float> m(c, gen);
  EXPECT_EQ(m.num_parameters(), expected_params(c));
  std::vector<std::string> names;
  for (const auto& [n, p] : m.named_parameters()) names.push_back(n);
  for (const char* n : {"patch_embed.proj.weight", "pos_embed", "levels.0.blocks.0.attn.qkv.weight",
                        "levels.1.blocks.0.mlp.fc2.bias", "deep.blocks.1.norm2.weight", "deep.norm.bias",
                        "heads.depth.fc1.weight", "heads.normal.fc2.weight", "decoder.inputs.2.proj.weight",
                        "decoder.blocks.0.attn.proj.weight", "decoder.norm.weight", "decoder.head.bias"})
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
  const int64_t S = geolam::kFrameSize;
  Tensor<float> img = strata::rand<float>({1, 3, S, S}, gen);
  ShallowFeatures<float> f = m.shallow(img);
  EXPECT_EQ(f.f0.shape(), (strata::Shape{1, 64, 64}));
  EXPECT_EQ(f.f1.shape(), (strata::Shape{1, 64, 64}));
  EXPECT_GT(max_abs(strata::sub(f.f0, f.f1)), 1e-3);  // F1 is F0 after one more block
  Tensor<float> fd = m.deep(f.f1);
  Tensor<float> rgb = m.decode_rgb(f.f0, f.f1, fd), depth = m.depth(fd), nrm = m.normals(fd);
  EXPECT_EQ(rgb.shape(), (strata::Shape{1, 3, S, S}));
  EXPECT_EQ(depth.shape(), (strata::Shape{1, S, S}));
  EXPECT_EQ(nrm.shape(), (strata::Shape{1, 3, S, S}));
  EXPECT_GT(strata::min(rgb).item(), 0.0f);
  EXPECT_LT(strata::max(rgb).item(), 1.0f);
  EXPECT_GT(strata::min(depth).item(), 0.0f);
  Tensor<float> len = strata::sum(strata::mul(nrm, nrm), 1);
  EXPECT_NEAR(strata::min(len).item(), 1.0f, 1e-4);
  EXPECT_NEAR(strata::max(len).item(), 1.0f, 1e-4);
  EXPECT_TRUE(bitwise_equal(m.reconstruct(img), rgb));
  EXPECT_THROW(m.shallow(strata::rand<float>({1, 3, 32, 32}, gen)), std::invalid_argument);
  EXPECT_THROW(m.deep(strata::rand<float>({1, 63, 64}, gen)), std::invalid_argument);
  EXPECT_THROW(m.decode_rgb(f.f0, strata::cat(std::vector<Tensor<float>>{f.f1, f.f1}, 0), fd), std::invalid_argument);
  // u8 frames [B, H, W, 3] -> [B, 3, H, W] / 255
  Tensor<uint8_t> frames = strata::zeros<uint8_t>({1, 2, 2, 3});
  frames.set({0, 1, 0, 2}, 255);
  Tensor<float> im = to_images(frames);
  EXPECT_EQ(im.shape(), (strata::Shape{1, 3, 2, 2}));
  EXPECT_EQ(im(0, 2, 1, 0), 1.0f);
  EXPECT_EQ(strata::sum(im).item(), 1.0f);
}

// GeoLAM's pixel branch: F̂ℓ = Fℓ + hℓ(S), loss on decode_rgb(F̂0, F̂1, deep(F̂1)).
TEST(GeometricModel, FrozenModelTakesNoGradientButPassesItToBothResidualHeads) {
  GfmConfig c = small_test_config();
  strata::Generator gen(5);
  GeometricModel<float> m(c, gen);
  m.freeze();
  const int64_t d = 12;
  strata::nn::Linear<float> h0(d, c.width, gen), h1(d, c.width, gen);
  Tensor<float> img = strata::rand<float>({2, 3, 32, 32}, gen), target = strata::rand<float>({2, 3, 32, 32}, gen);
  Tensor<float> s = strata::randn<float>({2, c.tokens(), d}, gen);
  auto pixel_loss = [&] {
    ShallowFeatures<float> f = m.shallow(img);
    Tensor<float> f0 = strata::add(f.f0, h0(s)), f1 = strata::add(f.f1, h1(s));
    return strata::mse_loss(m.decode_rgb(f0, f1, m.deep(f1)), target);
  };
  ShallowFeatures<float> plain = m.shallow(img);  // sg(E_gfm(I)) for free: no graph is built
  EXPECT_FALSE(plain.f0.requires_grad());
  EXPECT_FALSE(plain.f1.requires_grad());
  pixel_loss().backward();
  ASSERT_TRUE(h0.weight.grad().defined());
  ASSERT_TRUE(h1.weight.grad().defined());
  EXPECT_GT(max_abs(h0.weight.grad()), 1e-7);
  EXPECT_GT(max_abs(h1.weight.grad()), 1e-7);
  for (const auto& [name, p] : m.named_parameters()) {
    EXPECT_FALSE(p.requires_grad()) << name;
    EXPECT_FALSE(p.grad().defined() && max_abs(p.grad()) > 0) << name << " received gradient";
  }
  // The same graph with the model unfrozen does reach its parameters (the
  // check above can fail).
  m.unfreeze();
  pixel_loss().backward();
  for (const auto& [name, p] : m.named_parameters()) {
    if (name == "patch_embed.proj.weight" || name == "decoder.head.weight") {
      ASSERT_TRUE(p.grad().defined()) << name;
      EXPECT_GT(max_abs(p.grad()), 0.0) << name;
    }
  }
}

// d loss / d F̂0 and d F̂1 through the frozen deep propagator and decoder,
// against central differences in double.
TEST(GeometricModel, GradientThroughFrozenDecoderMatchesFiniteDifferences) {
  GfmConfig c = micro_config();
  strata::Generator gen(7);
  GeometricModel<double> m(c, gen);
  m.freeze();
  Tensor<double> f0 = strata::randn<double>({1, c.tokens(), c.width}, gen);
  Tensor<double> f1 = strata::randn<double>({1, c.tokens(), c.width}, gen);
  auto r = strata::gradcheck(
      [&m](const std::vector<Tensor<double>>& in) { return m.decode_rgb(in[0], in[1], m.deep(in[1])); }, {f0, f1});
  EXPECT_TRUE(r) << r;
  for (const auto& [name, p] : m.named_parameters()) EXPECT_FALSE(p.grad().defined()) << name;
  // and the depth/normal heads, for completeness of the geometry path
  auto g = strata::gradcheck([&m](const std::vector<Tensor<double>>& in) { return m.normals(m.deep(in[0])); }, {f1});
  EXPECT_TRUE(g) << g;
}

TEST(GfmIo, SaveLoadRoundTripIsBitwiseAndFrozen) {
  GfmConfig c = small_test_config();
  strata::Generator gen(11);
  GeometricModel<float> m(c, gen);
  const auto path = gfm_temp_path("roundtrip.safetensors");
  save_geometric_model(path.string(), m, {{"note", "test"}});
  auto loaded = load_geometric_model(path.string());
  EXPECT_EQ(loaded->config(), c);
  EXPECT_TRUE(loaded->is_frozen());
  auto a = m.state_dict(), b = loaded->state_dict();
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(bitwise_equal(a[i].second, b[i].second)) << a[i].first;
    EXPECT_FALSE(b[i].second.requires_grad()) << b[i].first;
  }
  Tensor<float> img = strata::rand<float>({1, 3, 32, 32}, gen);
  EXPECT_TRUE(bitwise_equal(m.reconstruct(img), loaded->reconstruct(img)));
  strata::io::SafetensorsFile f(path.string());
  EXPECT_EQ(f.metadata().at("format"), "geolam-gfm");
  EXPECT_EQ(f.metadata().at("note"), "test");
  EXPECT_FALSE(fs::exists(path.string() + ".tmp-" + std::to_string(::getpid())));
  fs::remove(path);
}

TEST(GfmIo, BadFilesFailNamingTheKey) {
  GfmConfig c = micro_config();
  strata::Generator gen(13);
  GeometricModel<float> m(c, gen);
  const strata::io::Metadata meta{{kGfmConfigKey, nlohmann::json(c).dump()}};
  const auto path = gfm_temp_path("bad.safetensors");
  auto load_error = [&](const strata::nn::StateDict<float>& sd, const strata::io::Metadata& md) {
    strata::io::save_safetensors(path.string(), sd, md);
    try {
      load_geometric_model(path.string());
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("(loaded)");
  };
  const std::string key = "levels.1.blocks.0.attn.qkv.weight";
  auto without = m.state_dict();
  without.erase(std::find_if(without.begin(), without.end(), [&](const auto& kv) { return kv.first == key; }));
  std::string e = load_error(without, meta);
  EXPECT_NE(e.find("missing tensor '" + key + "'"), std::string::npos) << e;

  auto misshaped = m.state_dict();
  for (auto& kv : misshaped)
    if (kv.first == key) kv.second = strata::zeros<float>({kv.second.size(0), kv.second.size(1) + 1});
  e = load_error(misshaped, meta);
  EXPECT_NE(e.find(key), std::string::npos) << e;
  EXPECT_NE(e.find("shape"), std::string::npos) << e;

  auto extra = m.state_dict();
  extra.emplace_back("decoder.extra\x01", strata::zeros<float>({1}));
  e = load_error(extra, meta);
  EXPECT_NE(e.find("unexpected tensor 'decoder.extra\\x01'"), std::string::npos) << e;

  auto nan = m.state_dict();
  nan.back().second = strata::full<float>(nan.back().second.shape(), NAN);
  e = load_error(nan, meta);
  EXPECT_NE(e.find(nan.back().first), std::string::npos) << e;
  EXPECT_NE(e.find("non-finite"), std::string::npos) << e;

  e = load_error(m.state_dict(), {});
  EXPECT_NE(e.find(kGfmConfigKey), std::string::npos) << e;
  e = load_error(m.state_dict(), {{kGfmConfigKey, "{\"width\": 8,"}});
  EXPECT_NE(e.find("not valid JSON"), std::string::npos) << e;

  // a truncated file and a missing one are errors too
  strata::io::save_safetensors(path.string(), m.state_dict(), meta);
  fs::resize_file(path, fs::file_size(path) - 5);
  EXPECT_THROW(load_geometric_model(path.string()), strata::IoError);
  fs::remove(path);
  EXPECT_THROW(load_geometric_model(path.string()), strata::IoError);
}

// Converted weights: same names and shapes, another dtype, no config in the file.
TEST(GfmIo, ConvertedWeightsLoadWithAGivenConfig) {
  GfmConfig c = micro_config();
  strata::Generator gen(17);
  GeometricModel<double> source(c, gen);
  const auto path = gfm_temp_path("converted.safetensors");
  strata::io::save_safetensors(path.string(), source.state_dict());
  EXPECT_THROW(load_geometric_model(path.string()), std::runtime_error);
  GfmConfig other = c;
  other.width = 16;
  other.decoder_width = 16;
  try {
    load_geometric_model(path.string(), {.config = other});
    ADD_FAILURE() << "loaded F64 weights of width 8 into a model of width 16";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("tensor 'pos_embed' has shape [1,4,8]"), std::string::npos) << e.what();
  }
  auto m = load_geometric_model(path.string(), {.config = c, .freeze = false});
  EXPECT_FALSE(m->is_frozen());
  auto a = source.state_dict();
  auto b = m->state_dict();
  for (std::size_t i = 0; i < a.size(); ++i)
    EXPECT_TRUE(bitwise_equal(a[i].second.to<float>(), b[i].second)) << a[i].first;
  fs::remove(path);
}

TEST(GfmFrames, WorldBatchesArePureFunctionsOfSeedAndIndex) {
  WorldFrames world(16, 5, 0.5, 0.25);
  GfmBatch a = world.batch({0, 1, 2, 3}), b = world.batch({2, 3});
  EXPECT_TRUE(bitwise_equal(a.images.slice(0, 2, 4), b.images));
  EXPECT_TRUE(bitwise_equal(a.depth.slice(0, 2, 4), b.depth));
  EXPECT_FALSE(bitwise_equal(a.images.slice(0, 0, 1), a.images.slice(0, 1, 2)));
  EXPECT_FALSE(bitwise_equal(WorldFrames(16, 6, 0.5, 0.25).batch({0}).images, a.images.slice(0, 0, 1)));
  // the targets are the renderer's: depth = camera z where something was hit,
  // unit normals exactly there, zero elsewhere
  Frame f = render(world.scene(1), 16, 16);
  EXPECT_TRUE(bitwise_equal(a.depth.slice(0, 1, 2).reshape({16, 16}), f.depth));
  Tensor<float> len = strata::sum(strata::mul(a.normals, a.normals), 1);
  Tensor<float> mask = depth_mask(a.depth);
  EXPECT_LT(max_abs(strata::sub(len, mask)), 1e-4);
  // the mix draws every kind of scene
  int hands = 0, grippers = 0, plain = 0;
  for (int64_t i = 0; i < 24; ++i) {
    SceneState s = world.scene(i);
    bool hand = false, gripper = false;
    for (const Body& body : s.bodies) {
      hand = hand || body.role == BodyRole::Hand;
      gripper = gripper || body.role == BodyRole::Gripper;
    }
    hands += hand;
    grippers += gripper;
    plain += !hand && !gripper;
  }
  EXPECT_GT(hands, 0);
  EXPECT_GT(grippers, 0);
  EXPECT_GT(plain, 0);
}

// A dataset folder: a regenerable human clip, the same clip with a wrong seed
// in its metadata, and a video; only the first yields geometry.
TEST(GfmFrames, DatasetFramesRegenerateGeometryWhereTheyCan) {
  const fs::path dir = gfm_temp_path("dataset");
  fs::remove_all(dir);
  fs::create_directories(dir);
  HumanClipConfig cfg;
  cfg.frames = 6;
  cfg.min_segment_frames = 2;
  cfg.max_segment_frames = 3;
  HumanClip clip = make_human_clip(cfg, 21);
  Manifest manifest;
  manifest.width = manifest.height = 32;
  Episode good = to_episode(clip, 32, 32);
  Episode wrong_seed = good;
  wrong_seed.seed = 22;
  Episode video;
  video.kind = EpisodeKind::Video;
  video.frames = good.frames;
  int index = 0;
  for (const Episode* e : {&good, &wrong_seed, &video}) {
    const std::string file = episode_file_name(index++);
    save_episode((dir / file).string(), *e);
    manifest.episodes.push_back(manifest_entry(*e, file));
  }
  write_manifest(dir.string(), manifest);

  DatasetFrames data(dir.string(), 16);  // 32x32 frames box-filtered to the model's 16x16
  EXPECT_EQ(data.size(), 18);
  EXPECT_EQ(data.summary().with_geometry, 1);
  ASSERT_EQ(data.summary().notes.size(), 2u);
  EXPECT_NE(data.summary().notes[0].find("differs from the stored one"), std::string::npos) << data.summary().notes[0];
  GfmBatch b = data.batch({2, 8, 14});  // frame 2 of each episode
  // the same pixels in all three (the files hold the same frames)...
  EXPECT_TRUE(bitwise_equal(b.images.slice(0, 0, 1), b.images.slice(0, 2, 3)));
  // ...but geometry only for the regenerable one, and it is the renderer's at 16x16
  EXPECT_TRUE(bitwise_equal(b.depth.slice(0, 0, 1).reshape({16, 16}), render(clip.states[2], 16, 16).depth));
  EXPECT_EQ(max_abs(b.depth.slice(0, 1, 3)), 0.0);
  EXPECT_THROW(DatasetFrames(dir.string(), 24), std::invalid_argument);  // 32 is not a multiple of 24
  EXPECT_THROW(DatasetFrames((dir / "nope").string(), 16), std::exception);
  fs::remove_all(dir);
}

TEST(GfmPretrain, AFewStepsOnRenderedFramesLowerTheLoss) {
  GfmConfig c = micro_config();
  c.image_size = 16;
  c.width = c.decoder_width = 16;
  GfmBatch batch = WorldFrames(16, 3, 0.5, 0.25).batch({0, 1, 2, 3});
  ASSERT_EQ(batch.images.shape(), (strata::Shape{4, 3, 16, 16}));
  const double covered = static_cast<double>(strata::mean(depth_mask(batch.depth)).item());
  EXPECT_GT(covered, 0.3);  // the table fills much of the view...
  EXPECT_LT(covered, 1.0);  // ...and the background shows above it
  strata::Generator gen(19);
  GeometricModel<float> m(c, gen);
  GfmTrainOptions o;
  o.steps = 20;
  o.warmup = 2;
  o.lr = 5e-3;
  GfmPretrainer trainer(m, o);
  GfmPretrainer::Step first = trainer.step(batch), last = first;
  for (int i = 1; i < o.steps; ++i) last = trainer.step(batch);
  GfmLosses<float> after = gfm_losses(m, batch, o);
  EXPECT_LT(static_cast<double>(after.total.item()), 0.6 * first.loss) << "first " << first.loss;
  EXPECT_LT(after.depth, first.depth);
  EXPECT_LT(after.rgb, first.rgb);
  EXPECT_TRUE(std::isfinite(last.grad_norm));
}
