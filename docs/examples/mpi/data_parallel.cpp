// The guide's data-parallel example (docs/guide/data-parallel.md): the
// training loop's MLP on y = exp(-x²/2), each rank fitting its share of every
// batch, DistributedDataParallel averaging the gradients, and
// strata::train::TrainLoop saving checkpoints on rank 0 alone. ctest runs it
// under `mpirun -np 2`; it checks that both ranks end with the same weights
// and that the loss fell, and exits non-zero otherwise.
#include <cstdio>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include <strata/distributed.hpp>
#include <strata/strata.hpp>
#include <strata/train.hpp>

using namespace strata;
namespace fs = std::filesystem;

struct Mlp : nn::Module<float> {
  std::shared_ptr<nn::Linear<float>> fc1, fc2;
  explicit Mlp(Generator& g) {
    fc1 = register_module("fc1", std::make_shared<nn::Linear<float>>(1, 32, g));
    fc2 = register_module("fc2", std::make_shared<nn::Linear<float>>(32, 1, g));
  }
  Tensor<float> forward(const Tensor<float>& x) const { return fc2->forward(tanh(fc1->forward(x))); }
};

int main(int argc, char** argv) {
  return distributed::run_main(argc, argv, [](distributed::Communicator& world) {
    Generator init(world.rank()), data(1);  // different initializations: the wrapper makes them rank 0's
    const Tensor<float> x = rand<float>({256, 1}, data) * 6.0f - 3.0f;
    const Tensor<float> y = exp(x * x * -0.5f);
    Mlp net(init);
    distributed::MpiParallel<float> parallel(world);
    parallel.replicate(net);  // rank 0's weights everywhere; backward() averages the gradients
    optim::AdamW<float> opt(net.parameters(), 1e-2);
    // 16 rows per rank and step: a global batch of 16 x world size.
    train::Sampler sampler(256, {.batch_size = 16, .shuffle = true, .seed = 2, .rank = world.rank(),
                                 .world_size = world.size()});

    // Every rank names the same folder: rank 0 writes it, the others wait for each checkpoint.
    std::string dir = (fs::temp_directory_path() / ("strata-guide-ddp-" + std::to_string(::getpid()))).string();
    world.broadcast(dir, 0);
    train::Resumable<float> state{.model = &net, .optimizer = &opt};
    train::LoopOptions lo{.name = "ddp", .steps = 300, .checkpoint_dir = dir, .checkpoint_every = 100,
                          .progress = false};
    train::use_ranks(lo, &parallel);
    train::TrainLoop<float> loop(lo, state, {{"world_size", world.size()}});
    train::bind_loader(loop, sampler);
    const train::LoopResult r = loop.run([&](int64_t) {
      const Tensor<int64_t> idx = from_vector(sampler.next());
      const Tensor<float> loss = mse_loss(net.forward(index_select(x, 0, idx)), index_select(y, 0, idx));
      opt.zero_grad();
      parallel.backward(loss);
      opt.step();
      return train::StepOutput{.loss = parallel.mean(loss.item())};
    });

    // The same weights on every rank, bit for bit.
    std::vector<float> mine, root;
    for (const auto& p : net.parameters())
      for (float v : p.to_vector()) mine.push_back(v);
    root = mine;
    world.broadcast(std::span<float>(root), 0);
    const bool same = world.all_agree(mine == root);
    const bool fell = r.loss_tail() < 0.1 * r.loss_head();
    if (world.is_main()) {
      fs::remove_all(dir);
      std::printf("%d ranks, %lld steps of %d rows: loss %.4f -> %.4f\n%s\n", world.size(),
                  static_cast<long long>(r.steps), 16 * world.size(), r.loss_head(), r.loss_tail(),
                  parallel.summary().c_str());
      std::printf("%s\n", same && fell ? "every rank holds the same weights; the loss fell tenfold" : "FAILED");
    }
    if (!(same && fell)) throw Error("data_parallel: the ranks disagree or the loss did not fall");
  });
}
