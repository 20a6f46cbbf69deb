// The guide's threads-and-determinism example
// (docs/guide/threads-and-determinism.md): the thread count Strata starts
// with, set_num_threads, results that are bitwise the same for 1, 2 and 3
// threads, and Generator seeds and offsets. ctest runs it; it exits non-zero,
// naming the check, if any of them fails.
#include <omp.h>

#include <cstdio>
#include <thread>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;

namespace {
void append(std::vector<float>& out, const Tensor<float>& t) {
  for (float v : t.to_vector()) out.push_back(v);
}

// Forward, backward and an optimizer step of a small model, big enough that
// the GEMMs, the reductions, the elementwise ops and the update all split
// their work over the threads.
std::vector<float> workload() {
  Generator gen(11);
  nn::MLP<float> net(64, 1024, gen, nn::MLPActivation::gelu, 8);
  Tensor<float> x = randn<float>({512, 64}, gen);
  Tensor<float> big = randn<float>({300000}, gen);
  Tensor<float> q = randn<float>({2, 4, 96, 32}, gen), k = randn<float>({2, 4, 96, 32}, gen);
  Tensor<float> loss = mse_loss(net(layer_norm(x, Shape{64})), zeros<float>({512, 8}));
  loss.backward();
  std::vector<float> out;
  append(out, loss);
  for (const auto& p : net.parameters()) append(out, p.grad());
  optim::AdamW<float> opt(net.parameters(), 1e-3);
  opt.step();
  for (const auto& p : net.parameters()) append(out, p);
  append(out, sum(big));                                 // one long reduction
  append(out, softmax(matmul(x, x.t()), -1).slice(0, 0, 4));
  append(out, scaled_dot_product_attention(q, k, k));
  return out;
}
}  // namespace

int main() {
  // ---- the default: one thread per physical core, and OpenMP follows Strata
  const int start = get_num_threads();
  std::printf("threads at start: %d (hardware threads: %u)\n", start, std::thread::hardware_concurrency());
  expect(start >= 1 && start <= static_cast<int>(std::thread::hardware_concurrency()),
         "the default is at most one thread per hardware thread");
  expect(omp_get_max_threads() == start, "Strata sets OpenMP's thread count to its own");

  // ---- the same bits for any thread count
  set_num_threads(1);
  expect(get_num_threads() == 1 && omp_get_max_threads() == 1, "set_num_threads(1)");
  const std::vector<float> one = workload();
  set_num_threads(2);
  const std::vector<float> two = workload();
  set_num_threads(3);  // more threads than this machine may have cores: still the same bits
  const std::vector<float> three = workload();
  expect(one == two && one == three, "results are bitwise equal for 1, 2 and 3 threads");
  set_num_threads(start);

  // ---- Generator: a value is a function of (seed, counter); a draw of n takes n counters
  Generator a(7);
  Tensor<float> first = randn<float>({3}, a);
  expect(a.seed() == 7 && a.offset() == 3, "a draw of 3 advances the offset by 3");
  Tensor<float> second = randn<float>({5}, a);
  Generator b(7);
  std::vector<float> joined = first.to_vector();
  for (float v : second.to_vector()) joined.push_back(v);
  expect(randn<float>({8}, b).to_vector() == joined, "two draws equal one draw of their total size");
  Generator c(0);
  c.set_state(7, 3);  // what a checkpoint stores and restores
  expect(randn<float>({5}, c).to_vector() == second.to_vector(), "set_state(seed, offset) replays a draw");
  a.manual_seed(7);  // back to offset 0
  expect(randn<float>({3}, a).to_vector() == first.to_vector(), "manual_seed restarts the stream");
  expect(dropout(ones<float>({1000}), 0.5, true, b).to_vector() !=
             dropout(ones<float>({1000}), 0.5, true, b).to_vector(),
         "dropout draws from the generator it is given");

  if (failures) return 1;
  std::printf("threads and determinism: all checks passed\n");
  return 0;
}
