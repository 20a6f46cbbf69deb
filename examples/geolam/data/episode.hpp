#pragma once
// One episode per safetensors file (episode_00000.safetensors, ...):
//
//   every kind   frames           U8  [T, H, W, 3]
//   robot        actions          F32 [T, 4]     end-effector delta xyz (world, metres), gripper command
//                                                in [0,1] (1 = open); row t leads from frame t to t+1
//                proprio          F32 [T, 4]     end-effector xyz (world), gripper opening in [0,1]
//                task             I64 [1]        0: bowl onto plate, 1: bowl beside plate
//                phase            I64 [T]        robot RobotPhase in progress (robot.hpp)
//   human        hand_position    F32 [T, 3]     world
//                hand_rotation    F32 [T, 3, 3]  hand -> world
//                camera_position  F32 [T, 3]     world
//                camera_rotation  F32 [T, 3, 3]  camera -> world
//                motion_class     I64 [T]        HumanMotion (human_motion.hpp)
//   video        (frames only)
//
// Metadata (strings): kind = human|robot|video, fps, and when known generator,
// seed (decimal u64), config (JSON), domain (id|ood), source (a video's path).
// A generated episode is a function of (config, seed): the teacher regenerates
// its scene states from those two, never from pixels.
//
// save_episode and load_episode both validate: a file that is not what this
// comment says is an EpisodeError naming the file and what is wrong (the bytes
// themselves are parsed by strata::io, which treats them all as hostile).
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include <strata/core/error.hpp>
#include <strata/ops/tensor_ops.hpp>
#include <strata/io/file.hpp>
#include <strata/io/safetensors.hpp>
#include <strata/io/temp_file.hpp>

#include "../world/human_motion.hpp"
#include "../world/robot.hpp"

namespace geolam {

class EpisodeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class EpisodeKind : int { Human, Robot, Video };
const char* to_string(EpisodeKind k);
EpisodeKind episode_kind_from_string(const std::string& s);  // "human" | "robot" | "video"

struct Episode {
  EpisodeKind kind = EpisodeKind::Video;
  strata::Tensor<uint8_t> frames;  // [T, H, W, 3]
  // robot
  strata::Tensor<float> actions, proprio;  // [T, 4]
  strata::Tensor<int64_t> task;            // [1]
  strata::Tensor<int64_t> phase;           // [T]
  // human (the evaluation record)
  strata::Tensor<float> hand_position, camera_position;  // [T, 3]
  strata::Tensor<float> hand_rotation, camera_rotation;  // [T, 3, 3]
  strata::Tensor<int64_t> motion_class;                  // [T]
  // metadata
  double fps = 10.0;
  std::string generator;
  std::optional<uint64_t> seed;
  nlohmann::json config;  // null when absent
  std::string domain;     // "id", "ood" or empty
  std::string source;     // empty unless made from a video

  int64_t num_frames() const { return frames.defined() && frames.ndim() == 4 ? frames.shape()[0] : 0; }
  int64_t height() const { return frames.defined() && frames.ndim() == 4 ? frames.shape()[1] : 0; }
  int64_t width() const { return frames.defined() && frames.ndim() == 4 ? frames.shape()[2] : 0; }
  int task_id() const { return task.defined() && task.numel() == 1 ? static_cast<int>(task.data()[0]) : -1; }
};

// Throws EpisodeError ("<where>: ...") unless `e` holds exactly the tensors of its kind with
// the shapes and values above.
void validate_episode(const Episode& e, const std::string& where = "episode");

// Writes to a temporary file beside `path` and renames it, so a crash never
// leaves a half-written episode under the final name.
void save_episode(const std::string& path, const Episode& e);
Episode load_episode(const std::string& path);
// The episode from bytes in memory (tests and fuzzing); `name` labels errors.
Episode parse_episode(std::string bytes, const std::string& name = "<memory>");

// The file's bytes exactly as save_episode writes them.
std::string serialize_episode(const Episode& e);

// ---------------------------------------------------------------- inline definitions

inline const char* to_string(EpisodeKind k) {
  switch (k) {
    case EpisodeKind::Human: return "human";
    case EpisodeKind::Robot: return "robot";
    case EpisodeKind::Video: return "video";
  }
  return "?";
}

inline EpisodeKind episode_kind_from_string(const std::string& s) {
  for (EpisodeKind k : {EpisodeKind::Human, EpisodeKind::Robot, EpisodeKind::Video})
    if (s == to_string(k)) return k;
  throw EpisodeError("episode kind: expected human, robot or video, got \"" + s + "\"");
}

namespace episode_detail {

using strata::io::FileDtype;

// One tensor of the schema: name, dtype, shape (-1 stands for T) and the
// Episode member that holds it (exactly one of f32, i64 is set).
struct Field {
  const char* name;
  FileDtype dtype;
  std::vector<int64_t> shape;
  strata::Tensor<float> Episode::*f32 = nullptr;
  strata::Tensor<int64_t> Episode::*i64 = nullptr;
};

inline std::vector<Field> fields_of(EpisodeKind k) {
  using F = FileDtype;
  switch (k) {
    case EpisodeKind::Robot:
      return {{"actions", F::f32, {-1, 4}, &Episode::actions, nullptr},
              {"proprio", F::f32, {-1, 4}, &Episode::proprio, nullptr},
              {"task", F::i64, {1}, nullptr, &Episode::task},
              {"phase", F::i64, {-1}, nullptr, &Episode::phase}};
    case EpisodeKind::Human:
      return {{"hand_position", F::f32, {-1, 3}, &Episode::hand_position, nullptr},
              {"hand_rotation", F::f32, {-1, 3, 3}, &Episode::hand_rotation, nullptr},
              {"camera_position", F::f32, {-1, 3}, &Episode::camera_position, nullptr},
              {"camera_rotation", F::f32, {-1, 3, 3}, &Episode::camera_rotation, nullptr},
              {"motion_class", F::i64, {-1}, nullptr, &Episode::motion_class}};
    case EpisodeKind::Video: return {};
  }
  return {};
}

inline bool is_set(const Episode& e, const Field& f) { return f.f32 ? (e.*f.f32).defined() : (e.*f.i64).defined(); }
inline strata::Shape shape_of(const Episode& e, const Field& f) {
  return f.f32 ? (e.*f.f32).shape() : (e.*f.i64).shape();
}

inline std::string shape_str(const std::vector<int64_t>& s) { return strata::Shape(s).str(); }

inline std::vector<int64_t> expected_shape(const Field& f, int64_t T) {
  std::vector<int64_t> s = f.shape;
  for (auto& d : s)
    if (d < 0) d = T;
  return s;
}

inline std::string field_names(EpisodeKind k) {
  std::string s = "frames";
  for (const Field& f : fields_of(k)) {
    s += ", ";
    s += f.name;
  }
  return s;
}

template <class T>
bool all_finite(const strata::Tensor<T>& t) {
  strata::Tensor<T> c = t.contiguous();
  for (int64_t i = 0; i < c.numel(); ++i)
    if (!std::isfinite(c.data()[i])) return false;
  return true;
}

inline bool in_range(const strata::Tensor<int64_t>& t, int64_t lo, int64_t hi) {
  strata::Tensor<int64_t> c = t.contiguous();
  for (int64_t i = 0; i < c.numel(); ++i)
    if (c.data()[i] < lo || c.data()[i] >= hi) return false;
  return true;
}

// Strict decimal u64 (no sign, no spaces, no overflow).
inline std::optional<uint64_t> parse_u64(const std::string& s) {
  if (s.empty() || s.size() > 20) return std::nullopt;
  uint64_t v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return std::nullopt;
    const auto d = static_cast<uint64_t>(c - '0');
    if (v > (UINT64_MAX - d) / 10) return std::nullopt;
    v = v * 10 + d;
  }
  return v;
}

inline std::optional<double> parse_double(const std::string& s) {
  if (s.empty()) return std::nullopt;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size()) return std::nullopt;
  return v;
}

inline std::string format_double(double v) { return nlohmann::json(v).dump(); }  // shortest round trip

}  // namespace episode_detail

inline void validate_episode(const Episode& e, const std::string& where) {
  using namespace episode_detail;
  auto fail = [&](const std::string& msg) { throw EpisodeError(where + ": " + msg); };
  if (!e.frames.defined()) fail("has no tensor 'frames' (U8 [T, H, W, 3])");
  const auto& fs = e.frames.shape();
  if (e.frames.ndim() != 4 || fs[3] != 3 || fs[0] < 1 || fs[1] < 1 || fs[2] < 1)
    fail("'frames' must be U8 [T, H, W, 3] with T, H, W >= 1, got " + fs.str());
  const int64_t T = fs[0];
  const std::vector<Field> mine = fields_of(e.kind);
  for (EpisodeKind other : {EpisodeKind::Human, EpisodeKind::Robot})
    for (const Field& f : fields_of(other)) {
      bool ours = false;
      for (const Field& m : mine) ours = ours || std::string(m.name) == f.name;
      if (!ours && is_set(e, f))
        fail(std::string("a ") + to_string(e.kind) + " episode has no '" + f.name + "' (it holds " +
             field_names(e.kind) + ")");
    }
  for (const Field& f : mine) {
    const std::string want = (f.dtype == FileDtype::f32 ? "F32 " : "I64 ") + shape_str(expected_shape(f, T));
    if (!is_set(e, f)) fail(std::string("a ") + to_string(e.kind) + " episode needs '" + f.name + "' (" + want + ")");
    const strata::Shape got = shape_of(e, f);
    if (got.vec() != expected_shape(f, T))
      fail(std::string("'") + f.name + "' must be " + want + " for " + std::to_string(T) + " frames, got " + got.str());
    if (f.f32 && !all_finite(e.*f.f32)) fail(std::string("'") + f.name + "' holds a non-finite value");
  }
  if (e.kind == EpisodeKind::Robot) {
    if (!in_range(e.task, 0, kRobotTasks))
      fail("'task' must be 0 or 1, got " + std::to_string(e.task.contiguous().data()[0]));
    if (!in_range(e.phase, 0, kRobotPhases))
      fail("'phase' holds a code outside [0, " + std::to_string(kRobotPhases) + ")");
  }
  if (e.kind == EpisodeKind::Human && !in_range(e.motion_class, 0, kNumHumanMotions))
    fail("'motion_class' holds a code outside [0, " + std::to_string(kNumHumanMotions) + ")");
  if (!(std::isfinite(e.fps) && e.fps > 0)) fail("fps must be a positive number, got " + format_double(e.fps));
  if (!e.domain.empty() && e.domain != "id" && e.domain != "ood")
    fail("domain must be \"id\" or \"ood\", got \"" + e.domain + "\"");
}

inline std::string serialize_episode(const Episode& e) {
  using strata::io::TensorEntry;
  validate_episode(e, "save_episode");
  std::vector<TensorEntry> entries{TensorEntry::from("frames", e.frames)};
  for (const auto& f : episode_detail::fields_of(e.kind))
    entries.push_back(f.f32 ? TensorEntry::from(f.name, e.*f.f32) : TensorEntry::from(f.name, e.*f.i64));
  strata::io::Metadata meta{{"kind", to_string(e.kind)}, {"fps", episode_detail::format_double(e.fps)}};
  if (!e.generator.empty()) meta["generator"] = e.generator;
  if (e.seed) meta["seed"] = std::to_string(*e.seed);
  if (!e.config.is_null()) meta["config"] = e.config.dump();
  if (!e.domain.empty()) meta["domain"] = e.domain;
  if (!e.source.empty()) meta["source"] = e.source;
  return strata::io::serialize_safetensors(entries, meta);
}

// Written crash-safely (strata/io/temp_file.hpp).
inline void save_episode(const std::string& path, const Episode& e) {
  try {
    strata::io::write_file_atomic(path, serialize_episode(e));
  } catch (const strata::IoError& err) {
    throw EpisodeError(std::string("save_episode: ") + err.what());
  }
}

namespace episode_detail {

inline Episode read_episode(const strata::io::SafetensorsFile& file, const std::string& where) {
  auto fail = [&](const std::string& msg) { throw EpisodeError(where + ": " + msg); };
  const auto& meta = file.metadata();
  auto get_meta = [&](const char* key) -> const std::string* {
    auto it = meta.find(key);
    return it == meta.end() ? nullptr : &it->second;
  };
  for (const auto& [key, value] : meta) {
    (void)value;
    if (key != "kind" && key != "fps" && key != "generator" && key != "seed" && key != "config" && key != "domain" &&
        key != "source")
      fail("unknown metadata key \"" + key + "\" (expected kind, fps, generator, seed, config, domain, source)");
  }
  Episode e;
  const std::string* kind = get_meta("kind");
  if (!kind) fail("metadata has no \"kind\" (human, robot or video); not a GeoLAM episode file?");
  try {
    e.kind = episode_kind_from_string(*kind);
  } catch (const EpisodeError& err) {
    fail(err.what());
  }
  const std::string* fps = get_meta("fps");
  if (!fps) fail("metadata has no \"fps\"");
  auto f = parse_double(*fps);
  if (!f) fail("metadata \"fps\" is not a number: \"" + *fps + "\"");
  e.fps = *f;
  if (const std::string* g = get_meta("generator")) e.generator = *g;
  if (const std::string* s = get_meta("seed")) {
    e.seed = parse_u64(*s);
    if (!e.seed) fail("metadata \"seed\" is not a decimal 64-bit unsigned integer: \"" + *s + "\"");
  }
  if (const std::string* c = get_meta("config")) {
    e.config = nlohmann::json::parse(*c, nullptr, /*allow_exceptions=*/false);
    if (e.config.is_discarded()) fail("metadata \"config\" is not valid JSON");
  }
  if (const std::string* d = get_meta("domain")) e.domain = *d;
  if (const std::string* s = get_meta("source")) e.source = *s;

  const std::vector<Field> mine = fields_of(e.kind);
  for (const std::string& name : file.keys()) {
    bool known = name == "frames";
    for (const Field& fld : mine) known = known || name == fld.name;
    if (!known)
      fail("has an unexpected tensor '" + name + "' (a " + to_string(e.kind) + " episode holds " +
           field_names(e.kind) + ")");
  }
  auto check_dtype = [&](const std::string& name, FileDtype want) {
    if (!file.contains(name)) return false;
    const FileDtype got = file.dtype(name);
    if (got != want)
      fail("tensor '" + name + "' is " + std::string(strata::io::file_dtype_name(got)) + ", expected " +
           std::string(strata::io::file_dtype_name(want)));
    return true;
  };
  if (!check_dtype("frames", FileDtype::u8)) fail("has no tensor 'frames' (U8 [T, H, W, 3])");
  e.frames = file.get<uint8_t>("frames");
  for (const Field& fld : mine) {
    if (!check_dtype(fld.name, fld.dtype)) continue;  // validate_episode names what is missing
    if (fld.f32) e.*fld.f32 = file.get<float>(fld.name);
    else e.*fld.i64 = file.get<int64_t>(fld.name);
  }
  validate_episode(e, where);
  return e;
}

}  // namespace episode_detail

inline Episode load_episode(const std::string& path) {
  const std::string where = "load_episode: '" + path + "'";
  try {
    strata::io::SafetensorsFile file(path);
    return episode_detail::read_episode(file, where);
  } catch (const strata::Error& err) {  // unreadable, truncated or corrupt: strata::io says which, naming the file
    throw EpisodeError(std::string("load_episode: ") + err.what());
  }
}

inline Episode parse_episode(std::string bytes, const std::string& name) {
  const std::string where = "parse_episode: '" + name + "'";
  try {
    auto file = strata::io::SafetensorsFile::from_bytes(std::move(bytes), name);
    return episode_detail::read_episode(file, where);
  } catch (const strata::Error& err) {
    throw EpisodeError(std::string("parse_episode: ") + err.what());
  }
}

}  // namespace geolam
