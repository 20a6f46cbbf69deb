#pragma once
/// @file
/// operator<< in PyTorch's style: "tensor([[1.0000, 2.0000], ...])" with
/// aligned columns, "..." summaries above 1000 elements, and the dtype,
/// requires_grad and grad_fn noted after the values.
#include <cmath>
#include <cstdio>
#include <ostream>
#include <string>
#include <vector>

#include "../core/tensor.hpp"
#include "node.hpp"

namespace strata {
namespace detail {

struct PrintFormat {
  enum Kind { integer, whole_float, fixed, scientific, boolean } kind = fixed;
  int width = 1;
};

inline std::string format_value(double v, const PrintFormat& f) {
  char buf[64];
  switch (f.kind) {
    case PrintFormat::boolean: return v != 0 ? "True" : "False";
    case PrintFormat::integer: std::snprintf(buf, sizeof buf, "%lld", static_cast<long long>(v)); break;
    case PrintFormat::whole_float:
      if (std::isfinite(v)) std::snprintf(buf, sizeof buf, "%.0f.", v);
      else std::snprintf(buf, sizeof buf, "%s", std::isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
      break;
    case PrintFormat::fixed:
      if (std::isfinite(v)) std::snprintf(buf, sizeof buf, "%.4f", v);
      else std::snprintf(buf, sizeof buf, "%s", std::isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
      break;
    case PrintFormat::scientific:
      if (std::isfinite(v)) std::snprintf(buf, sizeof buf, "%.4e", v);
      else std::snprintf(buf, sizeof buf, "%s", std::isnan(v) ? "nan" : v > 0 ? "inf" : "-inf");
      break;
  }
  return buf;
}

template <class T>
void print_rec(std::ostream& os, const Tensor<T>& t, int dim, int64_t off, const PrintFormat& f, bool summarize,
               int indent) {
  constexpr int64_t kEdge = 3;
  int64_t n = t.shape()[dim];
  auto item = [&](int64_t i) {
    if (dim == t.ndim() - 1) {
      std::string s = format_value(static_cast<double>(convert<float>(t.data()[off + i * t.strides()[dim]])) ,f);
      if constexpr (std::is_same_v<T, double> || std::is_same_v<T, int64_t>)
        s = format_value(static_cast<double>(t.data()[off + i * t.strides()[dim]]), f);
      os << std::string(static_cast<std::size_t>(std::max<int>(0, f.width - static_cast<int>(s.size()))), ' ') << s;
    } else {
      print_rec(os, t, dim + 1, off + i * t.strides()[dim], f, summarize, indent + 1);
    }
  };
  std::string sep = dim == t.ndim() - 1 ? ", " : ",\n" + std::string(static_cast<std::size_t>(t.ndim() - 1 - dim), '\n').substr(1) +
                                                   std::string(static_cast<std::size_t>(indent + 1), ' ');
  os << '[';
  bool cut = summarize && n > 2 * kEdge;
  for (int64_t i = 0; i < n; ++i) {
    if (cut && i == kEdge) {
      os << "..." << sep;
      i = n - kEdge;
    }
    item(i);
    if (i + 1 < n) os << sep;
  }
  os << ']';
}

}  // namespace detail

template <class T>
std::ostream& operator<<(std::ostream& os, const Tensor<T>& t) {
  if (!t.defined()) return os << "tensor(undefined)";
  constexpr int64_t kSummarizeAbove = 1000;
  detail::PrintFormat f;
  std::vector<T> v = t.to_vector();
  if constexpr (std::is_same_v<T, bool>) f.kind = detail::PrintFormat::boolean;
  else if constexpr (std::is_integral_v<T>) f.kind = detail::PrintFormat::integer;
  else {
    bool whole = true;
    double lo = INFINITY, hi = 0;
    for (T x : v) {
      double d = static_cast<double>(convert<float>(x));
      if constexpr (std::is_same_v<T, double>) d = x;
      if (!std::isfinite(d)) continue;
      whole &= d == std::round(d);
      double a = std::fabs(d);
      if (a > 0) lo = std::min(lo, a);
      hi = std::max(hi, a);
    }
    f.kind = whole && hi < 1e8 ? detail::PrintFormat::whole_float
             : (hi >= 1e8 || (lo < 1e-4) || (lo > 0 && hi / lo > 1000)) ? detail::PrintFormat::scientific
                                                                          : detail::PrintFormat::fixed;
  }
  for (T x : v) {
    double d = static_cast<double>(convert<float>(x));
    if constexpr (std::is_same_v<T, double> || std::is_same_v<T, int64_t>) d = static_cast<double>(x);
    f.width = std::max(f.width, static_cast<int>(detail::format_value(d, f).size()));
  }
  os << "tensor(";
  if (t.ndim() == 0) {
    os << detail::format_value(static_cast<double>(v[0]), f);
  } else if (t.numel() == 0) {
    os << "[]";
  } else {
    detail::print_rec(os, t, 0, t.offset(), f, t.numel() > kSummarizeAbove, 7);
  }
  // Like PyTorch, the default dtypes (float32, int64, bool) are not named.
  constexpr Dtype d = dtype_of<T>();
  if (d != Dtype::f32 && d != Dtype::i64 && d != Dtype::boolean) os << ", dtype=" << dtype_name(d);
  if constexpr (is_differentiable_v<T>) {
    if (t.grad_fn()) os << ", grad_fn=<" << t.grad_fn()->name() << ">";
    else if (t.requires_grad()) os << ", requires_grad=True";
  }
  return os << ')';
}

}  // namespace strata
