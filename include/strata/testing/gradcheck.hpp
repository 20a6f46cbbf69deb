#pragma once
/// @file
/// Gradient checking as public API, in the spirit of Stan Math's expect_ad:
/// compare autograd's gradients with central finite differences in double,
/// report the worst element, check second derivatives through
/// Hessian-vector products, and check that bad inputs are rejected the same
/// way with and without autograd.
///
/// @code
///   auto r = strata::gradcheck([](const auto& in) { return strata::tanh(in[0] * in[1]); }, {x, y});
///   EXPECT_TRUE(r) << r;
/// @endcode
#include <cmath>
#include <functional>
#include <ostream>
#include <sstream>
#include <string>
#include <vector>

#include "../core/factories.hpp"
#include "../ops/elementwise.hpp"
#include "../autograd/engine.hpp"

namespace strata {

struct GradcheckOptions {
  double eps = 1e-6;   // finite-difference step
  double atol = 1e-5;  // |analytic - numeric| <= atol + rtol * |numeric|
  double rtol = 1e-3;
  uint64_t seed = 1234;  // for the random projection of a non-scalar output
};

struct GradcheckResult {
  bool ok = true;
  std::string message;  // what failed, with the worst element
  int input = -1;       // worst element: which input, which element (row-major), values
  int64_t index = -1;
  double analytic = 0, numeric = 0;
  explicit operator bool() const { return ok; }
  friend std::ostream& operator<<(std::ostream& os, const GradcheckResult& r) {
    return os << (r.ok ? "gradcheck passed" : r.message);
  }
};

using GradcheckFn = std::function<Tensor<double>(const std::vector<Tensor<double>>&)>;

namespace detail {

// Storage offsets of x's elements in row-major logical order.
inline std::vector<int64_t> element_offsets(const Tensor<double>& x) {
  std::vector<int64_t> offs;
  offs.reserve(static_cast<std::size_t>(x.numel()));
  for_each_run<1>(x.shape(), {x.strides()}, 0, x.numel(), [&](auto off, auto inner, int64_t len) {
    for (int64_t i = 0; i < len; ++i) offs.push_back(off[0] + i * inner[0]);
  });
  return offs;
}

inline std::vector<Tensor<double>> make_leaves(const std::vector<Tensor<double>>& inputs) {
  std::vector<Tensor<double>> leaves;
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    const auto& x = inputs[i];
    for (int d = 0; d < x.ndim(); ++d)
      check<ValueError>(x.strides()[d] != 0 || x.shape()[d] <= 1, "gradcheck: input ", i,
                        " is an expanded view (stride 0); pass a tensor whose elements are distinct");
    leaves.push_back(x.detach().requires_grad_());
  }
  return leaves;
}

// The scalar that is differentiated: sum(out * r) for a fixed random r.
inline Tensor<double> project(const Tensor<double>& out, uint64_t seed) {
  Generator gen(seed);
  return sum(mul(out, randn<double>(out.shape(), gen)));
}

// d project(fn(x)) / dx for each input, zeros where no gradient arrives.
inline std::vector<Tensor<double>> gradients(const GradcheckFn& fn, const std::vector<Tensor<double>>& leaves,
                                             uint64_t seed, bool create_graph) {
  // A create_graph gradient held by a leaf references the leaf again (as in
  // PyTorch), so the leaves' gradients are cleared on every way out.
  struct ClearGrads {
    const std::vector<Tensor<double>>& leaves;
    ~ClearGrads() {
      for (auto l : leaves) l.zero_grad();
    }
  } clear{leaves};
  for (auto l : leaves) l.zero_grad();
  Tensor<double> loss = project(fn(leaves), seed);
  std::vector<Tensor<double>> g;
  if (loss.requires_grad()) loss.backward({.retain_graph = false, .create_graph = create_graph});
  for (auto l : leaves) g.push_back(l.grad().defined() ? l.grad() : zeros<double>(l.shape()));
  return g;
}

inline std::string index_string(const Shape& shape, int64_t flat) {
  std::vector<int64_t> idx(static_cast<std::size_t>(shape.ndim()));
  for (int d = shape.ndim() - 1; d >= 0; --d) {
    idx[static_cast<std::size_t>(d)] = flat % std::max<int64_t>(shape[d], 1);
    flat /= std::max<int64_t>(shape[d], 1);
  }
  std::string s = "[";
  for (std::size_t i = 0; i < idx.size(); ++i) {
    if (i) s += ',';
    s += std::to_string(idx[i]);
  }
  return s + "]";
}

// Compares `analytic` with `numeric` element by element and keeps the worst.
inline void compare(const char* what, int input, const Tensor<double>& analytic, const std::vector<double>& numeric,
                    const GradcheckOptions& opt, GradcheckResult& r, double& worst) {
  std::vector<double> a = analytic.to_vector();
  for (std::size_t j = 0; j < numeric.size(); ++j) {
    double err = std::fabs(a[j] - numeric[j]);
    double tol = opt.atol + opt.rtol * std::fabs(numeric[j]);
    double ratio = err / tol;
    if (!(ratio <= worst) || std::isnan(a[j])) {  // NaN always counts as worst
      worst = std::isnan(ratio) ? INFINITY : ratio;
      r.input = input;
      r.index = static_cast<int64_t>(j);
      r.analytic = a[j];
      r.numeric = numeric[j];
      if (!(ratio <= 1.0)) {
        r.ok = false;
        std::ostringstream os;
        os << what << ": input " << input << " element " << index_string(analytic.shape(), r.index)
           << ": analytic " << a[j] << ", numeric " << numeric[j] << " (|diff| " << err << " > tolerance " << tol
           << ")";
        r.message = os.str();
      }
    }
  }
}

}  // namespace detail

/// First derivatives of fn at `inputs` (every input is differentiated).
inline GradcheckResult gradcheck(const GradcheckFn& fn, const std::vector<Tensor<double>>& inputs,
                                 GradcheckOptions opt = {}) {
  GradcheckResult r;
  auto leaves = detail::make_leaves(inputs);
  auto analytic = detail::gradients(fn, leaves, opt.seed, false);
  double worst = 0;
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    double* base = leaves[i].storage() ? static_cast<double*>(leaves[i].storage()->data()) : nullptr;
    std::vector<double> numeric;
    for (int64_t off : detail::element_offsets(leaves[i])) {
      double orig = base[off];
      NoGradGuard ng;
      base[off] = orig + opt.eps;
      double fp = detail::project(fn(leaves), opt.seed).item();
      base[off] = orig - opt.eps;
      double fm = detail::project(fn(leaves), opt.seed).item();
      base[off] = orig;
      numeric.push_back((fp - fm) / (2 * opt.eps));
    }
    if (!analytic[i].defined() || !(analytic[i].shape() == leaves[i].shape())) {
      r.ok = false;
      r.message = "gradcheck: gradient of input " + std::to_string(i) + " has the wrong shape";
      return r;
    }
    detail::compare("gradcheck", static_cast<int>(i), analytic[i], numeric, opt, r, worst);
    if (!r.ok) return r;
  }
  return r;
}

/// Second derivatives: the Hessian-vector product H·v from double backward,
/// against central differences of the gradient along v.
inline GradcheckResult gradgradcheck(const GradcheckFn& fn, const std::vector<Tensor<double>>& inputs,
                                     GradcheckOptions opt = {}) {
  GradcheckResult r;
  auto leaves = detail::make_leaves(inputs);
  Generator gen(opt.seed + 1);
  std::vector<Tensor<double>> v;
  for (const auto& l : leaves) v.push_back(randn<double>(l.shape(), gen));
  // analytic: d/dx <grad(x), v>
  std::vector<Tensor<double>> hv;
  {
    auto g = detail::gradients(fn, leaves, opt.seed, true);
    Tensor<double> dot;
    for (std::size_t i = 0; i < g.size(); ++i) {
      if (!g[i].requires_grad()) continue;
      Tensor<double> term = sum(mul(g[i], v[i]));
      dot = dot.defined() ? add(dot, term) : term;
    }
    if (dot.defined()) dot.backward();
    for (auto& l : leaves) {
      hv.push_back(l.grad().defined() ? l.grad() : zeros<double>(l.shape()));
      l.zero_grad();
    }
  }
  // numeric: (grad(x + eps v) - grad(x - eps v)) / 2 eps
  auto shifted = [&](double s) {
    std::vector<Tensor<double>> xs;
    for (std::size_t i = 0; i < leaves.size(); ++i) {
      NoGradGuard ng;
      xs.push_back(add(leaves[i].detach(), mul(v[i], detail::scalar_tensor(s))).requires_grad_());
    }
    return detail::gradients(fn, xs, opt.seed, false);
  };
  auto gp = shifted(opt.eps), gm = shifted(-opt.eps);
  double worst = 0;
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    std::vector<double> p = gp[i].to_vector(), m = gm[i].to_vector(), numeric(p.size());
    for (std::size_t j = 0; j < p.size(); ++j) numeric[j] = (p[j] - m[j]) / (2 * opt.eps);
    detail::compare("gradgradcheck (Hessian-vector product)", static_cast<int>(i), hv[i], numeric, opt, r, worst);
    if (!r.ok) return r;
  }
  return r;
}

/// fn must throw strata::Error on `inputs` both without autograd and with every
/// input requiring grad; a gradient path that skips validation fails here.
inline GradcheckResult check_rejects(const GradcheckFn& fn, const std::vector<Tensor<double>>& inputs) {
  GradcheckResult r;
  auto throws = [&](bool grad) {
    try {
      std::vector<Tensor<double>> xs;
      for (const auto& x : inputs) xs.push_back(grad ? x.detach().requires_grad_() : x.detach());
      GradModeGuard mode(grad);
      Tensor<double> out = fn(xs);
      if (grad && out.requires_grad()) detail::project(out, 1).backward();
    } catch (const Error&) {
      return true;
    }
    return false;
  };
  if (!throws(false)) {
    r.ok = false;
    r.message = "check_rejects: no strata::Error without autograd";
  } else if (!throws(true)) {
    r.ok = false;
    r.message = "check_rejects: no strata::Error with autograd (forward or backward)";
  }
  return r;
}

}  // namespace strata
