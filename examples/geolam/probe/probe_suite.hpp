#pragma once
// All probes of the small LARYBench on one probe dataset and one seed:
// split by episode, then the regression probe and the NLopt linear probe per
// domain (robot: headline, human: beside it) and the attentive classifier per
// domain. The split and the probes' initialization depend on the seed alone,
// so every encoder of an ablation is probed on the same clips the same way.
#include <chrono>
#include <cmath>
#include <cstdint>
#include <set>
#include <utility>

#include "geolam/probe/attentive_probe.hpp"
#include "geolam/probe/linear_probe.hpp"
#include "geolam/probe/mean_predictor.hpp"
#include "geolam/probe/probe_data.hpp"
#include "geolam/probe/probe_results.hpp"
#include "geolam/probe/regression_probe.hpp"

namespace geolam {

struct ProbeSuiteOptions {
  double val_fraction = 0.25;  // of each domain's episodes
  RegressionProbeOptions regression{};
  AttentiveProbeOptions classifier{};
  LinearProbeOptions linear{};
  bool linear_probe = true;
};

namespace probe_detail {

// Calls fn(train, val) for a domain with clips of >= 2 episodes; otherwise leaves the results NaN.
template <class Fn>
void with_split(const ProbeSamples& s, double val_fraction, uint64_t seed, int64_t* n_train, int64_t* n_val, Fn fn) {
  if (s.empty()) return;
  std::set<int64_t> episodes;
  for (const Clip& c : s.clips) episodes.insert(c.episode);
  if (episodes.size() < 2) return;
  const auto split = split_by_episode(s, val_fraction, seed);
  *n_train = split.first.size();
  *n_val = split.second.size();
  fn(split.first, split.second);
}

inline void finish_average(ProbeResults& r) {
  r.avg_accuracy = std::isfinite(r.human_accuracy) && std::isfinite(r.robot_accuracy)
                       ? (r.human_accuracy + r.robot_accuracy) / 2
                       : std::nan("");
}

}  // namespace probe_detail

inline ProbeResults run_probes(const ProbeData& data, const ProbeSuiteOptions& o, uint64_t seed) {
  const auto start = std::chrono::steady_clock::now();
  ProbeResults r;
  r.seed = seed;
  RegressionProbeOptions ro = o.regression;
  ro.fit.seed = seed;
  AttentiveProbeOptions co = o.classifier;
  co.fit.seed = seed;
  auto probe_domain = [&](const ProbeSamples& s, double* mse, double* lin, double* acc, int64_t* nt, int64_t* nv) {
    probe_detail::with_split(s, o.val_fraction, seed, nt, nv, [&](const ProbeSamples& tr, const ProbeSamples& va) {
      *mse = fit_regression_probe(tr.codes, tr.targets, va.codes, va.targets, ro).val_mse;
      if (o.linear_probe) *lin = fit_linear_probe(tr.codes, tr.targets, va.codes, va.targets, o.linear).val_mse;
      *acc = fit_attentive_probe(tr.codes, tr.classes, va.codes, va.classes, s.num_classes, co).val_accuracy;
    });
  };
  probe_domain(data.robot, &r.robot_mse, &r.robot_linear_mse, &r.robot_accuracy, &r.robot_train, &r.robot_val);
  probe_domain(data.human, &r.human_mse, &r.human_linear_mse, &r.human_accuracy, &r.human_train, &r.human_val);
  probe_detail::finish_average(r);
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

// The probe-free floor on the same splits: the training mean and the majority
// class. The mean is the floor of both regression probes (each starts there:
// the MLP's head at zero, the linear probe at W = 0), so it fills the linear
// columns too, and a paired comparison with it reads either probe.
inline ProbeResults run_mean_predictor(const ProbeData& data, const ProbeSuiteOptions& o, uint64_t seed) {
  ProbeResults r;
  r.seed = seed;
  auto domain = [&](const ProbeSamples& s, double* mse, double* lin, double* acc, int64_t* nt, int64_t* nv) {
    probe_detail::with_split(s, o.val_fraction, seed, nt, nv, [&](const ProbeSamples& tr, const ProbeSamples& va) {
      *mse = mean_predictor_mse(tr.targets, va.targets);
      if (o.linear_probe) *lin = *mse;
      *acc = majority_accuracy(tr.classes, va.classes, s.num_classes);
    });
  };
  domain(data.robot, &r.robot_mse, &r.robot_linear_mse, &r.robot_accuracy, &r.robot_train, &r.robot_val);
  domain(data.human, &r.human_mse, &r.human_linear_mse, &r.human_accuracy, &r.human_train, &r.human_val);
  probe_detail::finish_average(r);
  return r;
}

}  // namespace geolam
