#pragma once
/// @file
/// Gradient clipping, as torch.nn.utils.clip_grad_norm_ / clip_grad_value_.
/// Parameters without a gradient are skipped. The norm is accumulated in
/// double over fixed chunks combined in order, so it is the same for any
/// thread count.
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "../autograd/grad_mode.hpp"
#include "../core/factories.hpp"
#include "../core/parallel.hpp"
#include "../ops/tensor_ops.hpp"

namespace strata::optim {

namespace clip_detail {
inline constexpr int64_t kChunk = 8192;

/// Sum of |x|^p (or the max |x| when p is infinite) over one contiguous tensor,
/// appended chunk by chunk to `partial`.
template <class T>
void norm_partials(const Tensor<T>& g, double p, std::vector<double>& partial) {
  const T* x = g.data();
  int64_t n = g.numel();
  int64_t chunks = (n + kChunk - 1) / kChunk;
  std::size_t base = partial.size();
  partial.resize(base + static_cast<std::size_t>(chunks), 0.0);
  double* out = partial.data() + base;
  bool inf = std::isinf(p);
  parallel_for(chunks, 1, [&](int64_t lo, int64_t hi) {
    for (int64_t c = lo; c < hi; ++c) {
      double acc = 0.0;
      for (int64_t i = c * kChunk, e = std::min(n, (c + 1) * kChunk); i < e; ++i) {
        double a = std::abs(static_cast<double>(x[i]));
        if (inf) {
          if (a > acc || std::isnan(a)) acc = std::isnan(acc) ? acc : a;
        } else {
          acc += p == 2.0 ? a * a : p == 1.0 ? a : std::pow(a, p);
        }
      }
      out[c] = acc;
    }
  });
}
}  // namespace clip_detail

/// The norm of all gradients together (as if concatenated), before clipping;
/// when it exceeds max_norm every gradient is scaled by max_norm / (norm + 1e-6).
/// norm_type may be std::numeric_limits<double>::infinity() (max |g|).
template <class T>
double clip_grad_norm_(const std::vector<Tensor<T>>& params, double max_norm, double norm_type = 2.0,
                       bool error_if_nonfinite = false) {
  check<ValueError>(max_norm >= 0.0, "clip_grad_norm_: max_norm must be non-negative, got ", max_norm);
  check<ValueError>(norm_type > 0.0, "clip_grad_norm_: norm_type must be positive, got ", norm_type);
  NoGradGuard ng;
  std::vector<Tensor<T>> grads;
  for (const auto& p : params)
    if (p.grad().defined()) grads.push_back(p.grad());
  if (grads.empty()) return 0.0;
  std::vector<double> partial;
  for (const auto& g : grads) clip_detail::norm_partials(g.contiguous(), norm_type, partial);
  double total = 0.0;
  if (std::isinf(norm_type)) {
    for (double a : partial)
      if (a > total || std::isnan(a)) total = std::isnan(total) ? total : a;
  } else {
    for (double a : partial) total += a;
    total = norm_type == 2.0 ? std::sqrt(total) : norm_type == 1.0 ? total : std::pow(total, 1.0 / norm_type);
  }
  check<ValueError>(!error_if_nonfinite || std::isfinite(total), "clip_grad_norm_: the total norm of order ",
                    norm_type, " of the gradients is ", total, "; they cannot be clipped");
  double coef = max_norm / (total + 1e-6);
  if (coef < 1.0)
    for (auto& g : grads) {
      g.mul_(static_cast<T>(coef));
    }
  return total;
}

/// Clamps every gradient element to [-clip_value, clip_value].
template <class T>
void clip_grad_value_(const std::vector<Tensor<T>>& params, double clip_value) {
  check<ValueError>(clip_value >= 0.0, "clip_grad_value_: clip_value must be non-negative, got ", clip_value);
  NoGradGuard ng;
  const T v = static_cast<T>(clip_value);
  Tensor<T> bound = full<T>(Shape{}, v);
  for (const auto& p : params) {
    Tensor<T> g = p.grad();
    if (!g.defined()) continue;
    g.check_inplace("clip_grad_value_");
    strata::detail::update(g, bound, [](T a, T b) { return a > b ? b : a < -b ? -b : a; }, "clip_grad_value_");
    g.bump_version();
  }
}

}  // namespace strata::optim
