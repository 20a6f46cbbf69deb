#pragma once
/// @file
/// Included at the end of strata/strata.hpp when STRATA_PRECOMPILED is set (the
/// CMake target strata::precompiled sets it for whatever links it): declares
/// the float and double instantiations of the tensor core, autograd, ops and
/// attention (instantiations.inc) extern, so this translation unit links the
/// library's compiled copies instead of instantiating and optimizing its own.
/// Inline code the headers define in classes (nn modules, optimizers) still
/// compiles here.
#include "isa_tag.hpp"

namespace strata::precompiled {
extern const int STRATA_PRECOMPILED_ISA_SYMBOL;
namespace {
// Referenced from every translation unit that uses the library, so a program
// compiled for another instruction set than the library fails to link.
[[gnu::used]] const int* const isa_check = &STRATA_PRECOMPILED_ISA_SYMBOL;
}  // namespace
}  // namespace strata::precompiled

#define STRATA_INSTANTIATE extern template
#define STRATA_T float
#include "instantiations.inc"
#undef STRATA_T
#define STRATA_T double
#include "instantiations.inc"
#undef STRATA_T
#undef STRATA_INSTANTIATE

extern template class strata::Tensor<float>;
extern template class strata::Tensor<double>;
