// geolam_lam: GeoLAM's latent-action model — train it, probe its codes,
// run the ablation. Each subcommand lives in its own cmd_*.cpp and
// registers itself (geolam/cli/commands.hpp), so this file knows none of them. A
// subcommand reports failure by throwing: a std::exception is printed and
// exits 1; CLI::RuntimeError(code) exits with `code` (e.g. 130 after SIGINT).
//
//   geolam_lam train --data data/train --tokens data/train/tokens --gfm runs/gfm_tiny.safetensors --out runs/lam_tiny
//   geolam_lam <subcommand> --help
#include <CLI/CLI.hpp>

#include "geolam/cli/commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"GeoLAM's latent-action model on a frozen geometric foundation model: train it on action-free clips, "
               "probe its latent actions, run the supervision ablation.",
               "geolam_lam"};
  app.footer(
      "On a shared, busy machine set OMP_WAIT_POLICY=passive: spinning OpenMP threads of competing processes slow "
      "every step many times over.");
  return geolam::cli::run_program(app, argc, argv);
}
