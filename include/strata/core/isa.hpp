#pragma once
/// @file
/// Which SIMD path the kernels of this translation unit compile to. The choice
/// is made at compile time from the compiler's flags (-march=native, -mavx2,
/// ...); STRATA_PORTABLE forces the portable path. Every translation unit of a
/// program must agree, or two definitions of the same inline kernel differ
/// (an ODR violation).
#if defined(STRATA_PORTABLE) && STRATA_PORTABLE
#define STRATA_ISA_PORTABLE 1
#elif defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
#define STRATA_ISA_AVX512 1
#elif defined(__AVX2__) && defined(__FMA__)
#define STRATA_ISA_AVX2 1
#else
#define STRATA_ISA_PORTABLE 1
#endif
/// @def STRATA_ISA_PORTABLE
/// Defined (as 1) when the kernels compile to the portable path; on the others STRATA_ISA_AVX512 or
/// STRATA_ISA_AVX2 is defined instead.

namespace strata {

/// The SIMD path of this translation unit: "avx512", "avx2" or "portable".
inline constexpr const char* isa_name() {
#if defined(STRATA_ISA_AVX512)
  return "avx512";
#elif defined(STRATA_ISA_AVX2)
  return "avx2";
#else
  return "portable";
#endif
}

}  // namespace strata
