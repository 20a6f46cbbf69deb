// geolam_lam ablate: the paper's Table "Ablation of latent-action
// supervision" at toy scale. Every row trains the LAM with one objective on
// the same data and seeds (examples/geolam/lam/lam_trainer.hpp), exports its
// encoder, and is probed by the same probes on the same held-out clips
// (examples/geolam/probe/); two floor rows need no training objective: a
// randomly initialized, untrained IDM and the probe-free mean predictor.
//
//   geolam_lam ablate --data data/train --tokens data/train/tokens --gfm runs/gfm_small.safetensors
//                     --probe-data data/heldout --out runs/ablation --preset small --seeds 2
//
// Layout of --out:
//   <row>/seed-<s>/          a training run folder (checkpoints/, metrics.jsonl, encoder.safetensors)
//   <row>/seed-<s>/probe.json  that run's probe results: the unit is finished
//   ablation.md, ablation.json  the table so far (rewritten after every unit)
//   ablation.png             robot probe MSE per row with 95 % t-intervals (with gnuplot)
//   qualitative.png          I^t | pixel-only Î | full Î | I^{t+k} (first seed's checkpoints)
// Resumable: a unit with probe.json is skipped; a unit with a run folder
// continues its training from the newest checkpoint (--resume auto).
// Under mpirun -np N the units are dealt out to the ranks in table order
// (unit k to rank k mod N), each trained and probed on its rank alone; rank
// 0 then writes the tables from every unit's probe.json.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/io/json_file.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/cli/mpi_launch.hpp"
#include "geolam/data/dataset.hpp"
#include "geolam/lam/lam_export.hpp"
#include "geolam/lam/lam_trainer.hpp"
#include "geolam/probe/paired_difference.hpp"
#include "geolam/probe/probe_plot.hpp"
#include "geolam/probe/probe_report.hpp"
#include "geolam/probe/probe_suite.hpp"
#include "geolam/probe/qualitative.hpp"
#include "probe_flags.hpp"

namespace {

namespace fs = std::filesystem;

struct RowSpec {
  const char* key;   // folder name and --rows value
  const char* name;  // table row
  geolam::LamObjective objective;
  bool trained;      // false: the random initialization
  bool model;        // false: the mean predictor (no encoder at all)
  bool feature() const { return objective == geolam::LamObjective::feature_f0 || objective == geolam::LamObjective::feature_f1 ||
                                objective == geolam::LamObjective::feature_f01; }
};

const std::vector<RowSpec>& row_specs() {
  using O = geolam::LamObjective;
  static const std::vector<RowSpec> rows = {
      {"feature-f0", "Feature reconstruction (F0)", O::feature_f0, true, true},
      {"feature-f1", "Feature reconstruction (F1)", O::feature_f1, true, true},
      {"feature-f01", "Feature reconstruction (F0+F1)", O::feature_f01, true, true},
      {"pixel", "Pixel reconstruction (w/o geo loss)", O::pixel_only, true, true},
      {"full", "GeoLAM (full)", O::full, true, true},
      {"random", "Random untrained IDM", O::full, false, true},
      {"mean", "Mean predictor (no probe)", O::full, false, false},
  };
  return rows;
}

// The comparisons the paper's claims rest on, as paired per-seed differences:
// the full objective against the floors and against pixel reconstruction
// alone, and pixel reconstruction against the untrained floor.
std::vector<geolam::RowComparison> comparisons() {
  auto name = [](const char* key) {
    for (const RowSpec& r : row_specs())
      if (std::string(r.key) == key) return std::string(r.name);
    throw std::logic_error(std::string("geolam_lam ablate: no row ") + key);
  };
  return {{name("full"), name("random")},
          {name("full"), name("mean")},
          {name("full"), name("pixel")},
          {name("pixel"), name("random")}};
}

struct AblateArgs {
  geolam::LamTrainOptions train;  // data, tokens, gfm, preset, and the run options every row shares
  std::optional<int64_t> steps, batch;
  std::optional<double> lr;
  std::string probe_data, out;
  std::vector<std::string> rows;
  int64_t figure_examples = 4;
  std::optional<int64_t> feature_seeds;  // the feature-reconstruction rows' seeds (default: --seeds)
  geolam::cli::ProbeFlags flags;

  // Seeds of one row: the feature-reconstruction rows may keep fewer, since
  // no paired comparison reads them.
  int64_t seeds_of(const RowSpec& r) const { return r.feature() ? feature_seeds.value_or(flags.seeds) : flags.seeds; }
};

constexpr const char* kConfounderNote =
    "Mean distance between the codes of the same interval rendered as generated and with one confounder changed, "
    "over the mean distance to the code of another clip's motion (0: the change does not move the code; 1: as far "
    "as another motion).\n";

std::string fmt_minutes(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f min", s / 60.0);
  return buf;
}

// The newest training checkpoint of a run folder, or "" when it has none.
std::string newest_checkpoint(const std::string& run) {
  const fs::path dir = fs::path(run) / geolam::kLamRunCheckpoints;
  if (!fs::is_directory(dir)) return "";
  const strata::io::CheckpointManager m(dir.string(), 1000);
  const std::vector<int64_t> steps = m.steps();
  return steps.empty() ? "" : m.path_for(steps.back());
}

class Ablation {
 public:
  explicit Ablation(const AblateArgs& a, strata::train::Ranks<float> ranks = {})
      : a_(a), ranks_(ranks), probe_set_(a.probe_data) {
    base_ = geolam::lam_train_preset(a.train.preset);
    const int64_t steps = base_.steps, batch = base_.batch;
    const double lr = base_.lr;
    base_ = a.train;
    base_.steps = a.steps.value_or(steps);
    base_.batch = a.batch.value_or(batch);
    base_.lr = a.lr.value_or(lr);
    base_.out = a.out;  // each unit overrides it with its own run folder
    base_.resume = "auto";
    base_.progress = !a.flags.no_progress;
    if (base_.checkpoint_every == 0) base_.checkpoint_every = std::max<int64_t>(1, base_.steps / 10);
    base_.validate();
    for (const std::string& key : a.rows) {
      bool known = false;
      for (const RowSpec& r : row_specs()) known = known || key == r.key;
      if (!known) throw std::invalid_argument("--rows: unknown row '" + key + "'");
    }
    for (const RowSpec& r : row_specs())
      if (a.rows.empty() || std::find(a.rows.begin(), a.rows.end(), r.key) != a.rows.end()) specs_.push_back(r);
    data_opt_ = a.flags.data;
    data_opt_.progress = false;
    // Labels do not depend on the encoder; the mean row and the figure's clip choice read them from zero codes.
    labels_ = geolam::build_probe_data(
        probe_set_,
        [](const strata::Tensor<float>& x, const strata::Tensor<float>&) {
          return strata::zeros<float>({x.size(0), 1, 1});
        },
        data_opt_);
    (ranks_.rank().is_main() ? std::cerr : strata::train::nowhere())
        << "geolam_lam ablate: probe set '" << a.probe_data << "': " << labels_.robot.size() << " robot and "
              << labels_.human.size() << " human clips; " << specs_.size() << " rows x " << a.flags.seeds
              << " seeds" << (a.feature_seeds ? " (feature rows " + std::to_string(*a.feature_seeds) + ")" : std::string())
              << "; LAM preset " << base_.preset << ", " << base_.steps << " steps of " << base_.batch << "\n";
  }

  void run() {
    const auto start = std::chrono::steady_clock::now();
    if (ranks_.size() > 1) {  // this rank's share of the units; the tables come after, from their files
      const strata::train::RunRank me = ranks_.rank();
      int64_t k = 0;
      int stopped = 0;  // the exit status of a unit a signal stopped
      for (const RowSpec& spec : specs_)
        for (int64_t i = 0; i < a_.seeds_of(spec) && stopped == 0; ++i, ++k)
          if (k % me.size == me.rank) {
            try {
              (void)unit(spec, a_.flags.first_seed + static_cast<uint64_t>(i));
            } catch (const CLI::RuntimeError& e) {  // stopped: its checkpoint is saved
              stopped = e.get_exit_code();
            }
          }
      if (ranks_.any(stopped != 0)) throw geolam::cli::StoppedOnEveryRank{stopped != 0 ? stopped : 130};
      if (!me.is_main()) return;
    }
    results_.clear();
    bool projected = false;
    for (const RowSpec& spec : specs_) {
      geolam::ResultRow row{spec.name, {}};
      for (int64_t i = 0; i < a_.seeds_of(spec); ++i) {
        const uint64_t seed = a_.flags.first_seed + static_cast<uint64_t>(i);
        row.runs.push_back(unit(spec, seed));
        results_.push_back(row);
        write_tables();
        results_.pop_back();
      }
      results_.push_back(row);
      if (!projected && ran_units_ > 0 && spec.trained) {
        projected = true;
        std::cerr << "geolam_lam ablate: first row done; projected total " << fmt_minutes(projection(spec)) << "\n";
      }
    }
    write_tables();
    figure();
    const std::string png = (fs::path(a_.out) / "ablation.png").string();
    std::string why;
    if (geolam::plot_probe_rows(results_, png, &why))
      std::cerr << "geolam_lam ablate: wrote " << png << " (robot probe MSE per row, 95 % t-intervals)\n";
    else
      std::cerr << "geolam_lam ablate: no " << png << " (" << why << ")\n";
    std::cout << geolam::markdown_table(results_) << "\n" << geolam::markdown_paired(results_, comparisons());
    std::cerr << "geolam_lam ablate: done in "
              << fmt_minutes(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count())
              << "; table in " << (fs::path(a_.out) / "ablation.md").string() << "\n";
  }

 private:
  // One (row, seed): train (or resume, or skip), export, probe.
  geolam::ProbeResults unit(const RowSpec& spec, uint64_t seed) {
    const fs::path dir = fs::path(a_.out) / spec.key / ("seed-" + std::to_string(seed));
    const std::string done = (dir / "probe.json").string();
    if (fs::exists(done)) {
      std::cerr << "geolam_lam ablate: " << spec.key << " seed " << seed << ": finished earlier, skipped\n";
      return geolam::probe_results_from_json(strata::io::read_json_file(done));
    }
    ++ran_units_;
    fs::create_directories(dir);
    if (!spec.model) {
      geolam::ProbeResults r = geolam::run_mean_predictor(labels_, a_.flags.suite, seed);
      strata::io::write_json_file(done, geolam::to_json(r));
      return r;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const std::string encoder_path = train(spec, seed, dir.string());
    const auto t1 = std::chrono::steady_clock::now();
    const geolam::LatentActionEncoder enc = geolam::LatentActionEncoder::load(encoder_path);
    geolam::ProbeDataOptions dopt = data_opt_;
    dopt.image_size = enc.image_size();
    const geolam::ProbeData data = geolam::build_probe_data(
        probe_set_, [&enc](const strata::Tensor<float>& x, const strata::Tensor<float>& y) { return enc.encode(x, y); },
        dopt);
    geolam::ProbeResults r = geolam::run_probes(data, a_.flags.suite, seed);
    if (const geolam::ConfounderPairs* pairs = confounder_pairs(enc.image_size()))
      geolam::record_confounder_ratios(
          r, geolam::confounder_ratios(
                 *pairs, [&enc](const strata::Tensor<float>& x, const strata::Tensor<float>& y) { return enc.encode(x, y); },
                 a_.flags.data.batch));
    const auto t2 = std::chrono::steady_clock::now();
    r.seconds = std::chrono::duration<double>(t2 - t0).count();
    (spec.trained ? train_seconds_ : untrained_seconds_) += std::chrono::duration<double>(t1 - t0).count();
    (spec.trained ? trained_units_ : untrained_units_) += 1;
    probe_seconds_ += std::chrono::duration<double>(t2 - t1).count();
    ++probed_units_;
    strata::io::write_json_file(done, geolam::to_json(r));
    std::cerr << "geolam_lam ablate: " << spec.key << " seed " << seed << ": robot MSE " << r.robot_mse
              << ", human MSE " << r.human_mse << ", accuracy human " << r.human_accuracy << " robot "
              << r.robot_accuracy << " (" << r.seconds << " s)\n";
    return r;
  }

  // The paired-confounder pairs at the encoders' image size, rendered once
  // for every unit (nullptr when the test is off).
  const geolam::ConfounderPairs* confounder_pairs(int64_t image_size) {
    if (!pairs_built_) {
      pairs_built_ = true;
      const auto t0 = std::chrono::steady_clock::now();
      pairs_ = geolam::cli::confounder_pairs_for(probe_set_, a_.flags, image_size);
      if (pairs_)
        std::cerr << "geolam_lam ablate: paired-confounder test: " << pairs_->size()
                  << " intervals of human clips, each rendered under 3 changes ("
                  << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s)\n";
    }
    if (pairs_ && pairs_->first.size(1) != image_size)
      throw std::runtime_error("geolam_lam ablate: the encoders' image sizes differ");
    return pairs_ ? &*pairs_ : nullptr;
  }

  // The run's encoder, training (or continuing) the run when it has none.
  std::string train(const RowSpec& spec, uint64_t seed, const std::string& dir) {
    const std::string encoder = (fs::path(dir) / geolam::kLamRunEncoder).string();
    if (fs::exists(encoder)) {
      try {
        geolam::LatentActionEncoder::load(encoder);
        return encoder;
      } catch (const std::exception& e) {  // cut short while written: re-export from the last checkpoint
        std::cerr << "geolam_lam ablate: " << encoder << " does not load (" << e.what() << "); re-exporting\n";
      }
    }
    geolam::LamTrainOptions o = base_;
    o.out = dir;
    o.seed = seed;
    o.objective = spec.objective;
    o.train = spec.trained;
    std::cerr << "geolam_lam ablate: " << spec.key << " seed " << seed << ": training in " << dir << "\n";
    const geolam::LamTrainResult r = geolam::train_lam(o);
    if (r.stopped) {
      if (ranks_.size() == 1) write_tables();  // on several ranks, rank 0 writes them from the finished units
      std::cerr << "geolam_lam ablate: stopped; run the same command again to continue\n";
      throw CLI::RuntimeError(128 + r.signal);
    }
    return r.encoder;
  }

  // Seconds the whole ablation should take, from the units run so far.
  double projection(const RowSpec& first) const {
    const double per_train = trained_units_ > 0 ? train_seconds_ / trained_units_ : 0.0;
    const double per_probe = probed_units_ > 0 ? probe_seconds_ / probed_units_ : 0.0;
    double total = 0;
    bool past_first = false;
    for (const RowSpec& s : specs_) {
      if (!past_first) {
        past_first = s.key == std::string(first.key);
        continue;
      }
      if (s.model) total += static_cast<double>(a_.seeds_of(s)) * ((s.trained ? per_train : 0.1 * per_train) + per_probe);
    }
    return train_seconds_ + untrained_seconds_ + probe_seconds_ + total;
  }

  void write_tables() const {
    fs::create_directories(a_.out);
    const std::string md = geolam::markdown_table(results_) + "\n## Paired-confounder distances\n\n" +
                           geolam::markdown_confounder_table(results_) + "\n" + kConfounderNote +
                           "\n## Paired differences\n\n" + geolam::markdown_paired(results_, comparisons());
    const nlohmann::json j = {{"data", base_.data},
                              {"tokens", base_.tokens},
                              {"gfm", base_.gfm},
                              {"probe_data", a_.probe_data},
                              {"preset", base_.preset},
                              {"steps", base_.steps},
                              {"batch", base_.batch},
                              {"lr", base_.lr},
                              {"probe", geolam::cli::probe_flags_json(a_.flags)},
                              {"feature_seeds", a_.feature_seeds ? nlohmann::json(*a_.feature_seeds) : nlohmann::json()},
                              {"rows", geolam::rows_to_json(results_)},
                              {"paired", geolam::paired_to_json(results_, comparisons())}};
    geolam::write_text_atomic((fs::path(a_.out) / "ablation.md").string(), md);
    strata::io::write_json_file((fs::path(a_.out) / "ablation.json").string(), j);
  }

  // The qualitative PNG from the first seed's pixel-only and full checkpoints.
  void figure() const {
    if (a_.figure_examples < 1) return;
    const std::string seed_dir = "seed-" + std::to_string(a_.flags.first_seed);
    const std::string pixel = newest_checkpoint((fs::path(a_.out) / "pixel" / seed_dir).string());
    const std::string full = newest_checkpoint((fs::path(a_.out) / "full" / seed_dir).string());
    if (pixel.empty() || full.empty() || labels_.human.empty()) {
      std::cerr << "geolam_lam ablate: no qualitative figure (needs the pixel and full rows and human clips)\n";
      return;
    }
    std::shared_ptr<geolam::GeometricModel<float>> gfm = geolam::load_geometric_model(base_.gfm);
    const auto pixel_model = geolam::load_lam_checkpoint(pixel, gfm);
    const auto full_model = geolam::load_lam_checkpoint(full, gfm);
    const std::vector<geolam::Clip> clips = geolam::most_moving_clips(labels_.human, a_.figure_examples);
    const auto [image_t, image_tk] = geolam::clip_images(probe_set_, clips, gfm->config().image_size);
    const std::string path = (fs::path(a_.out) / "qualitative.png").string();
    geolam::save_qualitative_figure(path, *pixel_model, *full_model, image_t, image_tk);
    std::cerr << "geolam_lam ablate: wrote " << path << " (" << clips.size()
              << " rows: I^t | pixel-only | full | I^{t+k})\n";
  }

  const AblateArgs& a_;
  strata::train::Ranks<float> ranks_;
  geolam::LamTrainOptions base_;
  geolam::Dataset probe_set_;
  geolam::ProbeDataOptions data_opt_;
  geolam::ProbeData labels_;
  std::vector<RowSpec> specs_;
  std::vector<geolam::ResultRow> results_;
  std::optional<geolam::ConfounderPairs> pairs_;
  bool pairs_built_ = false;
  int64_t ran_units_ = 0, trained_units_ = 0, untrained_units_ = 0, probed_units_ = 0;
  double train_seconds_ = 0, untrained_seconds_ = 0, probe_seconds_ = 0;
};

const geolam::cli::RegisterCommand register_ablate{30, [](CLI::App& app) {
  auto args = std::make_shared<AblateArgs>();
  geolam::LamTrainOptions& o = args->train;
  o.preset = "small";
  CLI::App* sub = app.add_subcommand(
      "ablate", "Run the supervision ablation: train one LAM per objective and seed, probe each, write the table");
  sub->footer(
      "Rows: feature-f0, feature-f1, feature-f01 (feature reconstruction of the named GFM levels), pixel (L_pixel, "
      "no teacher), full (L_pixel + λ_geo·L_geo), random (the untrained initialization), mean (the training mean "
      "and majority class, no probe). Every row uses the same --data, seeds and probe protocol.\n"
      "Resumable: run the same command again after an interruption; finished units (a probe.json) are skipped, an "
      "interrupted training continues from its newest checkpoint. SIGINT/SIGTERM stop after saving a checkpoint.");
  using geolam::cli::at_least;
  using geolam::cli::positive_real;
  sub->add_option("--data", o.data, "Training dataset folder (its human clips train every LAM)")
      ->required()
      ->check(CLI::ExistingDirectory);
  sub->add_option("--tokens", o.tokens, "Geometry-motion tokens of --data (needed for the full row's L_geo)");
  sub->add_option("--gfm", o.gfm, "Pretrained geometric model (geolam_pretrain_gfm), frozen")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--probe-data", args->probe_data, "Held-out dataset folder with robot and human episodes to probe")
      ->required()
      ->check(CLI::ExistingDirectory);
  sub->add_option("--out", args->out, "Ablation folder (created): one run folder per row and seed, the tables")
      ->required();
  sub->add_option("--preset", o.preset, "LAM preset of every row: tiny or small")
      ->check(CLI::IsMember({"tiny", "small"}))
      ->capture_default_str();
  sub->add_option("--steps", args->steps, "Training steps per run (default: the preset's)")->check(at_least(1));
  sub->add_option("--batch", args->batch, "Clips per step (default: the preset's)")->check(at_least(1));
  sub->add_option("--lr", args->lr, "Peak learning rate (default: the preset's)")->check(positive_real());
  sub->add_option("--rows", args->rows,
                  "Rows to run, in table order (default: all of feature-f0 feature-f1 feature-f01 pixel full random "
                  "mean)");
  sub->add_option("--checkpoint-every", o.checkpoint_every,
                  "Checkpoint every N steps (default 0: a tenth of the steps), so an interrupted row resumes")
      ->check(at_least(0));
  sub->add_option("--figure-examples", args->figure_examples,
                  "Rows of the qualitative PNG (0: none); human held-out clips whose hand moves most")
      ->check(at_least(0))
      ->capture_default_str();
  sub->add_option("--threads", o.threads, "Worker threads (0: physical cores)")->check(at_least(0))->capture_default_str();
  geolam::cli::add_probe_flags(sub, args->flags);
  sub->add_option("--feature-seeds", args->feature_seeds,
                  "Seeds of the three feature-reconstruction rows (default: --seeds); no paired comparison reads them")
      ->check(at_least(1));
  sub->callback([args] {
    geolam::cli::MpiLaunch mpi;  // under mpirun: the units spread over the ranks
    try {
      mpi.run([&] {
        Ablation ablation(*args, {.parallel = mpi.parallel()});
        ablation.run();
      });
    } catch (const geolam::cli::StoppedOnEveryRank& s) {
      throw CLI::RuntimeError(s.exit_code);
    }
  });
}};

}  // namespace
