#pragma once
// Configs <-> JSON: a config file is user input, so an unknown key or a value
// of the wrong type is an error that names the key, and a missing key keeps
// the default (a partial JSON edits the defaults).
//
// A config lists its fields once, for both directions:
//   struct C {
//     int64_t steps = 10; double lr = 1e-3; Inner inner;
//     template <class Self, class Visit> static void fields(Self& c, Visit&& v) {
//       v("steps", c.steps); v("lr", c.lr); v("inner", c.inner);
//     }
//   };
//   void to_json(nlohmann::json& j, const C& c) { j = config_json::write_fields(c); }
//   void from_json(const nlohmann::json& j, C& c) { config_json::read_fields(j, c, "C"); c.validate(); }
// A field that is not a number or bool (a nested config, a string, a list) goes
// through its own from_json/to_json.
#include <nlohmann/json.hpp>
#include <cstdint>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace geolam::config_json {

// The JSON document in the file at `path`; `what` names the option it came
// from in the messages (e.g. "--config").
inline nlohmann::json read_file(const std::string& path, const std::string& what) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(what + ": cannot open '" + path + "'");
  nlohmann::json j = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) throw std::runtime_error(what + ": '" + path + "' is not valid JSON");
  return j;
}

// Throws unless j is an object whose keys all appear in `known` (the
// config's own to_json output).
inline void check_keys(const nlohmann::json& j, const nlohmann::json& known, const char* what) {
  if (!j.is_object()) throw std::invalid_argument(std::string(what) + ": expected a JSON object, got " + j.dump());
  for (const auto& item : j.items())
    if (!known.contains(item.key())) throw std::invalid_argument(std::string(what) + ": unknown key '" + item.key() + "'");
}

// Reads j[key] into out if present: integers for integral fields, any number
// for floating-point fields, booleans for bool fields.
template <class T>
void read(const nlohmann::json& j, const char* key, T& out, const char* what) {
  auto it = j.find(key);
  if (it == j.end()) return;
  bool ok;
  if constexpr (std::is_same_v<T, bool>) ok = it->is_boolean();
  else if constexpr (std::is_integral_v<T>) ok = it->is_number_integer();
  else ok = it->is_number();
  if (!ok) {
    const char* kind = std::is_same_v<T, bool> ? "a boolean" : std::is_integral_v<T> ? "an integer" : "a number";
    throw std::invalid_argument(std::string(what) + ": '" + key + "' must be " + kind + ", got " + it->dump());
  }
  if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    // get<T>() would wrap an out-of-range value silently.
    bool fits = it->is_number_unsigned()
                    ? it->get<uint64_t>() <= static_cast<uint64_t>(std::numeric_limits<T>::max())
                    : (std::is_signed_v<T> && it->get<int64_t>() >= static_cast<int64_t>(std::numeric_limits<T>::min()) &&
                       it->get<int64_t>() <= static_cast<int64_t>(std::numeric_limits<T>::max()));
    if (!fits) throw std::invalid_argument(std::string(what) + ": '" + key + "' is out of range: " + it->dump());
  }
  out = it->get<T>();
}

// The fields of c as a JSON object.
template <class C>
nlohmann::json write_fields(const C& c) {
  nlohmann::json j = nlohmann::json::object();
  C::fields(c, [&j](const char* key, const auto& value) { j[key] = value; });
  return j;
}

// Overlays the keys present in j on c's fields; unknown keys are an error.
template <class C>
void read_fields(const nlohmann::json& j, C& c, const char* what) {
  check_keys(j, write_fields(c), what);
  C::fields(c, [&](const char* key, auto& value) {
    using T = std::remove_cvref_t<decltype(value)>;
    if constexpr (std::is_arithmetic_v<T>) {
      read(j, key, value, what);
    } else if (auto it = j.find(key); it != j.end()) {
      try {
        it->get_to(value);  // a nested config overlays its current values, as the fields here do
      } catch (const nlohmann::json::exception& e) {  // a type mismatch inside a list or string
        throw std::invalid_argument(std::string(what) + ": '" + key + "': " + e.what());
      }
    }
  });
}

// A pretraining program's --config file, {"model": {...}, "train": {...}}
// (each part optional, no other key): lays each part's keys over `model`
// and `train` (their from_json), naming the file in every error.
template <class Model, class Train>
void overlay_model_and_train(const std::string& path, Model& model, Train& train) {
  const nlohmann::json j = read_file(path, "--config");
  if (!j.is_object()) throw std::runtime_error("--config: '" + path + "' must hold a JSON object");
  for (const auto& item : j.items())
    if (item.key() != "model" && item.key() != "train")
      throw std::runtime_error("--config: '" + path + "': unknown key '" + item.key() + "' (expected model, train)");
  try {
    if (j.contains("model")) from_json(j.at("model"), model);
    if (j.contains("train")) from_json(j.at("train"), train);
  } catch (const std::exception& e) {
    throw std::runtime_error("--config '" + path + "': " + e.what());
  }
}

}  // namespace geolam::config_json
