// geolam_wam encoder: pretrains E_v, the framewise RGB autoencoder standing
// in for the paper's Wan2.2 video VAE (wam/frame_autoencoder.hpp), on
// rendered world frames, and saves it frozen for every later stage.
//
//   geolam_wam encoder --out runs/ev.safetensors
//   geolam_wam encoder --out runs/ev.safetensors --steps 600 --config ev.json
#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <iostream>
#include <memory>
#include <numeric>
#include <optional>
#include <string>
#include <vector>

#include "geolam/cli/commands.hpp"
#include "geolam/common/output_path.hpp"
#include "geolam/wam/frame_autoencoder.hpp"
#include "geolam/wam/frame_autoencoder_io.hpp"
#include "geolam/wam/frame_autoencoder_train.hpp"
#include "wam_cli.hpp"

namespace {

constexpr int64_t kHeldOutFrames = 32;

struct EncoderArgs {
  std::string out, config;
  std::optional<int64_t> steps, batch, image_size;
  std::optional<double> lr;
  std::optional<uint64_t> seed;
  geolam::cli::RunFlags run;
};

// Reconstruction MSE on frames of another seed than the training stream's.
double held_out_mse(const geolam::FrameAutoencoder<float>& ae, const geolam::FrameAutoencoderTrainOptions& o) {
  geolam::FrameAutoencoderTrainOptions other = o;
  other.seed = geolam::mix_seed(o.seed, 0x48656C64ull /* "Held" */);
  const geolam::WorldFrames frames = geolam::frame_autoencoder_frames(ae.config().image_size, other);
  std::vector<int64_t> idx(kHeldOutFrames);
  std::iota(idx.begin(), idx.end(), 0);
  strata::NoGradGuard ng;
  return static_cast<double>(ae.reconstruction_loss(frames.batch(idx).images).item());
}

void run_encoder(const EncoderArgs& a) {
  using geolam::cli::kWamProgram;
  geolam::FrameAutoencoderConfig model_cfg;
  geolam::FrameAutoencoderTrainOptions train;
  if (!a.config.empty()) geolam::config_json::overlay_model_and_train(a.config, model_cfg, train);
  if (a.image_size) model_cfg.image_size = *a.image_size;
  if (a.steps) train.steps = *a.steps;
  if (a.batch) train.batch = *a.batch;
  if (a.lr) train.lr = *a.lr;
  if (a.seed) train.seed = *a.seed;
  model_cfg.validate();
  train.validate();
  geolam::check_output_file(a.out, "--out");
  a.run.apply();

  strata::Generator init(train.seed);
  geolam::FrameAutoencoder<float> ae(model_cfg, init);
  std::cerr << kWamProgram << " encoder: E_v " << model_cfg.image_size << "x" << model_cfg.image_size << " -> "
            << model_cfg.grid() << "x" << model_cfg.grid() << " tokens x " << model_cfg.channels << ", "
            << ae.num_parameters() << " parameters; " << train.steps << " steps of " << train.batch
            << " rendered frames, " << strata::get_num_threads() << " threads\n";
  const double before = held_out_mse(ae, train);
  double head = 0, tail = 0;
  const int64_t n = std::min<int64_t>(10, train.steps);
  const auto t0 = std::chrono::steady_clock::now();
  const geolam::FrameAutoencoderStep last = geolam::pretrain_frame_autoencoder(
      ae, train,
      [&](const geolam::FrameAutoencoderStep& s) {
        if (s.step < n) head += s.loss / static_cast<double>(n);
        if (s.step >= train.steps - n) tail += s.loss / static_cast<double>(n);
      },
      a.run.loop(std::string(kWamProgram) + " encoder", "E_v"));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double after = held_out_mse(ae, train);
  geolam::save_frame_autoencoder(a.out, ae,
                                 {{"generator", std::string(kWamProgram) + " encoder"},
                                  {"frame_autoencoder_train", nlohmann::json(train).dump()},
                                  {"final_loss", std::to_string(last.loss)},
                                  {"held_out_mse", std::to_string(after)}});
  std::cerr << kWamProgram << " encoder: " << train.steps << " steps in " << seconds << " s; train MSE " << head
            << " (first " << n << ") -> " << tail << " (last " << n << "); held-out MSE " << before << " -> "
            << after << " (" << kHeldOutFrames << " frames of another seed)\n";
  std::cout << "E_v: held-out reconstruction MSE " << after << " (untrained " << before << "), saved '" << a.out
            << "'\n";
}

const geolam::cli::RegisterCommand register_encoder{10, [](CLI::App& app) {
  auto args = std::make_shared<EncoderArgs>();
  using geolam::cli::at_least;
  using geolam::cli::positive_real;
  using geolam::cli::unsigned_integer;
  CLI::App* sub = app.add_subcommand(
      "encoder", "Pretrain E_v, the framewise RGB autoencoder (stand-in for the Wan2.2 video VAE), on rendered world "
                 "frames, and save it for the cache, the policy and the pictures");
  sub->footer(
      "Loss: pixel MSE of the reconstruction. Frames are rendered on the fly (human clips, robot demos, tabletop "
      "scenes) from --seed and the sample index, so the same flags give the same weights. E_v is deliberately not "
      "the geometric model: the Fast-WAM-style baseline reading only E_v tokens inherits no geometry.");
  sub->add_option("--out", args->out, "E_v weights file to write (safetensors, written atomically)")->required();
  sub->add_option("--config", args->config,
                  "JSON file {\"model\": {FrameAutoencoderConfig keys}, \"train\": {FrameAutoencoderTrainOptions "
                  "keys}}, each optional, laid over the defaults")
      ->check(CLI::ExistingFile);
  sub->add_option("--image-size", args->image_size,
                  "Frame size S in pixels (default 96; a multiple of the patch size, 24 by default, and the size of the "
                  "dataset's frames)")
      ->check(at_least(1));
  sub->add_option("--steps", args->steps, "Optimizer steps (default 300)")->check(at_least(1));
  sub->add_option("--batch", args->batch, "Frames per step (default 8)")->check(at_least(1));
  sub->add_option("--lr", args->lr, "Peak AdamW learning rate (default 2e-3)")->check(positive_real());
  sub->add_option("--seed", args->seed, "Seed of the initialization and of the rendered frames (default 0)")
      ->check(unsigned_integer());
  args->run.add_to(sub);
  sub->callback([args] { run_encoder(*args); });
}};

}  // namespace
