// A rank that throws while its peer waits in a collective: run_main prints
// which rank failed and why, and ends every rank at once (ctest checks the
// message and that the job ends well inside its timeout).
#include <span>
#include <vector>

#include <strata/distributed.hpp>

int main(int argc, char** argv) {
  return strata::distributed::run_main(argc, argv, [](strata::distributed::Communicator& world) {
    for (int step = 0; step < 1000; ++step) {
      if (world.rank() == 1 && step == 3) throw strata::ValueError("boom at step 3");
      std::vector<double> x{1.0};
      world.all_reduce(std::span<double>(x));  // from step 3 on, rank 0 waits here for a peer that is gone
    }
  });
}
