#pragma once
// Tensor<T> with everything its methods need: views and in-place ops, and the
// autograd engine with the elementwise and reduction ops that view backward
// rules use. Library headers that only need the class include
// tensor_class.hpp, which keeps the include graph free of cycles.
#include "tensor_class.hpp"
#include "../ops/inplace.hpp"
#include "../ops/shape.hpp"
#include "../ops/reduce.hpp"
#include "../ops/elementwise.hpp"
#include "../autograd/engine.hpp"
