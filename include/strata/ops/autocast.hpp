#pragma once
/// @file
/// bf16 mixed precision, as `torch.autocast(dtype=torch.bfloat16)` does it:
/// inside an AutocastGuard, linear, matmul and bmm on float tensors multiply
/// their operands rounded to bfloat16 and accumulate in fp32
/// (detail::gemm_bf16), in the forward pass and in the backward pass their
/// nodes record; flash attention does the same for its tile products
/// (attention/flash.hpp), its softmax staying fp32. Their outputs and every
/// other op (reductions, normalization, softmax, losses, the optimizer and
/// its state) stay fp32, and double tensors are never affected (gradchecks
/// stay exact).
///
/// The weights stay fp32: they are the optimizer's master copy. They are
/// rounded while the GEMM packs them, so no bf16 copy is ever stored and none
/// can go stale after an optimizer step. Each use rounds again, which costs
/// nothing measurable beside the packing it is part of (benchmarks/README.md,
/// "bf16 GEMM").
///
/// No loss scaling: bfloat16 keeps fp32's 8 exponent bits, so a gradient
/// small enough to vanish in bf16 would be a subnormal in fp32 as well; fp16's
/// 5 exponent bits are what loss scaling exists for.
///
/// The precision is per thread, like grad mode, and a node keeps the
/// precision of its forward: a backward pass run after the guard is gone
/// still multiplies in bf16 what was multiplied in bf16.
#include <string>
#include <string_view>

#include "../core/error.hpp"

namespace strata {

/// The precision of the matrix products (linear, matmul, bmm, attention's tiles) on float tensors.
enum class Precision {
  fp32,  ///< fp32 operands, fp32 accumulation (the default)
  bf16,  ///< operands rounded to bfloat16 (nearest, ties to even), fp32 accumulation
};

/// "fp32" or "bf16".
constexpr std::string_view precision_name(Precision p) { return p == Precision::bf16 ? "bf16" : "fp32"; }

/// The Precision named "fp32" or "bf16"; throws strata::ValueError naming the choices otherwise.
inline Precision parse_precision(std::string_view name) {
  if (name == "fp32") return Precision::fp32;
  if (name == "bf16") return Precision::bf16;
  throw ValueError("unknown precision '" + std::string(name) + "': expected fp32 or bf16");
}

namespace detail {
inline Precision& autocast_flag() {
  thread_local Precision p = Precision::fp32;
  return p;
}
}  // namespace detail

/// The calling thread's precision of matrix products.
inline Precision autocast_precision() { return detail::autocast_flag(); }

/// Scoped: matrix products on float tensors run at `p` while it lives (the
/// previous precision comes back after). With Precision::fp32 it turns bf16 off
/// inside an outer bf16 scope.
class AutocastGuard {
 public:
  explicit AutocastGuard(Precision p = Precision::bf16) : prev_(autocast_precision()) { detail::autocast_flag() = p; }
  ~AutocastGuard() { detail::autocast_flag() = prev_; }
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  Precision prev_;
};

}  // namespace strata
