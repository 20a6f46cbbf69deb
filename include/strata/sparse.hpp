#pragma once
/// @file
/// The sparse layer (component strata::sparse, needs SuiteSparse): CHOLMOD-backed
/// sparse matrices and differentiable sparse ops. Not part of strata.hpp, so
/// that the core never needs SuiteSparse's headers.
#include "sparse/cholmod_common.hpp"
#include "sparse/sparse_matrix.hpp"
#include "sparse/spmm.hpp"
