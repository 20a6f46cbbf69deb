#pragma once
/// @file
/// The NLopt bridge: minimize a scalar loss closure over parameter tensors with
/// any NLopt algorithm. Gradient-based algorithms (LD_LBFGS, LD_MMA, LD_SLSQP)
/// get their gradient from strata's autograd; derivative-free ones (LN_BOBYQA,
/// LN_COBYLA) run the closure with gradients off.
///
/// @code
///   auto x = strata::tensor<double>({-1.2, 1.0}).requires_grad_();
///   auto r = strata::optim::nlopt_minimize([&] { return rosenbrock(x); }, {x},
///                                          {.algorithm = nlopt::LD_LBFGS});
/// @endcode
///
/// The parameters are packed into one flat vector of doubles (NLopt's x), in
/// the order given, each in row-major order. On return (and when NLopt fails)
/// the parameters hold the best point NLopt found.
///
/// An optional component: link strata::nlopt; not part of strata.hpp.
#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <exception>
#include <functional>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "../autograd/engine.hpp"
#include "../autograd/grad_mode.hpp"
#include "../core/error.hpp"
#include "../core/factories.hpp"
#include "../ops/tensor_ops.hpp"
#include "../nn/module.hpp"

namespace strata::optim {

/// Box bounds for one parameter tensor: empty = unbounded; one value = the same
/// bound for every element; numel values = one per element (row-major).
struct ParamBounds {
  std::vector<double> lower{}, upper{};

  static ParamBounds scalar(double lo, double hi) { return {{lo}, {hi}}; }
  static ParamBounds elementwise(std::vector<double> lo, std::vector<double> hi) {
    return {std::move(lo), std::move(hi)};
  }
};

struct NloptOptions {
  nlopt::algorithm algorithm = nlopt::LD_LBFGS;
  /// @name Stopping criteria
  /// A value <= 0 turns a criterion off. NLopt stops at the
  /// first one met. With all off an algorithm may run until max_eval.
  //@{
  double ftol_rel = 1e-12;
  double ftol_abs = 0;
  double xtol_rel = 0;
  int max_eval = 10000;
  double max_time = 0;  // seconds
  //@}
  /// Empty, or one entry per parameter tensor.
  std::vector<ParamBounds> bounds{};
  /// Initial step for derivative-free algorithms (0 = NLopt's heuristic).
  double initial_step = 0;
  /// NLopt's "roundoff limited" means it could not make progress, often at a
  /// good point; by default it is an error, since a silent stop can hide a bad result; set false to get
  /// it back as an ordinary result (code nlopt::ROUNDOFF_LIMITED).
  bool throw_on_roundoff = true;
};

struct NloptResult {
  double loss = 0;          // the best loss found
  int64_t evaluations = 0;  // closure calls
  nlopt::result code = nlopt::FAILURE;
  std::string reason;       // why NLopt stopped, in words
  explicit operator bool() const { return code > 0; }
};

/// The reason behind an NLopt result code, as a sentence.
inline std::string nlopt_reason(nlopt::result code) {
  switch (code) {
    case nlopt::SUCCESS: return "success (the algorithm's own convergence test passed)";
    case nlopt::STOPVAL_REACHED: return "the loss reached the stop value";
    case nlopt::FTOL_REACHED: return "the loss changed by less than ftol_rel/ftol_abs";
    case nlopt::XTOL_REACHED: return "the parameters changed by less than xtol_rel";
    case nlopt::MAXEVAL_REACHED: return "the maximum number of evaluations was reached";
    case nlopt::MAXTIME_REACHED: return "the maximum time was reached";
    case nlopt::FAILURE: return "generic failure";
    case nlopt::INVALID_ARGS: return "invalid arguments";
    case nlopt::OUT_OF_MEMORY: return "out of memory";
    case nlopt::ROUNDOFF_LIMITED: return "roundoff errors limited progress";
    case nlopt::FORCED_STOP: return "forced stop";
    default: return "unknown NLopt result " + std::to_string(static_cast<int>(code));
  }
}

/// Parses "LD_LBFGS" etc. (NLopt's own names).
inline nlopt::algorithm nlopt_algorithm_from_name(const std::string& name) {
  // Not nlopt_algorithm_from_string: it returns -1 in the enum for an unknown
  // name, a value the enum cannot hold (undefined behaviour).
  for (int i = 0; i < NLOPT_NUM_ALGORITHMS; ++i)
    if (name == nlopt_algorithm_to_string(static_cast<nlopt_algorithm>(i))) return static_cast<nlopt::algorithm>(i);
  throw ValueError("nlopt: unknown algorithm '" + name + "'");
}

namespace detail {

inline bool nlopt_uses_gradient(nlopt::algorithm a) {
  // NLopt's names encode it: the second letter is D (derivative) or N (none).
  const char* name = nlopt_algorithm_to_string(static_cast<nlopt_algorithm>(a));
  std::string s = name ? name : "";
  return s.size() > 1 && s[1] == 'D';
}

template <class T>
struct NloptProblem {
  std::function<Tensor<T>()> loss;
  std::vector<Tensor<T>> params;
  bool gradient = false;
  int64_t evaluations = 0;
  std::exception_ptr error;  // from the user's closure, rethrown after optimize
  nlopt::opt* opt = nullptr;

  void unpack(const double* x) {
    NoGradGuard ng;  // writing into leaves that require grad is fine without a graph
    std::size_t k = 0;
    for (auto& p : params) {
      std::vector<T> v(static_cast<std::size_t>(p.numel()));
      for (auto& e : v) e = static_cast<T>(x[k++]);
      Tensor<T> dst = p;
      dst.copy_(from_vector(v, p.shape()));
    }
  }

  // x holds NLopt's best point, also when it fails: leave it in the
  // parameters, without the gradient of whichever point was evaluated last.
  void finish(const double* x) {
    unpack(x);
    for (auto& p : params) p.zero_grad();
  }

  double evaluate(const double* x, double* grad) {
    ++evaluations;
    unpack(x);
    if (grad == nullptr) {
      NoGradGuard ng;
      return value(loss());
    }
    for (auto& p : params) p.zero_grad();
    Tensor<T> l = loss();
    double v = value(l);
    check<ValueError>(l.requires_grad(),
                      "nlopt_minimize: the loss does not require grad, so a gradient-based algorithm cannot get "
                      "its gradient (was it computed under NoGradGuard or from detached tensors?)");
    l.backward();
    std::size_t k = 0;
    for (auto& p : params) {
      Tensor<T> g = p.grad();
      const auto n = static_cast<std::size_t>(p.numel());
      if (!g.defined()) {  // the loss does not depend on p
        for (std::size_t i = 0; i < n; ++i) grad[k++] = 0.0;
        continue;
      }
      for (T e : g.to_vector()) grad[k++] = static_cast<double>(e);
    }
    return v;
  }

  static double value(const Tensor<T>& l) {
    check<ShapeError>(l.numel() == 1, "nlopt_minimize: the loss must have one element, got shape ", l.shape());
    return static_cast<double>(l.item());
  }

  // NLopt's C callback: an exception must not cross the C library, so keep it
  // and stop NLopt; nlopt_minimize rethrows it unchanged.
  static double callback(unsigned, const double* x, double* grad, void* self) {
    auto* p = static_cast<NloptProblem*>(self);
    // Some algorithms evaluate a few more points before they notice the stop.
    if (p->error) {
      p->opt->force_stop();
      return HUGE_VAL;
    }
    try {
      return p->evaluate(x, grad);
    } catch (...) {
      p->error = std::current_exception();
      p->opt->force_stop();
      return HUGE_VAL;
    }
  }
};

inline void nlopt_fill_bounds(const std::vector<ParamBounds>& bounds, const std::vector<int64_t>& sizes,
                              std::vector<double>& lo, std::vector<double>& hi) {
  check<ValueError>(bounds.size() == sizes.size(), "nlopt_minimize: ", bounds.size(), " bounds for ", sizes.size(),
                    " parameters (give none, or one ParamBounds per parameter)");
  std::size_t n = 0;
  for (auto s : sizes) n += static_cast<std::size_t>(s);
  lo.assign(n, -HUGE_VAL);
  hi.assign(n, HUGE_VAL);
  std::size_t k = 0;
  for (std::size_t i = 0; i < sizes.size(); ++i) {
    const auto m = static_cast<std::size_t>(sizes[i]);
    auto fill = [&](const std::vector<double>& src, std::vector<double>& dst, const char* which) {
      check<ValueError>(src.empty() || src.size() == 1 || src.size() == m, "nlopt_minimize: parameter ", i, " has ",
                        m, " elements but its ", which, " bound has ", src.size(), " values (expected 0, 1 or ", m,
                        ")");
      for (std::size_t j = 0; j < m && !src.empty(); ++j) dst[k + j] = src.size() == 1 ? src[0] : src[j];
    };
    fill(bounds[i].lower, lo, "lower");
    fill(bounds[i].upper, hi, "upper");
    k += m;
  }
}

}  // namespace detail

/// Minimizes loss() over params (float or double tensors; the loss has one
/// element). For a gradient-based algorithm every parameter must require grad.
/// An exception from the closure propagates unchanged; NLopt's own failures
/// become strata::Error (ValueError for invalid arguments) with NLopt's message.
template <class T>
NloptResult nlopt_minimize(std::type_identity_t<std::function<Tensor<T>()>> loss, const std::vector<Tensor<T>>& params,
                           const NloptOptions& options = {}) {
  static_assert(is_differentiable_v<T>, "nlopt_minimize: parameters must be float or double tensors");
  check<ValueError>(static_cast<bool>(loss), "nlopt_minimize: the loss closure is empty");
  check<ValueError>(!params.empty(), "nlopt_minimize: no parameters to optimize");
  detail::NloptProblem<T> problem;
  problem.loss = std::move(loss);
  problem.params = params;
  problem.gradient = detail::nlopt_uses_gradient(options.algorithm);
  const char* algo_name = nlopt_algorithm_to_string(static_cast<nlopt_algorithm>(options.algorithm));
  std::vector<int64_t> sizes;
  std::vector<double> x;
  for (std::size_t i = 0; i < params.size(); ++i) {
    const auto& p = params[i];
    check<ValueError>(p.defined(), "nlopt_minimize: parameter ", i, " is an undefined tensor");
    check<ValueError>(!problem.gradient || p.requires_grad(), "nlopt_minimize: parameter ", i, " (shape ", p.shape(),
                      ") does not require grad, but ", algo_name ? algo_name : "the algorithm",
                      " needs its gradient; call requires_grad_()");
    check<ValueError>(p.is_leaf(), "nlopt_minimize: parameter ", i, " is not a leaf tensor");
    sizes.push_back(p.numel());
    for (T e : p.to_vector()) x.push_back(static_cast<double>(e));
  }

  // NLopt reports errors as std::exceptions of its own (invalid_argument,
  // runtime_error, roundoff_limited, ...); this gives them strata's types.
  auto translate = [&](const auto& body) {
    try {
      return body();
    } catch (const Error&) {
      throw;  // strata's own checks (bounds sizes) keep their type
    } catch (const nlopt::forced_stop&) {
      throw;
    } catch (const nlopt::roundoff_limited& e) {
      throw Error(std::string("nlopt_minimize: ") + e.what() + " (roundoff errors limited progress)");
    } catch (const std::invalid_argument& e) {
      throw ValueError(std::string("nlopt_minimize: NLopt rejected the configuration: ") + e.what());
    } catch (const std::runtime_error& e) {
      throw Error(std::string("nlopt_minimize: NLopt failed: ") + e.what());
    }
  };

  nlopt::opt opt = translate([&] { return nlopt::opt(options.algorithm, static_cast<unsigned>(x.size())); });
  problem.opt = &opt;
  translate([&] {
    opt.set_min_objective(&detail::NloptProblem<T>::callback, &problem);
    if (!options.bounds.empty()) {
      std::vector<double> lo, hi;
      detail::nlopt_fill_bounds(options.bounds, sizes, lo, hi);
      opt.set_lower_bounds(lo);
      opt.set_upper_bounds(hi);
      // NLopt rejects a start outside the box; start at the nearest point in it.
      for (std::size_t i = 0; i < x.size(); ++i)
        if (lo[i] <= hi[i]) x[i] = std::min(std::max(x[i], lo[i]), hi[i]);
    }
    opt.set_ftol_rel(options.ftol_rel);
    opt.set_ftol_abs(options.ftol_abs);
    opt.set_xtol_rel(options.xtol_rel);
    opt.set_maxeval(options.max_eval);
    opt.set_maxtime(options.max_time);
    if (options.initial_step > 0) opt.set_initial_step(options.initial_step);
    return 0;
  });

  NloptResult result;
  double best = HUGE_VAL;
  nlopt::result code = nlopt::FAILURE;
  try {
    translate([&] {
      code = opt.optimize(x, best);
      return 0;
    });
  } catch (const nlopt::forced_stop&) {
    if (problem.error) std::rethrow_exception(problem.error);
    code = nlopt::FORCED_STOP;
  } catch (const Error&) {
    if (problem.error) std::rethrow_exception(problem.error);
    bool roundoff = opt.last_optimize_result() == nlopt::ROUNDOFF_LIMITED;
    if (!roundoff || options.throw_on_roundoff) {
      if (problem.evaluations > 0) problem.finish(x.data());
      throw;
    }
    code = nlopt::ROUNDOFF_LIMITED;
    best = opt.last_optimum_value();
  }
  problem.finish(x.data());
  result.loss = best;
  result.evaluations = problem.evaluations;
  result.code = code;
  result.reason = nlopt_reason(code);
  return result;
}

/// The trainable parameters of a module (those that require grad, in
/// named_parameters() order; bounds index this list).
template <class T>
NloptResult nlopt_minimize(std::type_identity_t<std::function<Tensor<T>()>> loss, const nn::Module<T>& module,
                           const NloptOptions& options = {}) {
  std::vector<Tensor<T>> params;
  for (const auto& p : module.parameters())
    if (p.requires_grad()) params.push_back(p);
  return nlopt_minimize<T>(std::move(loss), params, options);
}

}  // namespace strata::optim
