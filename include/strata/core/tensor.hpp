#pragma once
// Tensor<T> with its view and in-place methods. Library headers that only
// need the class include tensor_class.hpp, which keeps the include graph free
// of cycles.
#include "tensor_class.hpp"
#include "../ops/inplace.hpp"
#include "../ops/shape.hpp"
