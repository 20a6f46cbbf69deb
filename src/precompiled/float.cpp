// strata::precompiled: the float instantiations, and the symbol that names
// the instruction set they were compiled for (precompiled/isa_tag.hpp).
#include "instantiate.hpp"

#define STRATA_T float
#include <strata/precompiled/instantiations.inc>
#undef STRATA_T
template class strata::Tensor<float>;

namespace strata::precompiled {
extern const int STRATA_PRECOMPILED_ISA_SYMBOL;
const int STRATA_PRECOMPILED_ISA_SYMBOL = 1;
}  // namespace strata::precompiled
