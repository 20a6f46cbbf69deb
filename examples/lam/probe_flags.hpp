#pragma once
// The probe flags `geolam_lam probe` and `geolam_lam ablate` share, so both
// probe every encoder with the same protocol (examples/geolam/probe/).
#include <CLI/CLI.hpp>

#include <cstdint>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>

#include "geolam/cli/cli_checks.hpp"
#include "geolam/probe/confounder_pairs.hpp"
#include "geolam/probe/probe_data.hpp"
#include "geolam/probe/probe_suite.hpp"

namespace geolam::cli {

struct ProbeFlags {
  ProbeDataOptions data{};
  ProbeSuiteOptions suite{};
  int64_t confounder_clips = 4;  // intervals per human episode of the paired-confounder test; 0: no test
  int64_t seeds = 2;
  uint64_t first_seed = 0;
  bool no_progress = false;
};

inline void add_probe_flags(CLI::App* sub, ProbeFlags& f) {
  sub->add_option("--clips-per-episode", f.data.clips_per_episode,
                  "Clips (t, t+k) drawn per held-out episode, strides {5, 10, 15, 20}")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--clip-seed", f.data.seed, "Seed of the clip choice (the same for every encoder and probe seed)")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--encode-batch", f.data.batch, "Clips per encoder call")->check(at_least(1))->capture_default_str();
  sub->add_option("--seeds", f.seeds, "Probe seeds (each: its own episode split and probe initialization)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--first-seed", f.first_seed, "The first seed; the others follow it")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--val-fraction", f.suite.val_fraction, "Share of each domain's episodes in the validation split")
      ->check(CLI::Range(0.05, 0.95))
      ->capture_default_str();
  sub->add_option("--probe-steps", f.suite.regression.fit.steps, "AdamW steps of the regression probe")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--probe-hidden", f.suite.regression.hidden, "Width of the regression probe's MLP")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--probe-lr", f.suite.regression.fit.lr, "Peak learning rate of the regression probe")
      ->check(positive_real())
      ->capture_default_str();
  sub->add_option("--probe-weight-decay", f.suite.regression.fit.weight_decay,
                  "AdamW weight decay of the regression probe (none on biases and norms)")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--probe-huber-delta", f.suite.regression.huber_delta,
                  "δ of the regression probe's Huber loss, on standardized targets (large: MSE)")
      ->check(positive_real())
      ->capture_default_str();
  sub->add_option("--classifier-steps", f.suite.classifier.fit.steps, "AdamW steps of the attentive classifier")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--classifier-hidden", f.suite.classifier.hidden, "Width of the attentive classifier's query")
      ->check(at_least(4))
      ->capture_default_str();
  sub->add_option("--classifier-lr", f.suite.classifier.fit.lr, "Peak learning rate of the attentive classifier")
      ->check(positive_real())
      ->capture_default_str();
  sub->add_option("--linear-ridge", f.suite.linear.ridge, "Ridge weight of the NLopt linear probe")
      ->check(positive_real(true))
      ->capture_default_str();
  sub->add_option("--confounder-clips", f.confounder_clips,
                  "Intervals per human episode of the paired-confounder test (each rendered again under another "
                  "table covering, light drift and camera shake); 0: no test")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_flag("--no-linear", [&f](int64_t) { f.suite.linear_probe = false; }, "Skip the NLopt linear probe");
  sub->add_flag("--no-progress", f.no_progress, "No progress bars");
}

inline nlohmann::json probe_flags_json(const ProbeFlags& f) {
  return {{"clips_per_episode", f.data.clips_per_episode},
          {"clip_seed", f.data.seed},
          {"strides", f.data.strides},
          {"seeds", f.seeds},
          {"first_seed", f.first_seed},
          {"val_fraction", f.suite.val_fraction},
          {"regression", {{"hidden", f.suite.regression.hidden}, {"steps", f.suite.regression.fit.steps},
                          {"lr", f.suite.regression.fit.lr}, {"batch", f.suite.regression.fit.batch},
                          {"weight_decay", f.suite.regression.fit.weight_decay},
                          {"huber_delta", f.suite.regression.huber_delta}}},
          {"classifier", {{"hidden", f.suite.classifier.hidden}, {"heads", f.suite.classifier.heads},
                          {"steps", f.suite.classifier.fit.steps}, {"lr", f.suite.classifier.fit.lr}}},
          {"confounder_clips", f.confounder_clips},
          {"linear", f.suite.linear_probe ? nlohmann::json{{"ridge", f.suite.linear.ridge}} : nlohmann::json()}};
}

// The paired-confounder pairs of the probe set's human episodes at the
// encoder's image size, or none when the test is off or the set has no human
// episodes that can be rendered again.
inline std::optional<ConfounderPairs> confounder_pairs_for(const Dataset& probe_set, const ProbeFlags& f,
                                                           int64_t image_size) {
  if (f.confounder_clips < 1) return std::nullopt;
  int64_t humans = 0;
  for (const ManifestEntry& e : probe_set.manifest().episodes) humans += e.kind == EpisodeKind::Human && e.seed ? 1 : 0;
  if (humans < 2) {
    std::cerr << "paired-confounder test skipped: the probe set has " << humans
              << " generated human episodes (needs 2)\n";
    return std::nullopt;
  }
  ConfounderPairsOptions o;
  o.clips_per_episode = f.confounder_clips;
  o.image_size = image_size;
  o.seed = f.data.seed;
  return build_confounder_pairs(probe_set, o);
}

}  // namespace geolam::cli
