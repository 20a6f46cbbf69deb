// The consumer's use of strata::mpi (built where that component exists). It
// runs as one plain process, outside mpirun, so it does not start MPI: it
// checks what a program sees before MPI_Init, and the defaults.
#include <strata/distributed.hpp>
#include <strata/distributed/communicator.hpp>
#include <strata/distributed/data_parallel.hpp>
#include <strata/distributed/parallel.hpp>

#include <string>

#include "consumer.hpp"

int consumer::run_mpi() {
  namespace sd = strata::distributed;
  Checks c("mpi");
  std::string what;
  try {
    (void)sd::Communicator::world();
  } catch (const sd::DistributedError& e) {
    what = e.what();
  }
  c.expect(what.find("MPI is not initialized") != std::string::npos, "a communicator before MPI_Init is an error");
  c.expect(sd::DataParallelOptions{}.bucket_bytes == 25 << 20, "buckets of 25 MiB by default, as PyTorch's");
  return c.failed();
}
