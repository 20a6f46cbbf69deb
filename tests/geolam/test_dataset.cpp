// Episode files and dataset manifests: bitwise round trips of robot, human and
// video episodes, every way a file or a manifest can be wrong (each a clear
// EpisodeError), and the dataset reader's checks against its manifest.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <unistd.h>
#include <vector>

#include <strata/io/file.hpp>
#include <strata/io/safetensors.hpp>

#include "geolam/common/output_path.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/data/episode.hpp"
#include "geolam/data/manifest.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/world/human.hpp"
#include "geolam/world/robot.hpp"
#include "geolam_test_helpers.hpp"

namespace {

using geolam::test::TempDir;

namespace fs = std::filesystem;
using geolam::Episode;
using geolam::EpisodeError;
using geolam::EpisodeKind;
using strata::io::FileDtype;
using strata::io::TensorEntry;

// A short robot demonstration (cut at 12 steps) at 32x32.
const Episode& robot_episode() {
  static const Episode e = [] {
    geolam::RobotEpisodeConfig c;
    c.max_steps = 12;
    c.scene.task = 1;
    return geolam::to_episode(geolam::run_expert_episode(c, 17), 32, 32, {}, "test");
  }();
  return e;
}

template <class T>
bool same_bits(const strata::Tensor<T>& a, const strata::Tensor<T>& b) {
  if (a.defined() != b.defined()) return false;
  if (!a.defined()) return true;
  if (a.shape() != b.shape()) return false;
  const auto ca = a.contiguous(), cb = b.contiguous();
  return std::memcmp(ca.data(), cb.data(), static_cast<std::size_t>(ca.numel()) * sizeof(T)) == 0;
}

void expect_same(const Episode& a, const Episode& b) {
  EXPECT_EQ(a.kind, b.kind);
  EXPECT_TRUE(same_bits(a.frames, b.frames));
  EXPECT_TRUE(same_bits(a.actions, b.actions));
  EXPECT_TRUE(same_bits(a.proprio, b.proprio));
  EXPECT_TRUE(same_bits(a.task, b.task));
  EXPECT_TRUE(same_bits(a.phase, b.phase));
  EXPECT_TRUE(same_bits(a.hand_position, b.hand_position));
  EXPECT_TRUE(same_bits(a.hand_rotation, b.hand_rotation));
  EXPECT_TRUE(same_bits(a.camera_position, b.camera_position));
  EXPECT_TRUE(same_bits(a.camera_rotation, b.camera_rotation));
  EXPECT_TRUE(same_bits(a.motion_class, b.motion_class));
  EXPECT_EQ(a.fps, b.fps);
  EXPECT_EQ(a.generator, b.generator);
  EXPECT_EQ(a.seed, b.seed);
  EXPECT_EQ(a.config, b.config);
  EXPECT_EQ(a.domain, b.domain);
  EXPECT_EQ(a.source, b.source);
}

// The robot episode's tensors as writer entries, with one changed by `edit`.
std::string robot_bytes_with(const std::function<void(std::vector<TensorEntry>&, strata::io::Metadata&)>& edit) {
  const Episode& e = robot_episode();
  std::vector<TensorEntry> entries{TensorEntry::from("frames", e.frames), TensorEntry::from("actions", e.actions),
                                   TensorEntry::from("proprio", e.proprio), TensorEntry::from("task", e.task),
                                   TensorEntry::from("phase", e.phase)};
  strata::io::Metadata meta{{"kind", "robot"}, {"fps", "10.0"}, {"seed", "17"}};
  edit(entries, meta);
  return strata::io::serialize_safetensors(entries, meta);
}

void replace(std::vector<TensorEntry>& entries, TensorEntry e) {
  for (auto& x : entries)
    if (x.name == e.name) x = std::move(e);
}
void drop(std::vector<TensorEntry>& entries, const std::string& name) {
  std::erase_if(entries, [&](const TensorEntry& x) { return x.name == name; });
}

// parse_episode(bytes) must fail with a message containing `needle`.
void expect_rejected(const std::string& bytes, const std::string& needle) {
  try {
    geolam::parse_episode(bytes, "bad.safetensors");
    ADD_FAILURE() << "accepted; expected an error containing: " << needle;
  } catch (const EpisodeError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find(needle), std::string::npos) << msg;
    EXPECT_NE(msg.find("bad.safetensors"), std::string::npos) << msg;  // names the file
  }
}

// ---------------------------------------------------------------- round trips

TEST(EpisodeFile, RobotEpisodeRoundTripsBitwise) {
  TempDir dir("dataset");
  const Episode& e = robot_episode();
  ASSERT_EQ(e.num_frames(), 12);
  EXPECT_EQ(e.frames.shape(), strata::Shape({12, 32, 32, 3}));
  EXPECT_EQ(e.task_id(), 1);
  EXPECT_EQ(e.domain, "id");
  EXPECT_EQ(e.fps, 10.0);
  const std::string path = dir.file("episode_00000.safetensors");
  geolam::save_episode(path, e);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  const Episode back = geolam::load_episode(path);
  expect_same(e, back);
  // Saving what was loaded writes the same bytes.
  EXPECT_EQ(geolam::serialize_episode(back), strata::io::read_file(path));
  // The config in the metadata regenerates the episode's states.
  const auto config = back.config.get<geolam::RobotEpisodeConfig>();
  const auto again = geolam::run_expert_episode(config, *back.seed);
  EXPECT_TRUE(same_bits(geolam::to_episode(again, 32, 32, {}, "test").frames, back.frames));
}

TEST(EpisodeFile, HumanClipRoundTripsBitwise) {
  TempDir dir("dataset");
  geolam::HumanClipConfig c;
  c.frames = 4;
  const geolam::HumanClip clip = geolam::make_human_clip(c, 5);
  const Episode e = geolam::to_episode(clip, 32, 32);
  EXPECT_EQ(e.kind, EpisodeKind::Human);
  EXPECT_EQ(e.hand_rotation.shape(), strata::Shape({4, 3, 3}));
  EXPECT_FLOAT_EQ(e.hand_position.data()[3 * 2 + 1], static_cast<float>(clip.record.hand_position[2].y()));
  EXPECT_FLOAT_EQ(e.camera_rotation.data()[9 * 3 + 1 * 3 + 2], static_cast<float>(clip.record.camera_rotation[3](1, 2)));
  const std::string path = dir.file("episode_00001.safetensors");
  geolam::save_episode(path, e);
  const Episode back = geolam::load_episode(path);
  expect_same(e, back);
  EXPECT_EQ(back.config.get<geolam::HumanClipConfig>(), c);
}

TEST(EpisodeFile, AVideoEpisodeIsFramesOnly) {
  TempDir dir("dataset");
  Episode v;
  v.kind = EpisodeKind::Video;
  v.frames = strata::Tensor<uint8_t>(strata::Shape{3, 4, 5, 3});
  for (int64_t i = 0; i < v.frames.numel(); ++i) v.frames.data()[i] = static_cast<uint8_t>(i * 7);
  v.fps = 29.97;
  v.source = "clips/kitchen.mp4";
  geolam::save_episode(dir.file("v.safetensors"), v);
  const Episode back = geolam::load_episode(dir.file("v.safetensors"));
  expect_same(v, back);
  EXPECT_FALSE(back.seed.has_value());
  EXPECT_TRUE(back.config.is_null());
  // A video episode carries no robot or human arrays.
  Episode mixed = v;
  mixed.actions = robot_episode().actions;
  EXPECT_THROW(geolam::save_episode(dir.file("mixed.safetensors"), mixed), EpisodeError);
}

// ---------------------------------------------------------------- rejected files

TEST(EpisodeFile, RejectsMissingWrongTypedAndMisshapenTensors) {
  expect_rejected(robot_bytes_with([](auto& en, auto&) { drop(en, "phase"); }), "needs 'phase' (I64 [12])");
  expect_rejected(robot_bytes_with([](auto& en, auto&) { drop(en, "frames"); }), "no tensor 'frames'");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    replace(en, TensorEntry::from("actions", robot_episode().actions.to<double>()));
                  }),
                  "tensor 'actions' is F64, expected F32");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    replace(en, TensorEntry::from("actions", robot_episode().actions.slice(1, 0, 3).contiguous()));
                  }),
                  "'actions' must be F32 [12,4] for 12 frames, got [12,3]");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    replace(en, TensorEntry::from("proprio", robot_episode().proprio.slice(0, 0, 11).contiguous()));
                  }),
                  "'proprio' must be F32 [12,4]");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    replace(en, TensorEntry::from("frames", robot_episode().frames.reshape({12, 32, 96})));
                  }),
                  "'frames' must be U8 [T, H, W, 3]");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    en.push_back(TensorEntry::from("depth", strata::Tensor<float>(strata::Shape{12, 32, 32})));
                  }),
                  "unexpected tensor 'depth'");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    en.push_back(TensorEntry::from("motion_class", robot_episode().phase));
                  }),
                  "unexpected tensor 'motion_class'");
}

TEST(EpisodeFile, RejectsBadValuesAndMetadata) {
  auto with_phase = [](int64_t code) {
    return robot_bytes_with([code](auto& en, auto&) {
      strata::Tensor<int64_t> p = robot_episode().phase.clone();
      p.data()[3] = code;
      replace(en, TensorEntry::from("phase", p));
    });
  };
  expect_rejected(with_phase(7), "'phase' holds a code outside [0, 7)");
  expect_rejected(with_phase(-1), "'phase' holds a code outside");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    strata::Tensor<int64_t> t(strata::Shape{1});
                    t.data()[0] = 2;
                    replace(en, TensorEntry::from("task", t));
                  }),
                  "'task' must be 0 or 1, got 2");
  expect_rejected(robot_bytes_with([](auto& en, auto&) {
                    strata::Tensor<float> a = robot_episode().actions.clone();
                    a.data()[5] = NAN;
                    replace(en, TensorEntry::from("actions", a));
                  }),
                  "'actions' holds a non-finite value");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m.erase("kind"); }), "no \"kind\"");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["kind"] = "alien"; }), "got \"alien\"");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["fps"] = "ten"; }), "\"fps\" is not a number");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["fps"] = "-5"; }), "fps must be a positive number");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["seed"] = "-1"; }), "\"seed\" is not a decimal");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["seed"] = "18446744073709551616"; }), "\"seed\"");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["config"] = "{oops"; }), "\"config\" is not valid JSON");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["domain"] = "lab"; }), "domain must be");
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["colour"] = "red"; }), "unknown metadata key \"colour\"");
  // A human file is checked against the human schema.
  expect_rejected(robot_bytes_with([](auto&, auto& m) { m["kind"] = "human"; }), "unexpected tensor 'actions'");
}

TEST(EpisodeFile, RejectsCorruptAndTruncatedFiles) {
  TempDir dir("dataset");
  const std::string good = geolam::serialize_episode(robot_episode());
  expect_rejected(good.substr(0, good.size() - 100), "truncated?");
  expect_rejected(good.substr(0, 5), "shorter than the 8-byte header length");
  expect_rejected(std::string(64, '\x7f'), "header length");
  std::string garbled = good;
  garbled[8] = '#';  // the header's opening brace
  expect_rejected(garbled, "not valid JSON");
  // The same through a file, and a file that is not there.
  strata::io::write_file(dir.file("cut.safetensors"), good.substr(0, good.size() / 2));
  try {
    geolam::load_episode(dir.file("cut.safetensors"));
    ADD_FAILURE() << "accepted a truncated file";
  } catch (const EpisodeError& err) {
    EXPECT_NE(std::string(err.what()).find("cut.safetensors"), std::string::npos) << err.what();
  }
  EXPECT_THROW(geolam::load_episode(dir.file("missing.safetensors")), EpisodeError);
}

TEST(EpisodeFile, SaveRefusesAnInvalidEpisodeAndWritesNothing) {
  TempDir dir("dataset");
  Episode e = robot_episode();
  e.phase = e.phase.slice(0, 0, 5).contiguous();
  EXPECT_THROW(geolam::save_episode(dir.file("x.safetensors"), e), EpisodeError);
  EXPECT_FALSE(fs::exists(dir.file("x.safetensors")));
  EXPECT_FALSE(fs::exists(dir.file("x.safetensors.tmp")));
}

// ---------------------------------------------------------------- manifest and dataset

geolam::Manifest small_manifest(const Episode& robot) {
  geolam::Manifest m;
  m.width = m.height = 32;
  m.generator = "test";
  m.episodes.push_back(geolam::manifest_entry(robot, geolam::episode_file_name(0)));
  geolam::ManifestEntry v;
  v.file = geolam::episode_file_name(1);
  v.kind = EpisodeKind::Video;
  v.frames = 300;
  v.fps = 29.97;
  v.source = "a.mp4";
  m.episodes.push_back(v);
  return m;
}

TEST(Manifest, RoundTrips) {
  TempDir dir("dataset");
  const geolam::Manifest m = small_manifest(robot_episode());
  EXPECT_EQ(m.episodes[0].file, "episode_00000.safetensors");
  EXPECT_EQ(m.episodes[0].task, 1);
  EXPECT_EQ(m.episodes[0].frames, 12);
  EXPECT_EQ(m.episodes[0].seed, std::optional<uint64_t>(17));
  geolam::write_manifest(dir.str(), m);
  EXPECT_EQ(geolam::read_manifest(dir.str()), m);
  const auto j = nlohmann::json::parse(strata::io::read_file(dir.file("manifest.json")));
  EXPECT_EQ(j.at("format"), "geolam-dataset");
  EXPECT_EQ(j.at("version"), 1);
  EXPECT_EQ(j.at("episodes")[0].at("kind"), "robot");
  EXPECT_FALSE(j.at("episodes")[1].contains("task"));
}

TEST(Manifest, RejectsWhatIsNotAVersionOneManifest) {
  const auto good = nlohmann::json::parse(geolam::manifest_to_json(small_manifest(robot_episode())).dump());
  ASSERT_NO_THROW(geolam::manifest_from_json(good));
  auto expect_bad = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& needle) {
    nlohmann::json j = good;
    edit(j);
    try {
      geolam::manifest_from_json(j);
      ADD_FAILURE() << "accepted: " << j.dump();
    } catch (const EpisodeError& err) {
      EXPECT_NE(std::string(err.what()).find(needle), std::string::npos) << err.what();
    }
  };
  expect_bad([](auto& j) { j["format"] = "other"; }, "\"format\" must be \"geolam-dataset\"");
  expect_bad([](auto& j) { j["version"] = 2; }, "unsupported \"version\" 2");
  expect_bad([](auto& j) { j["width"] = 0; }, "\"width\" must be a positive integer");
  expect_bad([](auto& j) { j["height"] = "64"; }, "\"height\" must be a positive integer");
  expect_bad([](auto& j) { j["extra"] = 1; }, "unknown key \"extra\"");
  expect_bad([](auto& j) { j["episodes"][0]["file"] = "../escape.safetensors"; }, "plain *.safetensors name");
  expect_bad([](auto& j) { j["episodes"][0]["file"] = "episode.npy"; }, "plain *.safetensors name");
  expect_bad([](auto& j) { j["episodes"][1]["file"] = j["episodes"][0]["file"]; }, "listed twice");
  expect_bad([](auto& j) { j["episodes"][0].erase("task"); }, "episodes[0]: a robot episode needs \"task\"");
  expect_bad([](auto& j) { j["episodes"][1]["task"] = 0; }, "only robot episodes have a \"task\"");
  expect_bad([](auto& j) { j["episodes"][0]["frames"] = -3; }, "\"frames\" must be a positive integer");
  expect_bad([](auto& j) { j["episodes"][0]["seed"] = -3; }, "\"seed\" must be a non-negative integer");
  expect_bad([](auto& j) { j["episodes"][0]["kind"] = "alien"; }, "episodes[0]");
  expect_bad([](auto& j) { j["episodes"][1].erase("fps"); }, "\"fps\" is missing");
}

TEST(Manifest, ReadingAFolderWithoutOneSaysSo) {
  TempDir dir("dataset");
  EXPECT_THROW(geolam::read_manifest(dir.str()), EpisodeError);
  strata::io::write_file(dir.file("manifest.json"), std::string("{\"format\": "));
  try {
    geolam::read_manifest(dir.str());
    ADD_FAILURE() << "accepted broken JSON";
  } catch (const EpisodeError& err) {
    EXPECT_NE(std::string(err.what()).find("not valid JSON"), std::string::npos) << err.what();
  }
}

TEST(Dataset, LoadsEpisodesAndChecksThemAgainstTheManifest) {
  TempDir dir("dataset");
  const Episode& robot = robot_episode();
  geolam::save_episode(dir.file(geolam::episode_file_name(0)), robot);
  geolam::Manifest m;
  m.width = m.height = 32;
  m.episodes.push_back(geolam::manifest_entry(robot, geolam::episode_file_name(0)));
  geolam::write_manifest(dir.str(), m);
  const geolam::Dataset data(dir.str());
  ASSERT_EQ(data.size(), 1);
  expect_same(data.load(0), robot);
  EXPECT_THROW(data.load(1), EpisodeError);

  m.episodes[0].frames = 13;  // the file has 12
  geolam::write_manifest(dir.str(), m);
  try {
    geolam::Dataset(dir.str()).load(0);
    ADD_FAILURE() << "accepted a frame-count mismatch";
  } catch (const EpisodeError& err) {
    EXPECT_NE(std::string(err.what()).find("has frames 12 but the manifest says 13"), std::string::npos)
        << err.what();
  }
  m.episodes[0].frames = 12;
  m.width = 64;
  geolam::write_manifest(dir.str(), m);
  EXPECT_THROW(geolam::Dataset(dir.str()).load(0), EpisodeError);
}

TEST(Dataset, IntervalLabelsFromAFileMatchTheSimulator) {
  geolam::RobotEpisodeConfig c;
  const auto ep = geolam::run_expert_episode(c, 8);
  const Episode e = geolam::to_episode(ep, 8, 8);  // frames are not read here: tiny
  for (int64_t t : {0, 10, 30})
    for (int64_t k : {1, 5, 9}) {
      const auto exact = geolam::robot_interval_label(ep, t, k);
      const auto from_file = geolam::robot_interval_label(e, t, k);
      EXPECT_NEAR((exact.displacement - from_file.displacement).norm(), 0.0, 1e-6);  // float proprio
      EXPECT_NEAR(exact.gripper_change, from_file.gripper_change, 1e-6);
      EXPECT_EQ(exact.motion, from_file.motion);
    }
  EXPECT_THROW(geolam::robot_interval_label(e, e.num_frames() - 1, 1), EpisodeError);
  // Actions in the file are the commanded ones, rows leading frame t to t+1.
  EXPECT_FLOAT_EQ(e.actions.data()[4 * 3 + 0], static_cast<float>(ep.actions[3].delta.x()));
  EXPECT_FLOAT_EQ(e.actions.data()[4 * 3 + 3], static_cast<float>(ep.actions[3].gripper));
  EXPECT_EQ(e.phase.data()[0], static_cast<int64_t>(geolam::RobotPhase::Reach));
}

// An output file is checked before any work: its folder exists, and it is not a folder.
TEST(OutputPath, RefusesAMissingFolderAndAFolderBeforeAnyWork) {
  const TempDir dir("output_path");
  auto error_of = [](const std::string& p) {
    try {
      geolam::check_output_file(p, "--out");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(error_of((dir.path() / "w.safetensors").string()), "");
  EXPECT_NE(error_of((dir.path() / "missing" / "w.safetensors").string()).find("does not exist"), std::string::npos);
  EXPECT_NE(error_of(dir.path().string()).find("is a folder"), std::string::npos);
  EXPECT_NE(error_of("").find("empty"), std::string::npos);
}

// ------------------------------------------------------------------ folder integrity


// A one-episode dataset written the way the tools write one: staged, then published.
std::string write_small_dataset(const TempDir& dir, const std::string& name) {
  strata::io::StagedFolder folder = geolam::stage_dataset_folder(dir.file(name), false, "--out");
  geolam::HumanClipConfig c;
  c.frames = 4;
  const Episode e = geolam::to_episode(geolam::make_human_clip(c, 3), 16, 16);
  geolam::save_episode((folder.path() / geolam::episode_file_name(0)).string(), e);
  geolam::Manifest m;
  m.width = m.height = 16;
  m.episodes.push_back(geolam::manifest_entry(e, geolam::episode_file_name(0)));
  geolam::write_manifest(folder.path().string(), m);
  EXPECT_FALSE(std::filesystem::exists(dir.file(name))) << "nothing published before commit";
  folder.commit();
  return dir.file(name);
}

template <class E, class F>
std::string folder_error(F f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected an error";
  return "";
}

TEST(DatasetFolder, TheManifestCarriesItsDigestAndAFolderWithoutOneIsNamed) {
  TempDir dir("dataset");
  const std::string data = write_small_dataset(dir, "world");
  EXPECT_EQ(geolam::Dataset(data).size(), 1);
  const std::string manifest = (std::filesystem::path(data) / geolam::kManifestFile).string();
  std::string text = strata::io::read_file(manifest);
  ASSERT_NE(text.find("\"strata.crc32c\""), std::string::npos);
  const std::size_t at = text.find("\"frames\": 4");
  ASSERT_NE(at, std::string::npos);
  text[at + 10] = '5';  // a manifest that still parses, and lies about the episode
  strata::io::write_file(manifest, text);
  const std::string flipped = folder_error<EpisodeError>([&] { geolam::Dataset d(data); });
  EXPECT_NE(flipped.find(manifest), std::string::npos) << flipped;
  EXPECT_NE(flipped.find("checksum"), std::string::npos) << flipped;
  std::filesystem::remove(manifest);
  const std::string missing = folder_error<EpisodeError>([&] { geolam::Dataset d(data); });
  EXPECT_NE(missing.find("has no manifest.json"), std::string::npos) << missing;
}

TEST(DatasetFolder, ForceReplacesADatasetAndNothingElse) {
  TempDir dir("dataset");
  const std::string data = write_small_dataset(dir, "world");
  EXPECT_NE(folder_error<EpisodeError>([&] { geolam::stage_dataset_folder(data, false, "--out"); }).find("is not empty"),
            std::string::npos);
  std::filesystem::create_directories(dir.file("notes"));
  strata::io::write_file(dir.file("notes/todo.txt"), "mine");
  EXPECT_NE(folder_error<EpisodeError>([&] { geolam::stage_dataset_folder(dir.file("notes"), true, "--out"); })
                .find("holds no dataset"),
            std::string::npos);
  {
    strata::io::StagedFolder again = geolam::stage_dataset_folder(data, true, "--out");
    strata::io::write_file((again.path() / "marker").string(), "new");
    again.commit();
  }
  EXPECT_TRUE(std::filesystem::exists(dir.file("world/marker")));
  EXPECT_FALSE(std::filesystem::exists(dir.file("world/manifest.json"))) << "replaced whole, not merged";
  EXPECT_TRUE(std::filesystem::exists(dir.file("notes/todo.txt")));
}

// 100 single-bit flips of each kind of file a dataset folder holds, each
// refused by its reader with a message naming the file.
TEST(DatasetFolder, EveryBitFlipOfAnEpisodeManifestOrIndexIsRefused) {
  TempDir dir("dataset");
  const std::string data = write_small_dataset(dir, "world");
  const std::string episode = (std::filesystem::path(data) / geolam::episode_file_name(0)).string();
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(episode, 100, [](const std::string& p) { geolam::load_episode(p); }),
            100);
  const std::string manifest = (std::filesystem::path(data) / geolam::kManifestFile).string();
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(manifest, 100, [&](const std::string&) { geolam::Dataset d(data); }),
            100);
  geolam::write_folder_index(data, geolam::kTeacherIndexFile, geolam::kTeacherIndexFormat,
                             {{{"file", geolam::episode_file_name(0)}, {"clips", 4}}}, {{"dataset", data}});
  const std::string index = (std::filesystem::path(data) / geolam::kTeacherIndexFile).string();
  EXPECT_EQ(geolam::test::expect_bit_flips_refused(index, 100,
                                                   [&](const std::string&) { geolam::teacher_folder_files(data); }),
            100);
}

TEST(FolderIndex, ReadersTakeTheListedFilesAndRefuseIncompleteFolders) {
  TempDir dir("dataset");
  const std::string folder = dir.file("teacher");
  std::filesystem::create_directories(folder);
  strata::io::write_file(dir.file("teacher/teacher_00001.safetensors"), "b");
  strata::io::write_file(dir.file("teacher/teacher_00000.safetensors"), "a");
  strata::io::write_file(dir.file("teacher/stray.safetensors"), "not listed");
  const std::string none = folder_error<std::runtime_error>([&] { geolam::teacher_folder_files(folder); });
  EXPECT_NE(none.find("has no teacher.json"), std::string::npos) << none;
  const nlohmann::json files = {{{"file", "teacher_00001.safetensors"}}, {{"file", "teacher_00000.safetensors"}}};
  geolam::write_folder_index(folder, geolam::kTeacherIndexFile, geolam::kTeacherIndexFormat, files, {{"seed", 2}});
  EXPECT_EQ(geolam::teacher_folder_files(folder),
            (std::vector<std::string>{dir.file("teacher/teacher_00001.safetensors"),
                                      dir.file("teacher/teacher_00000.safetensors")}))
      << "the index's files in its order; the stray file is not one of them";
  EXPECT_NE(folder_error<std::runtime_error>([&] {
              geolam::read_folder_index(folder, "tokens.json", "geolam-tokens-index", "geolam_tokenizer");
            }).find("has no tokens.json"),
            std::string::npos);
  std::filesystem::remove(dir.file("teacher/teacher_00000.safetensors"));
  EXPECT_NE(folder_error<std::runtime_error>([&] { geolam::teacher_folder_files(folder); }).find("missing"),
            std::string::npos);
  geolam::write_folder_index(folder, geolam::kTeacherIndexFile, geolam::kTeacherIndexFormat,
                             {{{"file", "../world/manifest.json"}}});
  EXPECT_NE(folder_error<std::runtime_error>([&] { geolam::teacher_folder_files(folder); }).find("plain file name"),
            std::string::npos);
  geolam::write_folder_index(folder, geolam::kTeacherIndexFile, "geolam-tokens-index", files);
  EXPECT_NE(folder_error<std::runtime_error>([&] { geolam::teacher_folder_files(folder); }).find("format"),
            std::string::npos);
}

}  // namespace
