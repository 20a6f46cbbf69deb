// E_v, the world-action model's framewise autoencoder (stand-in for the video VAE).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <set>

#include "geolam_test_helpers.hpp"
#include "geolam/gfm/gfm_io.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/frame_autoencoder_train.hpp"

namespace {

using geolam::test::bitwise_equal;

using strata::Tensor;
namespace fs = std::filesystem;

fs::path ev_temp_path(const std::string& name) { return geolam::test::temp_path("ev", name); }

geolam::FrameAutoencoderConfig small_config() {
  geolam::FrameAutoencoderConfig c;
  c.image_size = 32;
  c.patch_size = 8;  // 4×4 tokens, as the default
  c.width = 16;
  c.num_heads = 2;
  c.mlp_ratio = 2;
  c.channels = 8;
  return c;
}

// Smooth images that differ per sample: something an autoencoder can learn quickly.
Tensor<float> images(int64_t b, int64_t s) {
  Tensor<float> x({b, 3, s, s});
  for (int64_t n = 0; n < b; ++n)
    for (int64_t c = 0; c < 3; ++c)
      for (int64_t i = 0; i < s; ++i)
        for (int64_t j = 0; j < s; ++j)
          x.data()[((n * 3 + c) * s + i) * s + j] =
              0.5f + 0.4f * std::sin(0.2f * static_cast<float>((n + 1) * i + (c + 1) * j));
  return x;
}

TEST(FrameAutoencoder, ShapesNamesAndRange) {
  strata::Generator gen(1);
  const geolam::FrameAutoencoder<float> ae(small_config(), gen);
  const Tensor<float> img = images(2, 32);
  const Tensor<float> tok = ae.encode(img);
  EXPECT_EQ(tok.shape(), strata::Shape({2, 16, 8}));
  const Tensor<float> rec = ae.decode(tok);
  EXPECT_EQ(rec.shape(), img.shape());
  for (int64_t i = 0; i < rec.numel(); ++i) {
    ASSERT_GT(rec.data()[i], 0.0f);
    ASSERT_LT(rec.data()[i], 1.0f);
  }
  std::set<std::string> names;
  for (const auto& [name, p] : ae.named_parameters()) names.insert(name);
  for (const char* want : {"encoder.embed.weight", "encoder.stage.blocks.0.attn.qkv.weight", "encoder.stage.norm.weight",
                           "encoder.out.weight", "decoder.embed.weight", "decoder.out.bias"})
    EXPECT_TRUE(names.count(want)) << want;
  EXPECT_THROW(ae.encode(images(1, 16)), std::invalid_argument);
  EXPECT_THROW(ae.decode(strata::zeros<float>({1, 16, 7})), std::invalid_argument);
}

TEST(FrameAutoencoder, EachFrameIsEncodedAlone) {
  strata::Generator gen(2);
  const geolam::FrameAutoencoder<float> ae(small_config(), gen);
  const Tensor<float> img = images(3, 32);
  const Tensor<float> all = ae.encode(img);
  const Tensor<float> one = ae.encode(img.slice(0, 1, 2).contiguous());
  for (int64_t i = 0; i < one.numel(); ++i) EXPECT_NEAR(all.data()[16 * 8 + i], one.data()[i], 1e-5f);
}

TEST(FrameAutoencoder, LearnsToReconstruct) {
  strata::Generator gen(3);
  geolam::FrameAutoencoder<float> ae(small_config(), gen);
  strata::optim::AdamW<float> opt(ae.parameters(), {.lr = 3e-3});
  const Tensor<float> img = images(4, 32);
  const double first = ae.reconstruction_loss(img).item();
  double last = first;
  for (int step = 0; step < 100; ++step) {
    opt.zero_grad();
    Tensor<float> loss = ae.reconstruction_loss(img);
    loss.backward();
    opt.step();
    last = loss.item();
  }
  // Below half the start, and well below the error of the best constant image (the pixel variance).
  double mean = 0, var = 0;
  for (int64_t i = 0; i < img.numel(); ++i) mean += img.data()[i];
  mean /= static_cast<double>(img.numel());
  for (int64_t i = 0; i < img.numel(); ++i) var += (img.data()[i] - mean) * (img.data()[i] - mean);
  var /= static_cast<double>(img.numel());
  EXPECT_LT(last, 0.5 * first) << "first " << first << ", last " << last;
  EXPECT_LT(last, 0.6 * var) << "variance " << var << ", last " << last;
}

TEST(FrameAutoencoder, ConfigJsonRoundTripAndErrors) {
  const geolam::FrameAutoencoderConfig c = small_config();
  nlohmann::json j = c;
  EXPECT_EQ(j.get<geolam::FrameAutoencoderConfig>(), c);
  j["colour"] = 1;
  EXPECT_THROW(j.get<geolam::FrameAutoencoderConfig>(), std::invalid_argument);
  geolam::FrameAutoencoderConfig bad = c;
  bad.patch_size = 5;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

// E_v's pretraining on rendered world frames generalizes: on frames it never
// saw, it beats the best constant image (the held-out frames' own per-pixel
// mean, an oracle no constant predictor can beat).
TEST(FrameAutoencoderTrain, ShortRunBeatsTheMeanImageOnHeldOutFrames) {
  geolam::FrameAutoencoderConfig c = small_config();
  c.width = 32;  // the smallest that beats the mean image within 80 steps
  c.channels = 16;
  strata::Generator gen(4);
  geolam::FrameAutoencoder<float> ae(c, gen);
  geolam::FrameAutoencoderTrainOptions o;
  o.steps = 80;
  o.batch = 8;
  o.lr = 5e-3;
  o.warmup = 5;
  o.seed = 5;
  int64_t calls = 0;
  double first = 0;
  const geolam::FrameAutoencoderStep last = geolam::pretrain_frame_autoencoder(ae, o, [&](const auto& s) {
    EXPECT_EQ(s.step, calls++);
    if (s.step == 0) first = s.loss;
  });
  EXPECT_EQ(calls, o.steps);
  EXPECT_EQ(last.step, o.steps - 1);
  EXPECT_LT(last.loss, first);

  geolam::FrameAutoencoderTrainOptions held = o;
  held.seed = 99;  // another stream of frames
  std::vector<int64_t> idx(16);
  for (int64_t i = 0; i < 16; ++i) idx[static_cast<std::size_t>(i)] = i;
  const Tensor<float> img = geolam::frame_autoencoder_frames(32, held).batch(idx).images;
  const int64_t n = img.size(0), per = img.numel() / n;
  double constant = 0;  // MSE of the per-pixel mean image
  for (int64_t k = 0; k < per; ++k) {
    double mean = 0, sq = 0;
    for (int64_t b = 0; b < n; ++b) mean += img.data()[b * per + k];
    mean /= static_cast<double>(n);
    for (int64_t b = 0; b < n; ++b) sq += (img.data()[b * per + k] - mean) * (img.data()[b * per + k] - mean);
    constant += sq;
  }
  constant /= static_cast<double>(img.numel());
  strata::NoGradGuard ng;
  const double loss = ae.reconstruction_loss(img).item();
  EXPECT_LT(loss, 0.8 * constant) << "held-out MSE " << loss << ", mean image " << constant;
}

TEST(FrameAutoencoderTrain, OptionsJsonRoundTripAndErrors) {
  geolam::FrameAutoencoderTrainOptions o;
  o.steps = 7;
  o.human_fraction = 0.5;
  nlohmann::json j = o;
  const auto back = j.get<geolam::FrameAutoencoderTrainOptions>();
  EXPECT_EQ(back.steps, 7);
  EXPECT_EQ(back.human_fraction, 0.5);
  EXPECT_THROW((nlohmann::json{{"stpes", 7}}.get<geolam::FrameAutoencoderTrainOptions>()), std::invalid_argument);
  EXPECT_THROW((nlohmann::json{{"batch", 0}}.get<geolam::FrameAutoencoderTrainOptions>()), std::invalid_argument);
  EXPECT_THROW((nlohmann::json{{"robot_fraction", 0.9}}.get<geolam::FrameAutoencoderTrainOptions>()),
               std::invalid_argument);
  strata::Generator gen(6);
  geolam::FrameAutoencoder<float> ae(small_config(), gen);
  o.lr = -1;
  EXPECT_THROW(geolam::pretrain_frame_autoencoder(ae, o), std::invalid_argument);
}

TEST(FrameAutoencoderIo, SaveLoadRoundTripIsBitwiseAndFrozen) {
  strata::Generator gen(7);
  const geolam::FrameAutoencoder<float> ae(small_config(), gen);
  const auto path = ev_temp_path("roundtrip.safetensors");
  geolam::save_frame_autoencoder(path.string(), ae, {{"note", "test"}, {"format", "overridden"}});
  const auto loaded = geolam::load_frame_autoencoder(path.string());
  EXPECT_EQ(loaded->config(), small_config());
  EXPECT_TRUE(loaded->is_frozen());
  const auto a = ae.state_dict(), b = loaded->state_dict();
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    EXPECT_TRUE(bitwise_equal(a[i].second, b[i].second)) << a[i].first;
  }
  const Tensor<float> img = images(2, 32);
  EXPECT_TRUE(bitwise_equal(ae.encode(img), loaded->encode(img)));
  strata::io::SafetensorsFile f(path.string());
  EXPECT_EQ(f.metadata().at("format"), "geolam-frame-autoencoder");  // the writer's keys win
  EXPECT_EQ(f.metadata().at("note"), "test");
  fs::remove(path);
}

TEST(FrameAutoencoderIo, BadFilesFailNamingTheProblem) {
  strata::Generator gen(8);
  const geolam::FrameAutoencoder<float> ae(small_config(), gen);
  const strata::io::Metadata meta{{"format", "geolam-frame-autoencoder"},
                                  {"format_version", "1"},
                                  {"frame_autoencoder_config", nlohmann::json(small_config()).dump()}};
  const auto path = ev_temp_path("bad.safetensors");
  auto load_error = [&](const strata::nn::StateDict<float>& sd, const strata::io::Metadata& md) {
    strata::io::save_safetensors(path.string(), sd, md);
    try {
      geolam::load_frame_autoencoder(path.string());
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("(loaded)");
  };
  EXPECT_EQ(load_error(ae.state_dict(), meta), "(loaded)");

  const std::string key = "encoder.out.weight";
  auto without = ae.state_dict();
  std::erase_if(without, [&](const auto& kv) { return kv.first == key; });
  std::string e = load_error(without, meta);
  EXPECT_NE(e.find("missing tensor '" + key + "'"), std::string::npos) << e;
  EXPECT_NE(e.find(path.string()), std::string::npos) << e;

  auto misshaped = ae.state_dict();
  for (auto& kv : misshaped)
    if (kv.first == key) kv.second = strata::zeros<float>({kv.second.size(0) + 1, kv.second.size(1)});
  e = load_error(misshaped, meta);
  EXPECT_NE(e.find("tensor '" + key + "' has shape [9,16]"), std::string::npos) << e;

  auto extra = ae.state_dict();
  extra.emplace_back("decoder.extra", strata::zeros<float>({1}));
  e = load_error(extra, meta);
  EXPECT_NE(e.find("unexpected tensor 'decoder.extra'"), std::string::npos) << e;

  auto nan = ae.state_dict();
  nan.front().second = strata::full<float>(nan.front().second.shape(), NAN);
  e = load_error(nan, meta);
  EXPECT_NE(e.find("'" + nan.front().first + "' holds a non-finite value"), std::string::npos) << e;

  // E_v files are F32 (a double tensor is another writer's file)
  std::vector<std::pair<std::string, Tensor<double>>> doubles;
  for (const auto& [name, t] : ae.state_dict()) doubles.emplace_back(name, t.to<double>());
  strata::io::save_safetensors(path.string(), doubles, meta);
  e = "(loaded)";
  try {
    geolam::load_frame_autoencoder(path.string());
  } catch (const std::exception& ex) {
    e = ex.what();
  }
  EXPECT_NE(e.find("stored as F32"), std::string::npos) << e;

  auto md = meta;
  md["format"] = "geolam-gfm";
  e = load_error(ae.state_dict(), md);
  EXPECT_NE(e.find("format is 'geolam-gfm', expected 'geolam-frame-autoencoder'"), std::string::npos) << e;
  md = meta;
  md["format_version"] = "2";
  EXPECT_NE(load_error(ae.state_dict(), md).find("format_version is '2'"), std::string::npos);
  md = meta;
  md.erase("frame_autoencoder_config");
  EXPECT_NE(load_error(ae.state_dict(), md).find("no 'frame_autoencoder_config' metadata"), std::string::npos);
  md["frame_autoencoder_config"] = "{\"width\": 16,";
  EXPECT_NE(load_error(ae.state_dict(), md).find("not valid JSON"), std::string::npos);
  md["frame_autoencoder_config"] = "{\"width\": 24}";  // a valid config of another architecture
  e = load_error(ae.state_dict(), md);
  EXPECT_NE(e.find("has shape"), std::string::npos) << e;

  // a GFM weights file is not an E_v file
  strata::Generator g2(9);
  geolam::GfmConfig gc;
  gc.image_size = 8;
  gc.patch_size = 4;
  gc.width = 8;
  gc.num_heads = 2;
  gc.mlp_ratio = 2;
  gc.level_blocks = 1;
  gc.deep_blocks = 1;
  gc.decoder_width = 8;
  gc.decoder_heads = 2;
  gc.decoder_blocks = 1;
  const geolam::GeometricModel<float> gfm(gc, g2);
  geolam::save_geometric_model(path.string(), gfm);
  e = "(loaded)";
  try {
    geolam::load_frame_autoencoder(path.string());
  } catch (const std::exception& ex) {
    e = ex.what();
  }
  EXPECT_NE(e.find("format is 'geolam-gfm'"), std::string::npos) << e;

  // truncated and missing files are I/O errors
  strata::io::save_safetensors(path.string(), ae.state_dict(), meta);
  fs::resize_file(path, fs::file_size(path) - 5);
  EXPECT_THROW(geolam::load_frame_autoencoder(path.string()), strata::IoError);
  fs::remove(path);
  EXPECT_THROW(geolam::load_frame_autoencoder(path.string()), strata::IoError);
}

}  // namespace
