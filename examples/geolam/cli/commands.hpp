#pragma once
// Subcommands of the GeoLAM programs (geolam_lam, geolam_wam). Each cmd_*.cpp
// file adds one subcommand to its program through a static RegisterCommand,
// so main.cpp needs no list of them and a subcommand lives in the file named
// for it (each program links only its own cmd_*.cpp, so has its own list):
//
//   static const geolam::cli::RegisterCommand reg{20, [](CLI::App& app) {
//     auto* sub = app.add_subcommand("probe", "...");
//     ...
//     sub->callback([opts] { run_probe(*opts); });
//   }};
//
// `order` fixes the order of the subcommands in --help (geolam_lam: train 10, probe 20, ablate 30).
#include <CLI/CLI.hpp>

#include <algorithm>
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

}  // namespace geolam::cli
