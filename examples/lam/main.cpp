// geolam_lam: GeoLAM's latent-action model — train it, probe its codes,
// run the ablation. Each subcommand lives in its own cmd_*.cpp and
// registers itself (geolam/cli/commands.hpp), so this file knows none of them. A
// subcommand reports failure by throwing: a std::exception is printed and
// exits 1; CLI::RuntimeError(code) exits with `code` (e.g. 130 after SIGINT).
//
//   geolam_lam train --data data/train --tokens data/train/tokens --gfm runs/gfm_tiny.safetensors --out runs/lam_tiny
//   geolam_lam <subcommand> --help
#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

#include "geolam/cli/commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"GeoLAM's latent-action model on a frozen geometric foundation model: train it on action-free clips, "
               "probe its latent actions, run the supervision ablation.",
               "geolam_lam"};
  app.require_subcommand(1);
  app.footer(
      "On a shared, busy machine set OMP_WAIT_POLICY=passive: spinning OpenMP threads of competing processes slow "
      "every step many times over.");
  geolam::cli::add_registered_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {  // a subcommand's own exit status (it printed why); before ParseError, its base
    return e.get_exit_code();
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {  // a subcommand's callback failed
    std::cerr << "geolam_lam: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
