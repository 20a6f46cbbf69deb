// geolam_wam eval: closed-loop evaluation of one WAM artifact in the robot
// simulator (world/rollout.hpp), as the paper's real-robot figure: success
// rate with its Wilson 95 % interval and the mean execution time over the
// successful trials, on in-domain and out-of-distribution scenes (new bowl;
// new table texture with distractors), with the expert ceiling and the zero
// floor driven through the same chunk / replan interface.
//
//   geolam_wam eval --wam runs/wam_tiny/wam.safetensors --ev runs/ev.safetensors --trials 20 --references
//   geolam_wam eval ... --task calibrated --task strict   (also the harder variant, as rows: no retraining)
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <functional>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <strata/io/json_file.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/wam/compare_records.hpp"
#include "geolam/wam/wam_policy.hpp"
#include "geolam/world/rollout.hpp"
#include "wam_cli.hpp"

namespace {

struct EvalArgs {
  std::string wam, ev, out;
  std::vector<std::string> tasks{"calibrated"};
  int trials = 20;
  int64_t euler_steps = 10, max_steps = 200, execute = 0;
  uint64_t seed = 0;
  bool references = false;
  geolam::cli::RunFlags run;
};

// Forwards to a policy and calls on_trial when a trial begins: evaluate()
// has no progress callback of its own, and every trial starts with reset().
class TrialCounter : public geolam::Policy {
 public:
  TrialCounter(geolam::Policy& inner, std::function<void()> on_trial) : inner_(inner), on_trial_(std::move(on_trial)) {}
  std::string name() const override { return inner_.name(); }
  void reset() override {
    if (on_trial_) on_trial_();
    inner_.reset();
  }
  strata::Tensor<float> act(const geolam::Observation& o) override { return inner_.act(o); }
  bool wants_frames() const override { return inner_.wants_frames(); }

 private:
  geolam::Policy& inner_;
  std::function<void()> on_trial_;
};

struct Row {
  std::string policy, task, domain;
  geolam::EvalResult result;
};

using geolam::compare_detail::failure_phases;
using geolam::compare_detail::failures_to_json;
using geolam::compare_detail::fixed;

std::string markdown(const std::vector<Row>& rows) {
  std::ostringstream s;
  // Grasps and closest approach grade the policies a 0 % success rate cannot
  // tell apart (the capture funnel: 2.4 cm along the pads, about 3 cm across; strict: 1.2 cm).
  s << "| policy | task | domain | success | rate | Wilson 95 % | mean time (s) | grasped | closest approach (cm) | "
       "failed in reach / grasp / carry / place |\n"
       "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const Row& r : rows)
    s << "| " << r.policy << " | " << r.task << " | " << r.domain << " | " << r.result.successes << "/"
      << r.result.trials.size() << " | "
      << fixed(100 * r.result.success_rate, 0) << " % | [" << fixed(100 * r.result.ci95.lo, 0) << ", "
      << fixed(100 * r.result.ci95.hi, 0) << "] % | " << fixed(r.result.mean_time, 2) << " | " << r.result.grasps
      << "/" << r.result.trials.size() << " | " << fixed(100 * r.result.mean_closest_approach, 1) << " | "
      << failure_phases(geolam::domain_outcome(r.result)) << " |\n";
  return s.str();
}

void run_eval(const EvalArgs& a) {
  using geolam::cli::kWamProgram;
  if (!a.out.empty()) geolam::check_output_file(a.out, "--out");
  a.run.apply();
  std::unique_ptr<geolam::WamPolicy> wam =
      geolam::load_wam_policy(a.wam, a.ev, {.euler_steps = a.euler_steps, .seed = a.seed});
  const geolam::WamClipSpec& spec = wam->artifact().spec;
  const int64_t execute = a.execute > 0 ? a.execute : spec.execute;
  const int64_t horizon = wam->artifact().model->config().horizon;
  if (execute > horizon)
    throw std::runtime_error("--execute " + std::to_string(execute) + " exceeds the model's chunk of " +
                             std::to_string(horizon) + " steps");
  geolam::FrameOptions frames;
  frames.width = frames.height = static_cast<int>(wam->encoder().config().image_size);

  std::vector<geolam::Policy*> policies{wam.get()};
  geolam::ExpertChunkPolicy expert(horizon);
  geolam::ZeroPolicy zero(horizon);
  if (a.references) {
    policies.push_back(&expert);
    policies.push_back(&zero);
  }
  std::cerr << kWamProgram << " eval: '" << a.wam << "' (" << wam->name() << ", "
            << (wam->artifact().lam.empty() ? std::string("no latent") : "Z* of '" + wam->artifact().lam + "'")
            << "), " << a.trials << " trials per domain, chunk " << horizon << " executing " << execute
            << " before replanning, " << a.euler_steps << " Euler steps, " << strata::get_num_threads()
            << " threads\n";
  std::vector<Row> rows;
  for (const std::string& task : a.tasks) {
    for (geolam::Policy* p : policies) {
      geolam::RobotPhysics physics;
      physics.variant = geolam::task_variant_from_string(task);
      for (geolam::Domain d : {geolam::Domain::InDomain, geolam::Domain::OutOfDomain}) {
        const std::string desc = p->name() + " " + task + " " + geolam::to_string(d);
        auto bar = a.run.bar(a.trials, desc, std::max(1, a.trials / 4));
        int started = 0;
        TrialCounter counted(*p, [&] {
          if (bar && started++ > 0) bar->update(1);
        });
        Row r{p->name(), task, geolam::to_string(d),
              geolam::evaluate(counted, geolam::evaluation_scenes(d, a.trials, physics), execute, a.max_steps, frames)};
        if (bar) {
          bar->update(started > 0 ? 1 : 0, {{"success", r.result.success_rate}});
          bar->finish();
        }
        rows.push_back(std::move(r));
      }
    }
  }
  const std::string table = markdown(rows);
  std::cout << table;
  if (!a.out.empty()) {
    nlohmann::json j = {{"wam", a.wam}, {"ev", a.ev}, {"trials", a.trials}, {"execute", execute},
                        {"euler_steps", a.euler_steps}, {"seed", a.seed}, {"max_steps", a.max_steps},
                        {"rows", nlohmann::json::array()}};
    for (const Row& r : rows)
      j["rows"].push_back({{"policy", r.policy},
                           {"task", r.task},
                           {"domain", r.domain},
                           {"successes", r.result.successes},
                           {"trials", r.result.trials.size()},
                           {"success_rate", r.result.success_rate},
                           {"wilson95", {r.result.ci95.lo, r.result.ci95.hi}},
                           {"mean_time", std::isfinite(r.result.mean_time) ? nlohmann::json(r.result.mean_time)
                                                                           : nlohmann::json()},
                           {"grasps", r.result.grasps},
                           {"grasp_rate", r.result.grasp_rate},
                           // metres, over all trials
                           {"mean_closest_approach", std::isfinite(r.result.mean_closest_approach)
                                                         ? nlohmann::json(r.result.mean_closest_approach)
                                                         : nlohmann::json()},
                           // failed trials by the phase they failed in
                           {"failures", failures_to_json(geolam::domain_outcome(r.result))}});
    strata::io::write_json_file(a.out, j);
    std::cerr << kWamProgram << " eval: wrote '" << a.out << "'\n";
  }
}

const geolam::cli::RegisterCommand register_eval{50, [](CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  using geolam::cli::at_least;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "eval", "Closed-loop evaluation of one WAM artifact on the fixed in-domain and out-of-distribution scenes: "
              "success, Wilson 95 %, mean time over successes, grasps and the closest approach to the bowl");
  sub->footer(
      "Scenes: evaluation_scenes(domain, N), the same seeded scenes for every policy and every run; tasks alternate "
      "(bowl onto plate, bowl beside plate); OOD alternates a novel bowl and a novel table texture with "
      "distractors. Each replan encodes the current frame only, fills the anchor cache once and integrates the "
      "coupled flow from tau = 1 to 0. A trial fails after --max-steps control steps (0.1 s each).");
  sub->add_option("--wam", args->wam, "WAM artifact (<run>/wam.safetensors of geolam_wam train)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--ev", args->ev, "The E_v the cache was built with (geolam_wam encoder); checked by hash")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--trials", args->trials, "Trials per domain (the paper: 20 ID + 20 OOD)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--task", args->tasks,
                  "Task variant, repeatable (rows per variant): calibrated (the capture funnel the demos teach) or "
                  "strict (the original 1.2 cm grasp rule, a harder task for the same policy)")
      ->check(CLI::IsMember({"calibrated", "strict"}))
      ->capture_default_str();
  sub->add_flag("--references", args->references,
                "Also the expert ceiling (scripted expert, planned a chunk ahead) and the zero-action floor");
  sub->add_option("--euler-steps", args->euler_steps, "N: Euler steps per replan (dt = -1/N, as openpi)")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--execute", args->execute, "Chunk steps executed before replanning (0: the artifact's, 5 by default)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--max-steps", args->max_steps, "Control steps before a trial counts as failed")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--seed", args->seed, "Seed of the policy's tau = 1 noise")
      ->check(unsigned_integer())
      ->capture_default_str();
  sub->add_option("--out", args->out, "Also write the rows as JSON to this file");
  args->run.add_to(sub);
  sub->callback([args] { run_eval(*args); });
}};

}  // namespace
