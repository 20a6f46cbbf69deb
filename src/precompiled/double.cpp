// strata::precompiled: the double instantiations (gradient checks, oracles).
#include "instantiate.hpp"

#define STRATA_T double
#include <strata/precompiled/instantiations.inc>
#undef STRATA_T
template class strata::Tensor<double>;
