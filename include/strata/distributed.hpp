#pragma once
/// @file
/// Data-parallel training over MPI: the MPI environment and communicator, and
/// DistributedDataParallel. Not in strata.hpp: it needs MPI (the package
/// component `mpi`, target strata::mpi), which the rest of Strata does not.
#include "distributed/communicator.hpp"
#include "distributed/data_parallel.hpp"
#include "distributed/parallel.hpp"
