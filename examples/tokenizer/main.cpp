// geolam_tokenizer: teacher files -> geometry-motion token files, the
// training targets M* of GeoLAM's L_geo (examples/geolam/tokenizer/).
//
//   geolam_tokenizer data/train/teacher --out data/train/tokens     # the files its teacher.json lists
//   geolam_tokenizer teacher_00003.safetensors --out t3.safetensors --regions 2x2
//   geolam_tokenizer data/train/teacher --out tok --config tokenizer.json --epsilon 0
//   geolam_tokenizer --print-config > tokenizer.json                # the defaults, to edit
//
// One token file per teacher file: into a folder (teacher_00000 ->
// tokens_00000.safetensors, plus tokens.json, an index with per-file stats),
// or, for a single input, to the named .safetensors file. A token folder is
// built beside --out and renamed into place, tokens.json last, so a failed
// run leaves none; a teacher folder without its teacher.json is refused. A bad
// input file stops the run with a message naming it and exit status 1. Flags override
// --config; the output does not depend on --threads.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <strata/core/parallel.hpp>
#include <strata/train/progress.hpp>

#include "geolam/world/config_json.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/teacher/teacher_file.hpp"
#include "geolam/tokenizer/token_file.hpp"
#include "geolam/tokenizer/tokenizer.hpp"

namespace fs = std::filesystem;

namespace {

struct Args {
  std::vector<std::string> inputs;
  std::string out, config, regions, reliability;
  double alpha = 0, beta = 0, gamma = 0, epsilon = 0, min_scale = 0;
  int threads = 0;
  bool print_config = false;
  bool force = false;
};

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// "4x4" -> (4, 4)
std::pair<int64_t, int64_t> parse_regions(const std::string& s) {
  auto x = s.find('x');
  auto number = [](const std::string& p) -> int64_t {
    if (p.empty() || p.size() > 3 || p.find_first_not_of("0123456789") != std::string::npos) return -1;
    return std::stoll(p);
  };
  const int64_t a = x == std::string::npos ? -1 : number(s.substr(0, x)), b = x == std::string::npos ? -1 : number(s.substr(x + 1));
  if (a < 1 || b < 1) throw std::runtime_error("--regions must be ROWSxCOLS with positive integers (e.g. 4x4), got '" + s + "'");
  return {a, b};
}

// The config from --config, then the flags given on the command line.
geolam::TokenizerConfig make_config(const Args& a, const CLI::App& app) {
  geolam::TokenizerConfig cfg;
  if (!a.config.empty()) cfg = geolam::config_json::read_file(a.config, "--config").get<geolam::TokenizerConfig>();
  if (app.count("--regions")) std::tie(cfg.regions_h, cfg.regions_w) = parse_regions(a.regions);
  if (app.count("--alpha")) cfg.alpha = a.alpha;
  if (app.count("--beta")) cfg.beta = a.beta;
  if (app.count("--gamma")) cfg.gamma = a.gamma;
  if (app.count("--epsilon")) cfg.epsilon = a.epsilon;
  if (app.count("--min-scale")) cfg.min_scale = a.min_scale;
  if (app.count("--reliability")) cfg.reliability = geolam::reliability_rule_from_string(a.reliability);
  geolam::validate(cfg);
  return cfg;
}

// Inputs: files as given; a folder is a complete geolam_teacher folder: its files as teacher.json lists
// them (a folder whose teacher run did not finish has none, and is refused).
std::vector<fs::path> expand_inputs(const std::vector<std::string>& inputs) {
  std::vector<fs::path> files;
  for (const auto& in : inputs) {
    const fs::path p(in);
    if (fs::is_directory(p)) {
      const std::vector<std::string> listed = geolam::teacher_folder_files(in);
      if (listed.empty()) throw std::runtime_error("teacher folder '" + in + "' lists no teacher files");
      files.insert(files.end(), listed.begin(), listed.end());
    } else if (fs::is_regular_file(p)) {
      files.push_back(p);
    } else {
      throw std::runtime_error("input '" + in + "' is neither a file nor a folder");
    }
  }
  return files;
}

// teacher_00012.safetensors -> tokens_00012.safetensors; other names get a .tokens suffix.
std::string token_file_name(const fs::path& teacher) {
  std::string stem = teacher.stem().string();
  if (stem.rfind("teacher", 0) == 0) return "tokens" + stem.substr(7) + ".safetensors";
  return stem + ".tokens.safetensors";
}

struct Totals {
  int64_t clips = 0, pairs = 0, valid = 0;
  double reliability = 0;                       // sum over clips of the mean reliability
  double abs_sum[geolam::kTokenChannels] = {};  // over valid (clip, region) pairs
};

void accumulate(const geolam::GeometryTokens& m, Totals& t) {
  const int64_t B = m.clips(), R = m.regions();
  const float* tok = m.tokens.data();
  const uint8_t* v = m.valid.data();
  for (int64_t i = 0; i < B * R; ++i) {
    if (!v[i]) continue;
    ++t.valid;
    for (int64_t c = 0; c < geolam::kTokenChannels; ++c) t.abs_sum[c] += std::abs(tok[i * geolam::kTokenChannels + c]);
  }
  for (int64_t b = 0; b < B; ++b) t.reliability += m.mean_reliability.data()[b];
  t.clips += B;
  t.pairs += B * R;
}

int run(const Args& a, const geolam::TokenizerConfig& cfg) {
  if (a.print_config) {
    std::cout << nlohmann::json(cfg).dump(2) << "\n";
    return 0;
  }
  if (a.inputs.empty()) throw std::runtime_error("no input: give teacher files or folders (see --help)");
  if (a.out.empty()) throw std::runtime_error("--out is required (a folder, or a .safetensors file for one input)");
  if (a.threads > 0) strata::set_num_threads(a.threads);
  const std::vector<fs::path> files = expand_inputs(a.inputs);
  const bool to_file = fs::path(a.out).extension() == ".safetensors";
  if (to_file && files.size() != 1)
    throw std::runtime_error("--out '" + a.out + "' names one file but there are " + std::to_string(files.size()) +
                             " inputs; give a folder");
  // A folder is built beside --out and renamed into place with tokens.json,
  // so a failed run leaves no token folder (or the previous one).
  std::optional<strata::io::StagedFolder> folder;
  if (!to_file) folder.emplace(geolam::stage_output_folder(a.out, a.force, "--out", geolam::kTokensIndexFile));

  Totals tot;
  nlohmann::json index = nlohmann::json::array();
  strata::train::Progress bar(static_cast<int64_t>(files.size()), {.desc = "tokenize", .every = 10});
  double seconds = 0;
  for (const fs::path& in : files) {
    const geolam::TeacherFile teacher = geolam::load_teacher(in.string());
    const auto t0 = std::chrono::steady_clock::now();
    const geolam::GeometryTokens m = geolam::tokenize(teacher.outputs, cfg);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const fs::path out = to_file ? fs::path(a.out) : folder->path() / token_file_name(in);
    geolam::save_tokens(out.string(), m, in.string());
    accumulate(m, tot);
    double rel = 0;
    for (int64_t b = 0; b < m.clips(); ++b) rel += m.mean_reliability.data()[b];
    index.push_back({{"file", out.filename().string()},
                     {"source", in.string()},
                     {"clips", m.clips()},
                     {"mean_reliability", m.clips() ? rel / static_cast<double>(m.clips()) : 0.0},
                     {"valid_fraction", m.valid_fraction()}});
    bar.update(1, {{"clips", static_cast<double>(tot.clips)}});
  }
  bar.finish();
  if (folder) {
    geolam::write_token_index(folder->path().string(), index, cfg);
    folder->commit();
  }

  const double nc = static_cast<double>(std::max<int64_t>(tot.clips, 1));
  const double nv = static_cast<double>(std::max<int64_t>(tot.valid, 1));
  std::printf("geolam_tokenizer: %lld clips from %zu teacher file(s) -> %s\n", static_cast<long long>(tot.clips),
              files.size(), a.out.c_str());
  std::printf("  regions %lldx%lld (%lld per clip), mean reliability %.3f, valid regions %.1f%%, %.0f clips/s\n",
              static_cast<long long>(cfg.regions_h), static_cast<long long>(cfg.regions_w),
              static_cast<long long>(cfg.regions()), tot.reliability / nc,
              tot.pairs ? 100.0 * static_cast<double>(tot.valid) / static_cast<double>(tot.pairs) : 0.0,
              seconds > 0 ? static_cast<double>(tot.clips) / seconds : 0.0);
  std::printf("  mean |token| over valid regions:");
  for (int64_t c = 0; c < geolam::kTokenChannels; ++c)
    std::printf(" %s %.4f", geolam::kTokenChannelNames[c], tot.abs_sum[c] / nv);
  std::printf("\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  const geolam::TokenizerConfig d;
  CLI::App app{"geolam_tokenizer: teacher files (from geolam_teacher or a real 4D teacher) -> geometry-motion "
               "token files M* (tokens [B,R,7], valid [B,R]) for GeoLAM's geometry loss"};
  app.add_option("inputs", a.inputs,
                 "Teacher files, or geolam_teacher folders (the files their teacher.json lists; a folder without one "
                 "is refused)");
  app.add_option("--out", a.out,
                 "Output folder (one tokens_*.safetensors per input, plus tokens.json), or a .safetensors file "
                 "when there is one input; a folder must be new or empty, and appears when complete");
  app.add_flag("--force", a.force, "Replace an existing output folder (all of it) once the new one is complete");
  app.add_option("--regions", a.regions, "Region grid ROWSxCOLS over the image (default 4x4)");
  app.add_option("--alpha", a.alpha, "delta3d = tanh(dp / (alpha * scene scale)) (default " + num(d.alpha) + ")");
  app.add_option("--beta", a.beta,
                 "delta2d = tanh(r / beta), deltam = tanh(|r| / beta), image units (default " + num(d.beta) + ")");
  app.add_option("--gamma", a.gamma,
                 "Weight g(x) = eps + (1 - eps)(1 - exp(-x / gamma)) of residual motion x (default " +
                     num(d.gamma) + ")");
  app.add_option("--epsilon", a.epsilon,
                 "Floor eps of g in [0,1): > 0 makes a seen static region valid with a zero token (default " +
                     num(d.epsilon) + ")");
  app.add_option("--reliability", a.reliability, "Reliability from visibility and confidence: product or min (default product)")
      ->check(CLI::IsMember({"product", "min"}));
  app.add_option("--min-scale", a.min_scale, "Lower bound of the scene scale, metres (default " + num(d.min_scale) + ")");
  app.add_option("--config", a.config, "TokenizerConfig JSON (see --print-config); flags override it")->check(CLI::ExistingFile);
  app.add_option("--threads", a.threads, "Worker threads (default: physical cores); the output does not depend on it")
      ->check(CLI::Range(1, 256));
  app.add_flag("--print-config", a.print_config, "Print the tokenizer config these flags give, as JSON, and exit");
  CLI11_PARSE(app, argc, argv);
  try {
    return run(a, make_config(a, app));
  } catch (const std::exception& e) {
    std::cerr << "geolam_tokenizer: error: " << e.what() << "\n";
    return 1;
  }
}
