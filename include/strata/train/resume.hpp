#pragma once
/// @file
/// Everything a training run needs to resume bitwise where it stopped, as one
/// checkpoint: model (and its buffers), optimizer moments and counters, the LR
/// schedule, EMA shadows, every RNG's (seed, offset), the data loader's place,
/// the step and the run's config. train::TrainLoop (train/loop.hpp) saves
/// and restores it for you; by hand it reads:
///
/// @code
///   train::Resumable<float> run;
///   run.model = &net; run.optimizer = &opt; run.scheduler = &sched; run.ema = &ema;
///   run.generators = {{"dropout", &gen}};
///   run.step = step; run.loader = loader.state();
///   manager.save(step, train::capture(run));          // crash-safe
///   ...
///   if (auto path = train::plan_resume(manager, "auto").path) { train::restore(io::CheckpointFile(*path), run); ... }
/// @endcode
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "../core/generator.hpp"
#include "../io/checkpoint.hpp"
#include "../nn/module.hpp"
#include "../optim/ema.hpp"
#include "../optim/optimizer.hpp"
#include "../optim/schedule.hpp"
#include "loader.hpp"

namespace strata::train {

template <class T>
struct Resumable {
  nn::Module<T>* model = nullptr;
  optim::Optimizer<T>* optimizer = nullptr;
  optim::LRScheduler<T>* scheduler = nullptr;
  optim::EMA<T>* ema = nullptr;
  std::vector<std::pair<std::string, Generator*>> generators{};
  std::optional<LoaderState> loader{};  // filled by the caller before capture, read after restore
  int64_t step = 0;
  nlohmann::json config = nlohmann::json::object();
};

namespace detail {
inline nlohmann::json optimizer_meta_json(const optim::OptimizerMeta& m) {
  nlohmann::json j{{"kind", m.kind}, {"step", m.step}, {"groups", nlohmann::json::array()}};
  for (const auto& g : m.groups)
    j["groups"].push_back({{"lr", g.lr}, {"weight_decay", g.weight_decay}, {"num_params", g.num_params},
                           {"names", g.names}});
  for (const auto& [k, v] : m.hyper) j["hyper"][k] = v;
  return j;
}
inline const nlohmann::json& meta_at(const nlohmann::json& m, const char* key) {
  check<IoError>(m.contains(key), "resume: the checkpoint has no '", key, "' state");
  return m.at(key);
}
inline LoaderState loader_from(const nlohmann::json& j) {
  return {j.at("epoch").get<int64_t>(), j.at("position").get<int64_t>()};
}
inline optim::OptimizerMeta optimizer_meta_from(const nlohmann::json& j) {
  optim::OptimizerMeta m;
  m.kind = j.at("kind").get<std::string>();
  m.step = j.at("step").get<int64_t>();
  for (const auto& g : j.at("groups"))
    m.groups.push_back({g.at("lr").get<double>(), g.at("weight_decay").get<double>(), g.at("num_params").get<int64_t>(),
                        g.at("names").get<std::vector<std::string>>()});
  if (j.contains("hyper"))
    for (const auto& [k, v] : j.at("hyper").items()) m.hyper.emplace_back(k, v.get<double>());
  return m;
}
}  // namespace detail

/// The run's generators as JSON: {name: {"seed": s, "offset": o}}.
template <class T>
nlohmann::json generators_json(const Resumable<T>& r) {
  nlohmann::json rng = nlohmann::json::object();
  for (const auto& [name, g] : r.generators) rng[name] = {{"seed", g->seed()}, {"offset", g->offset()}};
  return rng;
}

/// Sets the run's generators from generators_json()'s form; an IoError names
/// a generator it has no state for.
template <class T>
void set_generators(Resumable<T>& r, const nlohmann::json& rng) {
  for (const std::pair<std::string, Generator*>& entry : r.generators) {
    const std::string& name = entry.first;
    check<IoError>(rng.is_object() && rng.contains(name), "resume: the checkpoint has no state for generator '", name,
                   "'");
    entry.second->set_state(rng.at(name).at("seed").get<uint64_t>(), rng.at(name).at("offset").get<uint64_t>());
  }
}

/// Snapshot of the run as checkpoint data (tensors are copied, so training may
/// go on while the snapshot is written).
template <class T>
io::CheckpointData capture(const Resumable<T>& r) {
  io::CheckpointData d;
  auto cloned = [](const nn::NamedTensors<T>& named) {
    nn::NamedTensors<T> out;
    for (const auto& [k, v] : named) out.emplace_back(k, v.detach().clone());
    return out;
  };
  d.meta["step"] = r.step;
  d.meta["config"] = r.config;
  if (r.model) d.add("model.", cloned(r.model->state_dict()));
  if (r.optimizer) {
    auto st = r.optimizer->state_dict();
    d.add("optim.", cloned(st.tensors));
    d.meta["optimizer"] = detail::optimizer_meta_json(st.meta);
  }
  if (r.scheduler) {
    auto st = r.scheduler->state_dict();
    d.meta["scheduler"] = {{"step", st.step}, {"base_lrs", st.base_lrs}};
  }
  if (r.ema) {
    auto [tensors, st] = r.ema->state_dict();
    d.add("ema.", cloned(tensors));
    d.meta["ema"] = {{"num_updates", st.num_updates}, {"decay", st.decay}};
  }
  if (!r.generators.empty()) d.meta["rng"] = generators_json(r);
  if (r.loader) d.meta["loader"] = {{"epoch", r.loader->epoch}, {"position", r.loader->position}};
  return d;
}

/// Puts a checkpoint's state back into the run. Every piece the run has must
/// be in the checkpoint (a clear IoError names what is missing).
template <class T>
void restore(const io::CheckpointFile& f, Resumable<T>& r) {
  const nlohmann::json& m = f.meta();
  try {
    r.step = detail::meta_at(m, "step").get<int64_t>();
    if (m.contains("config")) r.config = m.at("config");
    if (r.model) r.model->load_state_dict(f.section<T>("model."));
    if (r.optimizer) r.optimizer->load_state_dict({f.section<T>("optim."), detail::optimizer_meta_from(detail::meta_at(m, "optimizer"))});
    if (r.scheduler) {
      const auto& s = detail::meta_at(m, "scheduler");
      r.scheduler->load_state_dict({s.at("step").get<int64_t>(), s.at("base_lrs").get<std::vector<double>>()});
    }
    if (r.ema) {
      const auto& e = detail::meta_at(m, "ema");
      r.ema->load_state_dict(f.section<T>("ema."), {e.at("num_updates").get<int64_t>(), e.at("decay").get<double>()});
    }
    if (!r.generators.empty()) set_generators(r, detail::meta_at(m, "rng"));
    if (m.contains("loader")) r.loader = detail::loader_from(m.at("loader"));
  } catch (const nlohmann::json::exception& e) {
    throw IoError(std::string("resume: the checkpoint's metadata is malformed: ") + e.what());
  }
}

}  // namespace strata::train
