// The guide's profiler example (docs/guide/profiler.md): a profiler::Session
// around three training steps of a small MLP, a scope of our own, the printed
// table, and the entries read as data. ctest runs it; it exits non-zero,
// naming the check, if any of them fails.
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;

namespace {
// The calls recorded under (name, phase), or -1 when there is no such entry.
int64_t calls_of(const std::string& name, profiler::Phase phase) {
  for (const auto& e : profiler::entries())
    if (e.name == name && e.phase == phase) return e.calls;
  return -1;
}
}  // namespace

int main() {
  Generator gen(0);
  nn::MLP<float> net(16, 64, gen, nn::MLPActivation::gelu, 1);  // two Linear layers
  optim::AdamW<float> opt(net.parameters(), 1e-3);
  Tensor<float> x = randn<float>({256, 16}, gen), y = randn<float>({256, 1}, gen);

  std::ostringstream table;
  {
    profiler::Session session;  // on, with empty counters, until the end of this block
    for (int step = 0; step < 3; ++step) {
      Tensor<float> loss = mse_loss(net(x), y);
      opt.zero_grad();
      loss.backward();
      profiler::Scope scope("optimizer step");  // any block can be timed under a name of its own
      opt.step();
    }
    profiler::print(table);
  }
  std::cout << table.str();

  using profiler::Phase;
  expect(calls_of("linear", Phase::forward) == 6, "two Linear layers, three steps: 6 forward calls");
  expect(calls_of("linear backward", Phase::backward) == 6, "a backward entry per recorded op");
  expect(calls_of("mse_loss", Phase::forward) == 3 && calls_of("optimizer step", Phase::forward) == 3,
         "composite ops and our own scope");
  // The backward closures run ops too; those are listed under their own names.
  expect(calls_of("matmul", Phase::forward) > 0, "ops called by a backward are listed as well");

  const auto entries = profiler::entries();
  bool sorted = true;
  for (std::size_t i = 1; i < entries.size(); ++i) sorted = sorted && entries[i - 1].total_ms >= entries[i].total_ms;
  expect(sorted, "entries() are sorted by total time, largest first");
  expect(table.str().rfind("op ", 0) == 0 && table.str().find("allocator: peak") != std::string::npos,
         "print() writes the table and the allocator line");

  // Off again: nothing more is recorded, and what was recorded stays until the next Session.
  (void)mse_loss(net(x), y);
  expect(!profiler::enabled() && calls_of("mse_loss", Phase::forward) == 3, "no recording outside a Session");

  if (failures) return 1;
  std::printf("profiler: all checks passed\n");
  return 0;
}
