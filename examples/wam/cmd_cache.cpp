// geolam_wam cache: the frozen features of a dataset, computed once
// (wam/feature_cache.hpp): E_v tokens of every frame and, for robot demos,
// Z* of each named LAM encoder; WAM training reads only this file.
//
//   geolam_wam cache --data data/robot --ev runs/ev.safetensors --out runs/cache.safetensors
//     --lam geolam=runs/lam/encoder.safetensors --lam pixel=runs/lam_pixel/encoder.safetensors
#include <CLI/CLI.hpp>

#include <chrono>
#include <iostream>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/wam/feature_cache.hpp"
#include "wam_cli.hpp"

namespace {

struct CacheArgs {
  std::string data, ev, out;
  std::vector<std::string> lams;  // name=path
  int64_t k = 10, batch = 32;
  geolam::cli::RunFlags run;
};

// "name=path" -> {name, path}; the name is how `train --lam` and compare refer to it.
std::pair<std::string, std::string> parse_lam(const std::string& s) {
  const auto eq = s.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == s.size())
    throw std::runtime_error("--lam: expected name=path (e.g. geolam=runs/lam/encoder.safetensors), got '" + s + "'");
  return {s.substr(0, eq), s.substr(eq + 1)};
}

void run_cache(const CacheArgs& a) {
  using geolam::cli::kWamProgram;
  geolam::check_output_file(a.out, "--out");
  a.run.apply();
  geolam::FeatureCacheBuildOptions o;
  o.k = a.k;
  o.batch = a.batch;
  std::set<std::string> names;
  for (const std::string& s : a.lams) {
    auto lam = parse_lam(s);
    if (!names.insert(lam.first).second) throw std::runtime_error("--lam: the name '" + lam.first + "' is given twice");
    o.lams.push_back(std::move(lam));
  }
  std::unique_ptr<strata::train::Progress> bar;  // made at the first call, when the total is known
  o.progress = [&](int64_t done, int64_t total) {
    if (!bar) bar = a.run.bar(total, "cache", std::max<int64_t>(1, total / 10));
    if (bar) bar->set_step(done);
  };
  const auto t0 = std::chrono::steady_clock::now();
  const geolam::FeatureCache cache = geolam::FeatureCache::build(a.data, a.ev, o);
  if (bar) bar->finish();
  cache.save(a.out);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  int64_t robot = 0, other = 0, frames = 0, robot_frames = 0;
  for (const geolam::CachedEpisode& e : cache.episodes()) {
    frames += e.num_frames();
    if (e.is_robot()) {
      ++robot;
      robot_frames += e.num_frames();
    } else {
      ++other;
    }
  }
  const geolam::FeatureCacheInfo& info = cache.info();
  std::cout << "cache: " << cache.episodes().size() << " episodes (" << robot << " robot demos, " << other
            << " action-free), " << frames << " frames (" << robot_frames << " robot); E_v tokens " << info.grid_h
            << "x" << info.grid_w << "x" << info.channels << ", k = " << info.k << "\n";
  std::cout << "  dataset hash " << info.dataset_hash << ", E_v hash " << info.ev_hash << "\n";
  for (const auto& [name, hash] : info.lam_hash)
    std::cout << "  LAM '" << name << "': Z* " << info.latent_tokens << "x" << info.latent_dim << ", hash " << hash
              << "\n";
  std::cout << "  cache hash " << cache.hash() << "; saved '" << a.out << "' in " << seconds << " s\n";
  if (robot == 0)
    std::cerr << kWamProgram << " cache: warning: no robot demonstrations; the world-action model cannot train on "
              << "this cache (only the video prior can)\n";
}

const geolam::cli::RegisterCommand register_cache{20, [](CLI::App& app) {
  auto args = std::make_shared<CacheArgs>();
  using geolam::cli::at_least;
  CLI::App* sub = app.add_subcommand(
      "cache", "Encode a dataset once with the frozen E_v and LAM encoders: E_v tokens of every frame, Z* = "
               "E_la(I^t, I^t+k) of every robot frame, actions, proprioception and task, in one file");
  sub->footer(
      "Every later stage (prior, train, eval's open-loop MSE, compare) reads the cache only and never runs the "
      "GFM or the IDM. The file records the hashes of the dataset, E_v and each LAM, and its own content hash: "
      "the comparison checks that its rows share one cache and that the pixel-LAM row's E_la differs from "
      "GeoLAM's.");
  sub->add_option("--data", args->data,
                  "Dataset folder (geolam_data generate) with robot demonstrations (for the WAM) and optionally "
                  "human clips (for the video prior)")
      ->required()
      ->check(CLI::ExistingDirectory);
  sub->add_option("--ev", args->ev, "Pretrained E_v (geolam_wam encoder)")->required()->check(CLI::ExistingFile);
  sub->add_option("--lam", args->lams,
                  "name=path of an exported LAM encoder (geolam_lam train's encoder.safetensors); repeatable. "
                  "Names used by compare: geolam (row 1), pixel (row 3, --objective pixel)")
      ->take_all();
  sub->add_option("--k", args->k, "Stride of Z*: the latent target is E_la(I^t, I^min(t+k, last))")
      ->check(at_least(1))
      ->capture_default_str();
  sub->add_option("--batch", args->batch, "Frames per encoder call")->check(at_least(1))->capture_default_str();
  sub->add_option("--out", args->out, "Cache file to write (safetensors, written atomically)")->required();
  args->run.add_to(sub);
  sub->callback([args] { run_cache(*args); });
}};

}  // namespace
