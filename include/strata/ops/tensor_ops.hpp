#pragma once
/// @file
/// Tensor<T> complete: the class (core/tensor.hpp) and the methods that are
/// ops, defined with their backward rules in the headers below — views
/// (reshape, permute, slice, expand, ...), in-place updates (add_, mul_, ...),
/// backward() — together with the elementwise ops and reductions their
/// backward rules call. Headers above the class that use a tensor's methods
/// include this one.
#include "../autograd/engine.hpp"
#include "../core/tensor.hpp"
#include "elementwise.hpp"
#include "inplace.hpp"
#include "reduce.hpp"
#include "shape.hpp"
#include "sum.hpp"
