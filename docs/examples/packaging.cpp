// The guide's packaging example (docs/guide/packaging.md): a program that
// includes the umbrella headers, says which kernels it was compiled for and
// whether it links strata::precompiled, and checks that the instruction set
// follows the compiler's flags. ctest runs it (linked to strata::precompiled
// when that library is built); it exits non-zero, naming the check, if any
// of them fails.
#include <cstdio>
#include <string_view>

#include <strata/io.hpp>
#include <strata/strata.hpp>
#include <strata/train.hpp>

// The kernels are chosen at compile time, from the flags (core/isa.hpp).
constexpr std::string_view kExpectedIsa =
#if defined(STRATA_PORTABLE) && STRATA_PORTABLE
    "portable";  // forced, whatever -march says
#elif defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
    "avx512";
#elif defined(__AVX2__) && defined(__FMA__)
    "avx2";
#else
    "portable";
#endif
static_assert(std::string_view(strata::isa_name()) == kExpectedIsa, "isa_name() follows the compiler's flags");

int main() {
  using namespace strata;
#if defined(STRATA_PRECOMPILED) && STRATA_PRECOMPILED
  const char* build = "linked to strata::precompiled";
#else
  const char* build = "header-only";
#endif
  std::printf("strata kernels: %s (%s)\n", isa_name(), build);

  // The library runs: identity times x is x, through the GEMM of this ISA.
  Generator gen(0);
  Tensor<float> x = randn<float>({5, 7}, gen);
  if (matmul(eye<float>(5), x).to_vector() != x.to_vector()) {
    std::printf("FAILED: eye(5) · x differs from x\n");
    return 1;
  }
  std::printf("packaging: all checks passed\n");
  return 0;
}
