// geolam_wam latency: inference latency per replanning step of a WAM
// artifact (wam/wam_latency.hpp), the median over fixed observations, with
// the anchor pass cached (once per replan, as deployed) and recomputed at
// every Euler step; both must give the same chunks.
//
//   geolam_wam latency --wam runs/wam_tiny/wam.safetensors --ev runs/ev.safetensors --threads 2
#include <CLI/CLI.hpp>

#include <iostream>
#include <memory>
#include <string>

#include "geolam/cli/commands.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/wam_artifact.hpp"
#include "geolam/wam/wam_latency.hpp"
#include "wam_cli.hpp"

namespace {

struct LatencyArgs {
  std::string wam, ev;
  int64_t observations = 8, repeats = 3, euler_steps = 10;
  int threads = 0;
};

void run_latency(const LatencyArgs& a) {
  if (a.threads > 0) strata::set_num_threads(a.threads);
  const geolam::WamArtifact artifact = geolam::load_wam_artifact(a.wam);
  const std::shared_ptr<geolam::FrameAutoencoder<float>> ev = geolam::load_frame_autoencoder(a.ev);
  geolam::FrameOptions frames;
  frames.width = frames.height = static_cast<int>(ev->config().image_size);
  std::cerr << geolam::cli::kWamProgram << " latency: " << a.observations << " observations x " << a.repeats
            << " repeats per variant, " << a.euler_steps << " Euler steps, " << strata::get_num_threads()
            << " threads\n";
  const geolam::LatencyReport r = geolam::measure_wam_latency(
      artifact, ev, geolam::latency_observations(a.observations, frames), a.euler_steps, a.repeats);
  std::cout << "latency per replanning step (median of " << r.replans << ", " << r.threads << " threads, N = "
            << r.euler_steps << "): cached anchor " << r.cached_ms << " ms, anchor recomputed at every Euler step "
            << r.recomputed_ms << " ms (x" << r.recomputed_ms / r.cached_ms << "); max chunk difference "
            << r.max_chunk_difference << "\n";
}

const geolam::cli::RegisterCommand register_latency{60, [](CLI::App& app) {
  auto args = std::make_shared<LatencyArgs>();
  using geolam::cli::at_least;
  CLI::App* sub = app.add_subcommand(
      "latency", "Median inference latency per replanning step: the anchor pass cached (deployed) vs recomputed at "
                 "every Euler step");
  sub->footer(
      "A replanning step is a whole policy call: E_v on the current frame, the anchor pass(es), N Euler steps of "
      "the Action DiT, the inverse standardization. Observations: the first frames of the first in-domain "
      "evaluation scenes; the two variants alternate on the same observations and noise. For the "
      "2-core figure pass --threads 2 on a quiet machine.");
  sub->add_option("--wam", args->wam, "WAM artifact (<run>/wam.safetensors)")->required()->check(CLI::ExistingFile);
  sub->add_option("--ev", args->ev, "The E_v the cache was built with")->required()->check(CLI::ExistingFile);
  sub->add_option("--observations", args->observations, "Observations timed per repeat")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--repeats", args->repeats, "Passes over the observations per variant")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--euler-steps", args->euler_steps, "N: Euler steps per replan")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--threads", args->threads, "Worker threads (0: physical cores)")
      ->check(at_least(0))
      ->capture_default_str();
  sub->callback([args] { run_latency(*args); });
}};

}  // namespace
