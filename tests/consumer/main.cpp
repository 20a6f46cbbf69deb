// The consumer: a program outside strata that uses it as a user would. It
// includes every public header (those of the optional components in
// sparse.cpp, nlopt.cpp and mpi.cpp), uses a bit of each area, checks the results and
// exits non-zero if any check fails. CMakeLists.txt builds it with -Wall
// -Wextra -Wpedantic -Wshadow -Werror, so a warning from a strata header fails
// the build, and fails configure if a public header is missing from the lists
// below.
#include <strata/attention.hpp>
#include <strata/attention/bf16_tiles.hpp>
#include <strata/attention/flash.hpp>
#include <strata/attention/flash_tiles.hpp>
#include <strata/attention/kv_cache.hpp>
#include <strata/attention/options.hpp>
#include <strata/attention/reference.hpp>
#include <strata/attention/sdpa.hpp>
#include <strata/attention/softmax_kernels.hpp>
#include <strata/attention/tile_kernels.hpp>
#include <strata/autograd/engine.hpp>
#include <strata/autograd/function.hpp>
#include <strata/autograd/grad_mode.hpp>
#include <strata/autograd/node.hpp>
#include <strata/autograd/print.hpp>
#include <strata/core/allocator.hpp>
#include <strata/core/dtype.hpp>
#include <strata/core/error.hpp>
#include <strata/core/factories.hpp>
#include <strata/core/generator.hpp>
#include <strata/core/isa.hpp>
#include <strata/core/iterate.hpp>
#include <strata/core/kernels.hpp>
#include <strata/core/parallel.hpp>
#include <strata/core/profiler.hpp>
#include <strata/core/shape.hpp>
#include <strata/core/storage.hpp>
#include <strata/core/tensor.hpp>
#include <strata/io.hpp>
#include <strata/io/checkpoint.hpp>
#include <strata/io/crc32c.hpp>
#include <strata/io/file.hpp>
#include <strata/io/file_dtype.hpp>
#include <strata/io/json_file.hpp>
#include <strata/io/npy.hpp>
#include <strata/io/safetensors.hpp>
#include <strata/io/safetensors_header.hpp>
#include <strata/io/staged_folder.hpp>
#include <strata/io/temp_file.hpp>
#include <strata/nn.hpp>
#include <strata/nn/attention.hpp>
#include <strata/nn/dit.hpp>
#include <strata/nn/embedding.hpp>
#include <strata/nn/init.hpp>
#include <strata/nn/linear.hpp>
#include <strata/nn/mlp.hpp>
#include <strata/nn/module.hpp>
#include <strata/nn/norm.hpp>
#include <strata/nn/pooling.hpp>
#include <strata/nn/posembed.hpp>
#include <strata/nn/transformer.hpp>
#include <strata/ops/activation.hpp>
#include <strata/ops/autocast.hpp>
#include <strata/ops/dropout.hpp>
#include <strata/ops/elementwise.hpp>
#include <strata/ops/gemm.hpp>
#include <strata/ops/gemm_bf16_kernels.hpp>
#include <strata/ops/gemm_kernels.hpp>
#include <strata/ops/index.hpp>
#include <strata/ops/inplace.hpp>
#include <strata/ops/join.hpp>
#include <strata/ops/linalg.hpp>
#include <strata/ops/loss.hpp>
#include <strata/ops/norm.hpp>
#include <strata/ops/reduce.hpp>
#include <strata/ops/shape.hpp>
#include <strata/ops/softmax.hpp>
#include <strata/ops/sum.hpp>
#include <strata/ops/tensor_ops.hpp>
#include <strata/ops/vec_math.hpp>
#include <strata/optim.hpp>
#include <strata/optim/adam.hpp>
#include <strata/optim/clip.hpp>
#include <strata/optim/ema.hpp>
#include <strata/optim/optimizer.hpp>
#include <strata/optim/schedule.hpp>
#include <strata/optim/sgd.hpp>
#include <strata/precompiled/isa_tag.hpp>
#include <strata/strata.hpp>
#include <strata/testing/gradcheck.hpp>
#include <strata/train.hpp>
#include <strata/train/image.hpp>
#include <strata/train/loader.hpp>
#include <strata/train/loop.hpp>
#include <strata/train/metrics.hpp>
#include <strata/train/parallel.hpp>
#include <strata/train/plot.hpp>
#include <strata/train/progress.hpp>
#include <strata/train/resume.hpp>
#include <strata/train/signals.hpp>
// Only for a program that links strata::precompiled (strata.hpp includes it
// then too): it declares the library's instantiations extern, which a
// header-only program would then fail to link.
#if defined(STRATA_PRECOMPILED) && STRATA_PRECOMPILED
#include <strata/precompiled/extern.hpp>
#endif

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <memory>
#include <span>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include "consumer.hpp"

using namespace strata;
namespace fs = std::filesystem;

namespace {

double max_abs_diff(const Tensor<float>& a, const Tensor<float>& b) { return max(abs(sub(a, b))).item(); }

// Tensors, shapes, views, dtypes and the allocator.
int core() {
  consumer::Checks c("core");
  Tensor<float> a = arange<float>(6).reshape({2, 3});
  c.expect(a.shape() == Shape({2, 3}) && a(1, 2) == 5.0f, "arange and reshape");
  Tensor<float> at = a.t();
  c.expect(!at.is_contiguous() && at(2, 1) == 5.0f && at.contiguous().is_contiguous(), "transpose is a view");
  c.expect(sum(a).item() == 15.0f && sum(a, 0).to_vector() == std::vector<float>{3, 5, 7}, "sum");
  Tensor<int64_t> ints = a.to<int64_t>();
  c.expect(ints.dtype() == Dtype::i64 && ints(1, 1) == 4, "dtype conversion");
  Generator g1(7), g2(7);
  c.expect(randn<float>({16}, g1).to_vector() == randn<float>({16}, g2).to_vector(), "a seed gives the same numbers");
  c.expect(eye<double>(3).to_vector() == std::vector<double>{1, 0, 0, 0, 1, 0, 0, 0, 1}, "eye");
  Tensor<float> z = zeros<float>({2, 2});
  z.set({0, 1}, 3.0f);
  z.add_(1.0f);
  c.expect(z.to_vector() == std::vector<float>{1, 4, 1, 1}, "set and in-place add");
  c.expect(memory_stats().peak_bytes > 0, "the caching allocator counts its bytes");
  bool threw = false;
  try {
    (void)a.reshape({4, 2});
  } catch (const ShapeError&) {
    threw = true;
  }
  c.expect(threw, "a bad reshape throws ShapeError");
  return c.failed();
}

// Autograd: gradient descent on a linear model, a custom function, gradcheck,
// printing.
int autograd_area() {
  consumer::Checks c("autograd");
  Generator gen(42);
  Tensor<float> x = randn<float>({64, 1}, gen);
  Tensor<float> y = x * 2.0f + 1.0f;
  Tensor<float> w = zeros<float>({1, 1}).requires_grad_();
  Tensor<float> b = zeros<float>({1}).requires_grad_();
  for (int step = 0; step < 300; ++step) {
    Tensor<float> loss = mse_loss(linear(x, w, b), y);
    w.zero_grad();
    b.zero_grad();
    loss.backward();
    NoGradGuard no_grad;
    w.sub_(w.grad() * 0.1f);
    b.sub_(b.grad() * 0.1f);
  }
  std::printf("autograd: fitted y = %.3f x + %.3f\n", static_cast<double>(w.item()), static_cast<double>(b.item()));
  c.near(w.item(), 2.0, 1e-2, "gradient descent finds w = 2");
  c.near(b.item(), 1.0, 1e-2, "gradient descent finds b = 1");

  auto cube = [](const Tensor<double>& t) {
    return autograd::custom_function<double>(
        "cube", {t}, [](const auto& in) { return in[0] * in[0] * in[0]; },
        [](const auto& in, const auto&, const auto& g) { return autograd::Grads<double>{g * in[0] * in[0] * 3.0}; });
  };
  Tensor<double> t = tensor<double>({0.5, -1.5, 2.0}).requires_grad_();
  sum(cube(t)).backward();
  c.expect(t.grad().to_vector() == std::vector<double>{0.75, 6.75, 12.0}, "a custom function's backward");
  Generator g2(1);
  GradcheckResult r = gradcheck(
      [&](const auto& in) { return sum(mul(softmax(cube(in[0]), 1), tanh(in[1]))); },
      {randn<double>({2, 3}, g2), randn<double>({2, 3}, g2)});
  if (!r) std::fprintf(stderr, "%s\n", r.message.c_str());
  c.expect(static_cast<bool>(r), "gradcheck of softmax, tanh and the custom function");

  std::ostringstream printed;
  printed << tensor<float>({1.0f, 2.5f});
  c.expect(printed.str().rfind("tensor(", 0) == 0, "printing");
  return c.failed();
}

// Ops: matmul (also under bf16 autocast), softmax, norms, losses, indexing and joins.
int ops() {
  consumer::Checks c("ops");
  Tensor<float> a = tensor<float>({1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor<float> b = tensor<float>({1, 0, 0, 1, 1, 1}, {3, 2});
  c.expect(matmul(a, b).to_vector() == std::vector<float>{4, 5, 10, 11}, "matmul");
  {
    AutocastGuard bf16;  // small integers are exact in bf16: the same product
    c.expect(matmul(a, b).to_vector() == std::vector<float>{4, 5, 10, 11}, "matmul under bf16 autocast");
  }
  Tensor<float> s = softmax(a, 1);
  c.near(sum(s, 1).to_vector()[1], 1.0, 1e-6, "softmax rows sum to 1");
  c.near(max_abs_diff(log_softmax(a, 1), log(s)), 0.0, 1e-5, "log_softmax is log of softmax");
  Tensor<float> n = layer_norm(a, Shape{3});
  c.near(mean(n, 1).to_vector()[0], 0.0, 1e-6, "layer_norm centres each row");
  Tensor<float> logits = tensor<float>({2.0f, 0.0f, 0.0f, 0.0f, 3.0f, 0.0f}, {2, 3});
  Tensor<int64_t> target = tensor<int64_t>({0, 1});
  const double want = 0.5 * (std::log(2.0 + std::exp(2.0)) - 2.0 + std::log(2.0 + std::exp(3.0)) - 3.0);
  c.near(cross_entropy(logits, target).item(), want, 1e-5, "cross_entropy");
  c.expect(argmax(logits, 1).to_vector() == std::vector<int64_t>{0, 1}, "argmax");
  Tensor<float> joined = cat(std::vector<Tensor<float>>{a, a}, 0);
  c.expect(joined.shape() == Shape({4, 3}) && stack(std::vector<Tensor<float>>{a, a}, 0).shape() == Shape({2, 2, 3}),
           "cat and stack");
  c.expect(index_select(joined, 0, tensor<int64_t>({3, 0})).to_vector() == std::vector<float>{4, 5, 6, 1, 2, 3},
           "index_select");
  c.expect(where(gt(a, 3.0f), a, zeros_like(a)).to_vector() == std::vector<float>{0, 0, 0, 4, 5, 6}, "where");
  Generator gen(3);
  c.expect(dropout(a, 0.5, false, gen).to_vector() == a.to_vector(), "dropout is the identity in eval");
  c.near(gelu(tensor<float>({0.0f})).item(), 0.0, 0.0, "gelu(0) = 0");
  return c.failed();
}

// Attention: the flash kernel against the reference, causal and with GQA.
int attention() {
  consumer::Checks c("attention");
  Generator gen(5);
  // 7 queries after 9 keys: causal lets query i read keys 0 .. i + 2.
  Tensor<float> q = randn<float>({1, 4, 7, 16}, gen), k = randn<float>({1, 2, 9, 16}, gen),
                v = randn<float>({1, 2, 9, 16}, gen);
  AttentionOptions<float> opt;
  opt.causal = true;
  AttentionStats stats;
  opt.impl = AttentionImpl::flash;
  Tensor<float> fast = scaled_dot_product_attention(q, k, v, opt, &stats);
  opt.impl = AttentionImpl::reference;
  Tensor<float> ref = scaled_dot_product_attention(q, k, v, opt);
  c.expect(fast.shape() == Shape({1, 4, 7, 16}) && stats.ran == AttentionImpl::flash, "flash ran");
  c.near(max_abs_diff(fast, ref), 0.0, 1e-4, "flash agrees with the reference");
  KVCache<float> cache(1);
  cache.append(0, k, v);
  c.expect(cache.num_layers() == 1, "a KV cache takes keys and values");
  return c.failed();
}

struct Net : nn::Module<float> {
  std::shared_ptr<nn::Embedding<float>> embed;
  std::shared_ptr<nn::TransformerBlock<float>> block;
  std::shared_ptr<nn::LayerNorm<float>> norm;
  std::shared_ptr<nn::Linear<float>> head;
  explicit Net(Generator& gen) {
    embed = register_module("embed", std::make_shared<nn::Embedding<float>>(10, 16, gen));
    block = register_module("block", std::make_shared<nn::TransformerBlock<float>>(
                                         nn::TransformerConfig{.dim = 16, .num_heads = 2}, gen));
    norm = register_module("norm", std::make_shared<nn::LayerNorm<float>>(16));
    head = register_module("head", std::make_shared<nn::Linear<float>>(16, 10, gen));
  }
  // tokens [B, N] -> logits [B, N, 10]
  Tensor<float> forward(const Tensor<int64_t>& tokens) const {
    AttentionOptions<float> causal;
    causal.causal = true;
    return head->forward(norm->forward(block->forward(embed->forward(tokens), causal)));
  }
};

// nn modules and optimizers: a small causal transformer learns to copy the
// previous token; its state dict moves into a second one.
int nn_and_optim() {
  consumer::Checks c("nn+optim");
  Generator gen(11);
  Net net(gen);
  optim::AdamW<float> opt(net.parameters(), 1e-2);
  optim::LRScheduler<float> sched(opt, optim::CosineWarmup(5, 60));
  optim::EMA<float> ema(net, 0.9);
  Tensor<int64_t> tokens = randint<int64_t>(0, 10, {8, 12}, gen);
  Tensor<int64_t> inputs = tokens.slice(1, 1, 12), previous = tokens.slice(1, 0, 11);
  double first = 0, last = 0;
  for (int step = 0; step < 60; ++step) {
    Tensor<float> loss = cross_entropy(net.forward(inputs).reshape({-1, 10}), previous.reshape({-1}));
    opt.zero_grad();
    loss.backward();
    optim::clip_grad_norm_(net.parameters(), 1.0);
    opt.step();
    sched.step();
    ema.update(net);
    (step == 0 ? first : last) = loss.item();
  }
  c.expect(last < 0.5 * first, "training halves the loss");

  Generator other(12);
  Net copy(other);
  copy.load_state_dict(net.state_dict());
  c.near(max_abs_diff(copy.forward(inputs), net.forward(inputs)), 0.0, 0.0, "a loaded state dict gives the same output");

  nn::MLP<float> mlp(4, 8, gen);
  optim::SGD<float> sgd(mlp.parameters(), 0.1);
  Tensor<float> x = randn<float>({5, 4}, gen);
  const float before = mse_loss(mlp.forward(x), zeros<float>({5, 4})).item();
  for (int step = 0; step < 20; ++step) {
    Tensor<float> loss = mse_loss(mlp.forward(x), zeros<float>({5, 4}));
    sgd.zero_grad();
    loss.backward();
    sgd.step();
  }
  c.expect(mse_loss(mlp.forward(x), zeros<float>({5, 4})).item() < before, "SGD lowers an MLP's loss");
  return c.failed();
}

// io: safetensors and .npy round trips, in memory.
int io_area() {
  consumer::Checks c("io");
  Generator gen(2);
  nn::Linear<float> lin(3, 2, gen);
  std::string bytes = io::serialize_safetensors(io::to_entries(lin.state_dict()));
  io::SafetensorsFile file = io::SafetensorsFile::from_bytes(bytes);
  c.expect(file.size() == 2 && file.get<float>("weight").to_vector() == lin.weight.to_vector(),
           "safetensors round trip");
  c.expect(file.has_checksums() && io::crc32c(std::string_view("123456789")) == 0xE3069283u,
           "files carry CRC32C checksums");
  c.expect(io::temp_path_for("w.safetensors").string().find(".tmp-" + io::temp_host_name()) != std::string::npos,
           "temp files are named for their host");
  Tensor<double> m = arange<double>(12).reshape({3, 4});
  std::string npy = io::npy_to_bytes(m);
  Tensor<double> back = io::npy_from_bytes<double>(std::as_bytes(std::span<const char>(npy.data(), npy.size())));
  c.expect(back.shape() == m.shape() && back.to_vector() == m.to_vector(), ".npy round trip");
  const std::string doc = io::json_text_with_digest(nlohmann::ordered_json{{"files", 2}});
  c.expect(io::verify_json_digest(doc, true, "doc"), "JSON files carry their digest");
  const fs::path out = fs::temp_directory_path() / ("strata-consumer-staged-" + std::to_string(::getpid()));
  {
    io::StagedFolder folder(out.string());
    io::write_json_file((folder.path() / "index.json").string(), nlohmann::json{{"files", 2}});
    folder.commit();
  }
  c.expect(io::read_json_file((out / "index.json").string())["files"] == 2, "a staged folder, committed");
  fs::remove_all(out);
  return c.failed();
}

// train: a short TrainLoop with checkpoints in a scratch folder, resumed; a PNG grid.
int train_area() {
  consumer::Checks c("train");
  const fs::path dir = fs::temp_directory_path() / ("strata-consumer-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  auto run = [&](int64_t steps, const std::string& resume) {
    Generator init(0), data(1);
    const Tensor<float> x = rand<float>({64, 1}, data) * 2.0f - 1.0f;
    const Tensor<float> y = x * x;
    nn::MLP<float> net(1, 16, init, nn::MLPActivation::gelu, 1);
    optim::AdamW<float> opt(net.parameters(), 1e-2);
    train::Sampler sampler(64, {.batch_size = 16, .shuffle = true, .seed = 3});
    train::Resumable<float> state{.model = &net, .optimizer = &opt};
    train::TrainLoop<float> loop({.name = "consumer",
                                  .steps = steps,
                                  .checkpoint_dir = (dir / "checkpoints").string(),
                                  .resume = resume,
                                  .metrics = (dir / "metrics.jsonl").string(),
                                  .progress = false,
                                  .project_after = 0},
                                 state, nlohmann::json{{"lr", 1e-2}});
    train::bind_loader(loop, sampler);
    return loop.run([&](int64_t) {
      const Tensor<int64_t> idx = from_vector(sampler.next());
      const Tensor<float> loss = mse_loss(net.forward(index_select(x, 0, idx)), index_select(y, 0, idx));
      opt.zero_grad();
      loss.backward();
      opt.step();
      return train::StepOutput{.loss = loss.item()};
    });
  };
  const train::LoopResult first = run(20, "none");
  const train::LoopResult rest = run(30, "auto");
  c.expect(first.steps == 20 && rest.first_step == 20 && rest.steps == 30, "a run resumes from its checkpoint");
  c.expect(!train::read_metrics((dir / "metrics.jsonl").string()).empty(), "metrics are logged");
  fs::remove_all(dir);

  Generator gen(4);
  std::vector<uint8_t> png = train::encode_png(train::image_grid(rand<float>({4, 8, 8, 3}, gen)));
  c.expect(png.size() > 8 && png[1] == 'P' && png[2] == 'N' && png[3] == 'G', "an image grid encodes as PNG");
  return c.failed();
}

}  // namespace

int main() {
  int failed = 0;
  try {
    failed = core() + autograd_area() + ops() + attention() + nn_and_optim() + io_area() + train_area();
#ifdef CONSUMER_HAVE_SPARSE
    failed += consumer::run_sparse();
#endif
#ifdef CONSUMER_HAVE_NLOPT
    failed += consumer::run_nlopt();
#endif
#ifdef CONSUMER_HAVE_MPI
    failed += consumer::run_mpi();
#endif
  } catch (const std::exception& e) {
    std::printf("consumer: FAILED: %s\n", e.what());
    return 1;
  }
  std::printf("consumer: %s\n", failed == 0 ? "all checks passed" : "FAILED");
  return failed == 0 ? 0 : 1;
}
