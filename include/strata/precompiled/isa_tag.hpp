#pragma once
/// @file
/// The name of the symbol that says which instruction set the precompiled
/// library was compiled for (its kernels branch on it: core/isa.hpp, and
/// AVX512-BF16 for the bf16 paths). A program compiled for another set would
/// link kernels that differ from the ones its own headers inline, an ODR
/// violation; instead it fails to link, naming the symbol it looked for
/// (strata::precompiled::built_for_<isa>). See precompiled/extern.hpp.
#include "../core/isa.hpp"

#if defined(STRATA_ISA_AVX512) && defined(__AVX512BF16__)
#define STRATA_PRECOMPILED_ISA_SYMBOL built_for_avx512_bf16
#elif defined(STRATA_ISA_AVX512)
#define STRATA_PRECOMPILED_ISA_SYMBOL built_for_avx512
#elif defined(STRATA_ISA_AVX2)
#define STRATA_PRECOMPILED_ISA_SYMBOL built_for_avx2
#else
#define STRATA_PRECOMPILED_ISA_SYMBOL built_for_portable
#endif
