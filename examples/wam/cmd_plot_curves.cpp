// geolam_wam plot-curves: the curves of any GeoLAM training run's metrics
// file (metrics.jsonl of a WAM, LAM, state or GFM run) as a PNG, the picture
// every trainer draws at its end as curves.png, for runs made without it or
// with other keys.
//
//   geolam_wam plot-curves --metrics runs/wam/metrics.jsonl --keys loss action_mse --out curves.png
#include <CLI/CLI.hpp>

#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/train/plot.hpp>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"

namespace {

struct PlotCurvesArgs {
  std::string metrics, out, title;
  std::vector<std::string> keys{"loss"};
  bool linear = false;
};

const geolam::cli::RegisterCommand register_plot_curves{91, [](CLI::App& app) {
  auto args = std::make_shared<PlotCurvesArgs>();
  CLI::App* sub = app.add_subcommand(
      "plot-curves", "Plot a training run's metrics file (train and held-out curves per key) as a PNG (needs gnuplot)");
  sub->add_option("--metrics", args->metrics, "metrics.jsonl of a run")->required()->check(CLI::ExistingFile);
  sub->add_option("--keys", args->keys, "Keys to plot, one curve per split that logs them")->capture_default_str();
  sub->add_option("--title", args->title, "Title (default: the metrics file)");
  sub->add_flag("--linear", args->linear, "Linear y axis (default: logarithmic)");
  sub->add_option("--out", args->out, "PNG to write")->required();
  sub->callback([args] {
    geolam::check_output_file(args->out, "--out");
    std::string why;
    if (!strata::train::plot_metrics(args->metrics, args->out,
                                     {.keys = args->keys,
                                      .title = args->title.empty() ? args->metrics : args->title,
                                      .log_y = !args->linear},
                                     &why))
      throw std::runtime_error(why);
    std::printf("wrote %s\n", args->out.c_str());
  });
}};

}  // namespace
