#pragma once
// A geolam_pretrain_gfm run: the geometric-model stand-in (geometric_model.hpp)
// pretrained on frames of the synthetic world — depth L1 and normal cosine
// where a surface was hit, RGB reconstruction everywhere (pretrain.hpp) — on
// the one training loop (strata::train::TrainLoop), then saved as
// safetensors for the latent-action model, which loads and freezes it.
//
// A run is a function of its options: frames are drawn from the seed and the
// sample index (or, from a dataset, in a seeded order), so the same options
// give the same weights for any thread count, and a resumed run ends with the
// weights an uninterrupted one reaches.
#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include "../common/output_path.hpp"
#include "../world/config_json.hpp"
#include "frame_source.hpp"
#include "gfm_io.hpp"
#include "pretrain.hpp"
#include "preview.hpp"

namespace geolam {

inline constexpr const char* kGfmProgram = "geolam_pretrain_gfm";

struct GfmRunResult {
  bool stopped = false;  // a signal stopped the run (a checkpoint was saved, no weights file)
  int signal = 0;
  int64_t steps = 0;
};

// The run's options: the geolam_pretrain_gfm flags (examples/lam/pretrain_gfm.cpp).
struct GfmRunOptions {
  std::string preset = "tiny";
  std::string config;  // JSON file: {"model": {...}, "train": {...}}, each optional
  std::string out;
  std::optional<int64_t> steps, batch;
  std::optional<double> lr;
  std::optional<uint64_t> seed;
  int threads = 0;
  std::string data;
  std::string metrics;
  std::string preview;
  std::string resume = "none";
  std::string checkpoint_dir;
  int64_t checkpoint_every = 0;
  int64_t eval_every = 0;
  int64_t prefetch = 2;
  int64_t log_every = 25;
  // Alone, or one rank of a data-parallel job (strata/train/parallel.hpp):
  // each rank draws the batch, or batch / ranks with ranks.fixed_global_batch.
  strata::train::Ranks<float> ranks;
  // The model's matrix products (strata/ops/autocast.hpp); the optimizer and its state stay fp32.
  strata::Precision precision = strata::Precision::fp32;
};

namespace gfm_trainer_detail {
namespace fs = std::filesystem;
inline constexpr const char* kProgram = kGfmProgram;
inline constexpr int64_t kEvalFrames = 16;  // a fixed held-out batch, evaluated --eval-every steps

inline GfmLosses<float> evaluate_held_out(const GeometricModel<float>& model, const GfmBatch& b,
                                          const GfmTrainOptions& o) {
  strata::NoGradGuard ng;
  return geolam::gfm_losses(model, b, o);
}
}  // namespace gfm_trainer_detail

inline GfmRunResult train_gfm(const GfmRunOptions& a) {
  using namespace gfm_trainer_detail;
  // ---- configuration: preset, then the --config file, then flags
  geolam::GfmConfig model_cfg = geolam::gfm_preset(a.preset);
  geolam::GfmTrainOptions train = geolam::gfm_train_preset(a.preset);
  if (!a.config.empty()) config_json::overlay_model_and_train(a.config, model_cfg, train);
  if (a.steps) train.steps = *a.steps;
  if (a.batch) train.batch = *a.batch;
  if (a.lr) train.lr = *a.lr;
  if (a.seed) train.seed = *a.seed;
  model_cfg.validate();
  train.validate();
  if (a.threads > 0) strata::set_num_threads(a.threads);
  a.ranks.check(train.batch);
  const int64_t batch = a.ranks.per_rank(train.batch), global_batch = a.ranks.global(train.batch);
  const strata::train::RunRank rank = a.ranks.rank();
  std::ostream& say = rank.is_main() ? std::cerr : strata::train::nowhere();
  nlohmann::json run_config = {{"model", model_cfg}, {"train", train}};
  if (rank.size > 1) {  // a resume on another number of ranks, or another split, draws other frames
    run_config["world_size"] = rank.size;
    run_config["rank_batch"] = batch;
  }

  check_output_file(a.out, "--out");
  if (!a.preview.empty()) check_output_file(a.preview, "--preview");
  if (!a.metrics.empty()) check_output_file(a.metrics, "--metrics");
  const std::string ckpt_dir = a.checkpoint_dir.empty() ? a.out + ".ckpt" : a.checkpoint_dir;

  // ---- data: the world rendered on the fly, or a dataset folder
  const int size = static_cast<int>(model_cfg.image_size);
  std::unique_ptr<geolam::WorldFrames> world;
  std::unique_ptr<geolam::DatasetFrames> dataset;
  std::function<GfmBatch(const std::vector<int64_t>&)> make_batch;
  std::optional<strata::train::Sampler> sampler;
  // Held-out frames: another seed of the world (for a dataset, its first frames).
  geolam::WorldFrames eval_world(size, train.seed ^ 0xE7A1ull, train.human_fraction, train.robot_fraction);
  std::vector<int64_t> eval_idx(kEvalFrames);
  for (int64_t i = 0; i < kEvalFrames; ++i) eval_idx[static_cast<std::size_t>(i)] = i;
  GfmBatch eval_batch;
  if (a.data.empty()) {
    world = std::make_unique<geolam::WorldFrames>(size, train.seed, train.human_fraction, train.robot_fraction);
    make_batch = [w = world.get()](const std::vector<int64_t>& idx) { return w->batch(idx); };
    sampler.emplace(train.steps * global_batch,
                    strata::train::LoaderOptions{.batch_size = batch, .shuffle = false, .rank = rank.rank,
                                                 .world_size = rank.size});
    eval_batch = eval_world.batch(eval_idx);
    say << kProgram << ": rendering frames on the fly (" << train.human_fraction * 100 << "% human clips, "
              << train.robot_fraction * 100 << "% robot demos, the rest tabletop scenes), " << size << "x" << size
              << "\n";
  } else {
    dataset = std::make_unique<geolam::DatasetFrames>(a.data, size);
    const auto& s = dataset->summary();
    say << kProgram << ": dataset '" << a.data << "': " << s.episodes << " episodes, " << s.frames
              << " frames; geometry regenerated for " << s.with_geometry << " episodes\n";
    for (std::size_t i = 0; i < s.notes.size() && i < 5; ++i) say << "  " << s.notes[i] << "\n";
    if (s.notes.size() > 5) say << "  (" << s.notes.size() - 5 << " more without geometry)\n";
    if (dataset->size() < global_batch)
      throw std::runtime_error("--data '" + a.data + "' has " + std::to_string(dataset->size()) +
                               " frames, fewer than one batch of " + std::to_string(global_batch));
    make_batch = [d = dataset.get()](const std::vector<int64_t>& idx) { return d->batch(idx); };
    sampler.emplace(dataset->size(), strata::train::LoaderOptions{
                                         .batch_size = batch, .shuffle = true, .drop_last = true, .seed = train.seed,
                                         .rank = rank.rank, .world_size = rank.size});
    std::vector<int64_t> first(static_cast<std::size_t>(std::min<int64_t>(kEvalFrames, dataset->size())));
    for (std::size_t i = 0; i < first.size(); ++i) first[i] = static_cast<int64_t>(i);
    eval_batch = dataset->batch(first);
  }

  // ---- model, optimizer, and the loop (strata::train::TrainLoop: resume, stop, checkpoints, metrics, progress)
  strata::Generator init(train.seed);
  geolam::GeometricModel<float> model(model_cfg, init);
  a.ranks.replicate(model);  // rank 0's initialization on every rank
  geolam::GfmPretrainer trainer(model, train, a.ranks);
  strata::train::Resumable<float> state{
      .model = &model, .optimizer = &trainer.optimizer(), .scheduler = &trainer.scheduler()};
  strata::train::LoopOptions loop_options{.name = kProgram,
                                        .label = "gfm",
                                        .steps = train.steps,
                                        .checkpoint_dir = ckpt_dir,
                                        .keep_checkpoints = 2,
                                        .checkpoint_every = a.checkpoint_every,
                                        .resume = a.resume,
                                        .eval_every = a.eval_every,
                                        .metrics = a.metrics,
                                        .curves = a.metrics.empty()
                                                      ? std::string()
                                                      : std::filesystem::path(a.metrics).replace_extension(".png").string(),
                                        .curve_keys = {"loss", "depth_l1", "normal_cos", "rgb_mse"},
                                        .log_every = a.log_every,
                                        .precision = a.precision};
  strata::train::use_ranks(loop_options, a.ranks.parallel);
  strata::train::TrainLoop<float> loop(loop_options, state, run_config);
  strata::train::Prefetcher<GfmBatch> loader(*sampler, make_batch, a.prefetch);
  strata::train::bind_loader(loop, loader);
  loop.resume();
  say << kProgram << ": preset " << a.preset << ", " << model.num_parameters() << " parameters, "
            << train.steps << " steps of " << global_batch << " frames, " << strata::precision_name(a.precision) << ", "
            << strata::get_num_threads()
            << " threads" << (rank.size > 1 ? " per rank, " + std::to_string(rank.size) + " ranks" : std::string())
            << "\n";

  std::vector<geolam::GfmLosses<float>> evals;  // at the start, every --eval-every steps, at the end
  auto evaluate = [&](int64_t) -> strata::train::MetricRow {
    const geolam::GfmLosses<float>& e = evals.emplace_back(evaluate_held_out(model, eval_batch, train));
    return {{"loss", static_cast<double>(e.total.item())}, {"depth_l1", e.depth}, {"normal_cos", e.normal},
            {"rgb_mse", e.rgb}};
  };
  auto step_fn = [&](int64_t) {
    const geolam::GfmPretrainer::Step s = trainer.step(loader.next());
    return strata::train::StepOutput{
        .loss = s.loss,
        .metrics = {{"depth_l1", s.depth}, {"normal_cos", s.normal}, {"rgb_mse", s.rgb}, {"lr", s.lr},
                    {"grad_norm", s.grad_norm}},
        .shown = {{"depth", s.depth}, {"normal", s.normal}, {"rgb", s.rgb}}};
  };

  // ---- train
  const strata::train::LoopResult run = loop.run(step_fn, evaluate);
  if (run.stopped) return {.stopped = true, .signal = run.signal, .steps = run.steps};
  const int64_t step = run.steps;
  const double seconds = run.seconds;
  const geolam::GfmLosses<float>& eval_start = evals.front();
  const geolam::GfmLosses<float>& eval_end = evals.back();

  // ---- save
  strata::io::Metadata meta{{"generator", kProgram},
                            {"preset", a.preset},
                            {"gfm_train", nlohmann::json(train).dump()},
                            {"steps", std::to_string(step)},
                            {"data", a.data.empty() ? "world" : a.data}};
  if (rank.is_main()) geolam::save_geometric_model(a.out, model, meta);
  a.ranks.barrier();  // the weights are in place before any rank returns

  const int64_t ran = step - run.first_step;
  say << kProgram << ": " << ran << " steps in " << seconds << " s (" << (ran * global_batch) / std::max(seconds, 1e-9)
            << " frames/s)\n";
  if (!run.losses.empty())
    say << kProgram << ": train loss " << run.loss_head() << " (first 10 steps) -> " << run.loss_tail()
              << " (last 10)\n";
  say << kProgram << ": held-out loss " << eval_start.total.item() << " -> " << eval_end.total.item()
            << "  (depth L1 " << eval_start.depth << " -> " << eval_end.depth << " m, normal 1-cos "
            << eval_start.normal << " -> " << eval_end.normal << ", RGB MSE " << eval_start.rgb << " -> "
            << eval_end.rgb << ")\n";
  if (rank.is_main() && !a.preview.empty()) {
    strata::train::save_image_grid(a.preview, geolam::gfm_preview(model, eval_batch, 8), {.nrow = 8});
    say << kProgram << ": preview of held-out frames in '" << a.preview
              << "' (rows: input, reconstruction, depth target, depth, normal target, normals)\n";
  }
  if (const std::string cost = a.ranks.summary(); !cost.empty()) say << kProgram << ": " << cost << "\n";
  say << kProgram << ": saved '" << a.out << "'\n";
  return {.steps = step};
}

}  // namespace geolam
