#pragma once
/// @file
/// Strided iteration shared by every elementwise kernel and reduction: walks a
/// shape in row-major order over N operands with their own strides and hands
/// out innermost runs (offsets, inner strides, length) so kernels keep a tight
/// inner loop.
#include <array>
#include <cstdint>

#include "shape.hpp"

namespace strata::detail {

// Strides of `in` as seen through broadcasting to `out` (0 on broadcast dims).
inline Strides broadcast_strides(const Shape& in, const Strides& in_strides, const Shape& out) {
  Strides st;
  int lead = out.ndim() - in.ndim();
  for (int i = 0; i < out.ndim(); ++i) {
    int j = i - lead;
    st.push_back(j < 0 || in[j] == 1 ? 0 : in_strides[j]);
  }
  return st;
}

// fn(off, inner, len): off[k] is operand k's element offset at the run start,
// inner[k] its stride along the last dimension.
template <std::size_t N, class Fn>
void for_each_run(const Shape& shape, const std::array<Strides, N>& st, int64_t begin, int64_t end, Fn&& fn) {
  int nd = shape.ndim();
  std::array<int64_t, N> off{}, inner{};
  if (nd == 0) {
    if (begin < end) fn(off, inner, int64_t{1});
    return;
  }
  int64_t last = shape[nd - 1];
  if (last == 0 || begin >= end) return;  // an empty range of a shape with a 0 elsewhere must not divide by it
  for (std::size_t k = 0; k < N; ++k) inner[k] = st[k][nd - 1];
  // multi-index of `begin`
  std::array<int64_t, kMaxDims> idx{};
  int64_t rem = begin;
  for (int d = nd - 1; d >= 0; --d) {
    idx[static_cast<std::size_t>(d)] = rem % shape[d];
    rem /= shape[d];
  }
  for (std::size_t k = 0; k < N; ++k)
    for (int d = 0; d < nd; ++d) off[k] += idx[static_cast<std::size_t>(d)] * st[k][d];
  int64_t pos = begin;
  while (pos < end) {
    int64_t i_last = idx[static_cast<std::size_t>(nd - 1)];
    int64_t len = std::min(last - i_last, end - pos);
    fn(off, inner, len);
    pos += len;
    if (pos >= end) break;
    // advance to the start of the next run
    for (std::size_t k = 0; k < N; ++k) off[k] += (last - i_last) * inner[k] - last * inner[k];
    idx[static_cast<std::size_t>(nd - 1)] = 0;
    for (int d = nd - 2; d >= 0; --d) {
      auto& i = idx[static_cast<std::size_t>(d)];
      ++i;
      for (std::size_t k = 0; k < N; ++k) off[k] += st[k][d];
      if (i < shape[d]) break;
      for (std::size_t k = 0; k < N; ++k) off[k] -= shape[d] * st[k][d];
      i = 0;
    }
  }
}

}  // namespace strata::detail
