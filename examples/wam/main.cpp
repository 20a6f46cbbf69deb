// geolam_wam: GeoLAM's world-action model (paper, "Latent Action for World
// Action Model") — the frozen encoders' features, the video prior, the
// coupled transition–control training, closed-loop evaluation, latency, the
// pictures and the three-row comparison. Each subcommand lives in its own
// cmd_*.cpp and registers itself (geolam/cli/commands.hpp), so this file knows
// none of them. A subcommand reports failure by throwing: a std::exception is
// printed and exits 1; CLI::RuntimeError(code) exits with `code` (e.g. 130
// after SIGINT).
//
//   geolam_wam encoder --out runs/ev.safetensors
//   geolam_wam cache --data data/robot --ev runs/ev.safetensors --lam geolam=runs/lam/encoder.safetensors --out runs/cache.safetensors
//   geolam_wam prior --cache runs/cache.safetensors --out runs/prior.safetensors
//   geolam_wam train --cache runs/cache.safetensors --prior runs/prior.safetensors --out runs/wam_tiny
//   geolam_wam eval --wam runs/wam_tiny/wam.safetensors --ev runs/ev.safetensors --references
//   geolam_wam <subcommand> --help
#include <CLI/CLI.hpp>

#include "geolam/cli/commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"GeoLAM's world-action model: a Video DiT and an Action DiT jointly denoising latent actions and "
               "action chunks (coupled transition-control flow matching) over frozen E_v and E_la features; train "
               "it, evaluate it closed loop in the robot simulator, compare it with a Fast-WAM-style baseline.",
               "geolam_wam"};
  app.footer(
      "Pipeline: encoder -> cache (with the LAM encoders of `geolam_lam train`) -> prior -> train -> eval, or "
      "compare for all rows at once.\nOn a shared, busy machine set OMP_WAIT_POLICY=passive: spinning OpenMP "
      "threads of competing processes slow every step many times over.");
  return geolam::cli::run_program(app, argc, argv);
}
