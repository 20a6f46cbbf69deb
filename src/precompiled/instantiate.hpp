#pragma once
// The precompiled library's translation units: each includes the public
// headers as a header-only user would (STRATA_PRECOMPILED unset) and then
// instantiates the list of include/strata/precompiled/instantiations.inc for
// one type, STRATA_T.
#if defined(STRATA_PRECOMPILED) && STRATA_PRECOMPILED
#error "the precompiled library is compiled without STRATA_PRECOMPILED (it defines what that declares extern)"
#endif
#include <strata/strata.hpp>
#include <strata/precompiled/isa_tag.hpp>

#define STRATA_INSTANTIATE template
