// geolam_lam probe: the small LARYBench on one exported latent-action
// encoder — its frozen codes of held-out robot and human clips, the
// regression probe (robot: headline; human beside it), the NLopt linear
// probe and the attentive classifier, against the mean-predictor floor.
//
//   geolam_lam probe --encoder runs/lam_tiny/encoder.safetensors --data data/heldout --out runs/lam_tiny/probe
#include <CLI/CLI.hpp>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <strata/io/json_file.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/lam/lam_export.hpp"
#include "geolam/probe/probe_report.hpp"
#include "geolam/probe/probe_suite.hpp"
#include "probe_flags.hpp"

namespace {

struct ProbeArgs {
  std::string encoder, data, out, name;
  geolam::cli::ProbeFlags flags;
  int threads = 0;
};

void run_probe(const ProbeArgs& a) {
  namespace fs = std::filesystem;
  if (a.threads > 0) strata::set_num_threads(a.threads);
  const auto start = std::chrono::steady_clock::now();
  const geolam::LatentActionEncoder enc = geolam::LatentActionEncoder::load(a.encoder);
  const geolam::Dataset dataset(a.data);
  geolam::ProbeDataOptions dopt = a.flags.data;
  dopt.image_size = enc.image_size();
  dopt.progress = !a.flags.no_progress;
  const geolam::ProbeData data = geolam::build_probe_data(
      dataset, [&enc](const strata::Tensor<float>& x, const strata::Tensor<float>& y) { return enc.encode(x, y); },
      dopt);
  std::cerr << "geolam_lam probe: " << data.robot.size() << " robot and " << data.human.size()
            << " human clips encoded\n";
  if (data.robot.empty() && data.human.empty())
    throw std::runtime_error("dataset '" + a.data + "' has no robot or human episodes to probe");

  geolam::ResultRow row{a.name.empty() ? fs::path(a.encoder).parent_path().filename().string() : a.name, {}};
  if (row.name.empty()) row.name = "encoder";
  geolam::ResultRow floor{"mean predictor", {}};
  // The paired-confounder ratios depend on the encoder alone, not on a probe
  // seed: every run carries the same, and the table shows them once.
  std::optional<geolam::ConfounderRatios> confounders;
  if (const auto pairs = geolam::cli::confounder_pairs_for(dataset, a.flags, enc.image_size()))
    confounders = geolam::confounder_ratios(
        *pairs, [&enc](const strata::Tensor<float>& x, const strata::Tensor<float>& y) { return enc.encode(x, y); },
        dopt.batch);
  for (int64_t i = 0; i < a.flags.seeds; ++i) {
    const uint64_t seed = a.flags.first_seed + static_cast<uint64_t>(i);
    row.runs.push_back(geolam::run_probes(data, a.flags.suite, seed));
    if (confounders) geolam::record_confounder_ratios(row.runs.back(), *confounders);
    floor.runs.push_back(geolam::run_mean_predictor(data, a.flags.suite, seed));
    std::cerr << "geolam_lam probe: seed " << seed << " done in " << row.runs.back().seconds << " s\n";
  }
  const std::vector<geolam::ResultRow> rows{row, floor};
  const std::string table = geolam::markdown_table(rows) +
                            (confounders ? "\nPaired-confounder distance ratios:\n\n" +
                                               geolam::markdown_confounder_table({{row.name, {row.runs.front()}}})
                                         : std::string());
  std::cout << table;
  if (!a.out.empty()) {
    fs::create_directories(a.out);
    const nlohmann::json j = {
        {"encoder", a.encoder},
        {"encoder_hash", enc.hash()},
        {"data", a.data},
        {"probe", geolam::cli::probe_flags_json(a.flags)},
        {"rows", geolam::rows_to_json(rows)},
        {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()}};
    strata::io::write_json_file((fs::path(a.out) / "probe.json").string(), j);
    geolam::write_text_atomic((fs::path(a.out) / "probe.md").string(), table);
    std::cerr << "geolam_lam probe: wrote " << (fs::path(a.out) / "probe.json").string() << " and probe.md\n";
  }
}

const geolam::cli::RegisterCommand register_probe{20, [](CLI::App& app) {
  auto args = std::make_shared<ProbeArgs>();
  CLI::App* sub = app.add_subcommand(
      "probe", "Probe an exported latent-action encoder on held-out clips (a small LARYBench: regression, linear and "
               "attentive classification probes, and the mean-predictor floor)");
  sub->footer(
      "Regression metric: MSE on targets standardized with training-split statistics (1 = the training mean). Robot "
      "targets: end-effector displacement xyz and gripper change over the clip; human: hand displacement and "
      "rotation (axis-angle) in the camera frame at t. Classes: robot phase, human motion class. Splits are by "
      "episode; each seed has its own split. +- in the table is the standard deviation over seeds.");
  sub->add_option("--encoder", args->encoder, "Exported encoder (encoder.safetensors of a geolam_lam train run)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--data", args->data,
                  "Held-out dataset folder (geolam_data generate) with robot and/or human episodes")
      ->required()
      ->check(CLI::ExistingDirectory);
  sub->add_option("--out", args->out, "Folder for probe.json and probe.md (default: print only)");
  sub->add_option("--name", args->name, "Row name in the table (default: the encoder's run folder)");
  sub->add_option("--threads", args->threads, "Worker threads (0: physical cores)")
      ->check(geolam::cli::at_least(0))
      ->capture_default_str();
  geolam::cli::add_probe_flags(sub, args->flags);
  sub->callback([args] { run_probe(*args); });
}};

}  // namespace
