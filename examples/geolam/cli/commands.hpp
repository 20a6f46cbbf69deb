#pragma once
// Subcommands of the GeoLAM programs (geolam_lam, geolam_wam). Each cmd_*.cpp
// file adds one subcommand to its program through a static RegisterCommand,
// so main.cpp needs no list of them and a subcommand lives in the file named
// for it (each program links only its own cmd_*.cpp, so has its own list):
//
//   const geolam::cli::RegisterCommand register_probe{20, [](CLI::App& app) {
//     auto* sub = app.add_subcommand("probe", "...");
//     ...
//     sub->callback([opts] { run_probe(*opts); });
//   }};
//
// `order` fixes the order of the subcommands in --help (geolam_lam: train 10, probe 20, ablate 30).
// The registrars are named for their command so that a program's files can
// be compiled as one unit (the programs are unity builds).
#include <CLI/CLI.hpp>

#include <algorithm>
#include <exception>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

namespace geolam::cli {

using AddCommand = void (*)(CLI::App&);

inline std::vector<std::pair<int, AddCommand>>& command_registry() {
  static std::vector<std::pair<int, AddCommand>> registry;
  return registry;
}

struct RegisterCommand {
  RegisterCommand(int order, AddCommand add) { command_registry().emplace_back(order, add); }
};

// Adds every registered subcommand to app, in their order.
inline void add_registered_commands(CLI::App& app) {
  auto commands = command_registry();
  std::stable_sort(commands.begin(), commands.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [order, add] : commands) add(app);
}

// main() of a program made of registered subcommands: adds them to app
// (which requires one), parses, and maps the outcome to an exit status: a
// subcommand's own status, CLI11's for a bad command line, 1 with
// "<program>: error: ..." for an exception from a subcommand.
inline int run_program(CLI::App& app, int argc, char** argv) {
  app.require_subcommand(1);
  add_registered_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {  // a subcommand's own exit status (it printed why); before ParseError, its base
    return e.get_exit_code();
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {  // a subcommand's callback failed
    std::cerr << app.get_name() << ": error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

}  // namespace geolam::cli
