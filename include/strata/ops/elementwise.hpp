#pragma once
/// @file
/// Elementwise arithmetic and math with NumPy broadcasting. Each op: a shape
/// comment, the forward kernel, and the backward rule beside it. Backward rules
/// use differentiable ops, so they can be differentiated again (double backward).
/// A backward rule names the inputs it saved xs, as, bs (s for saved), apart
/// from the op's own parameters x, a, b: a user's -Wshadow build compiles every
/// rule.
#include <cmath>
#include <type_traits>

#include "../autograd/node.hpp"
#include "../core/tensor.hpp"
#include "../core/kernels.hpp"
#include "inplace.hpp"
#include "sum.hpp"

namespace strata {

template <class T>
using Scalar = std::type_identity_t<T>;  // a scalar argument does not take part in deducing T

namespace detail {
using autograd::Grads;
using autograd::Needs;
using autograd::SavedTensor;

template <class T, class F, class B>
Tensor<T> unary(const char* name, const Tensor<T>& x, F f, B backward_of_x) {
  profiler::Scope scope(name);
  Tensor<T> out = map<T>(x, f);
  return autograd::record<T>(name, out, {x},
                             [sx = SavedTensor<T>(x), name, backward_of_x](const Tensor<T>& g, Needs) {
                               return Grads<T>{backward_of_x(g, sx.get(name))};
                             });
}

template <class T>
Tensor<T> mask_as(const Tensor<bool>& m) {
  return m.template to<T>();
}
}  // namespace detail

// ---- binary arithmetic. a, b: broadcastable -> broadcast(a, b)

template <class T>
Tensor<T> add(const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("add");
  Tensor<T> out = detail::zip<T>(a, b, [](T x, T y) { return static_cast<T>(x + y); }, "add");
  return autograd::record<T>("add", out, {a, b}, [sa = a.shape(), sb = b.shape()](const Tensor<T>& g, autograd::Needs n) {
    return autograd::Grads<T>{n[0] ? sum_to(g, sa) : Tensor<T>(), n[1] ? sum_to(g, sb) : Tensor<T>()};
  });
}

template <class T>
Tensor<T> sub(const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("sub");
  Tensor<T> out = detail::zip<T>(a, b, [](T x, T y) { return static_cast<T>(x - y); }, "sub");
  return autograd::record<T>("sub", out, {a, b}, [sa = a.shape(), sb = b.shape()](const Tensor<T>& g, autograd::Needs n) {
    return autograd::Grads<T>{n[0] ? sum_to(g, sa) : Tensor<T>(), n[1] ? sum_to(neg(g), sb) : Tensor<T>()};
  });
}

template <class T>
Tensor<T> mul(const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("mul");
  Tensor<T> out = detail::zip<T>(a, b, [](T x, T y) { return static_cast<T>(x * y); }, "mul");
  return autograd::record<T>("mul", out, {a, b},
                             [sa = autograd::SavedTensor<T>(a), sb = autograd::SavedTensor<T>(b)](
                                 const Tensor<T>& g, autograd::Needs n) {
                               const Tensor<T>& as = sa.get("mul");
                               const Tensor<T>& bs = sb.get("mul");
                               return autograd::Grads<T>{n[0] ? sum_to(mul(g, bs), as.shape()) : Tensor<T>(),
                                                         n[1] ? sum_to(mul(g, as), bs.shape()) : Tensor<T>()};
                             });
}

template <class T>
Tensor<T> div(const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("div");
  Tensor<T> out = detail::zip<T>(a, b, [](T x, T y) { return static_cast<T>(x / y); }, "div");
  return autograd::record<T>("div", out, {a, b},
                             [sa = autograd::SavedTensor<T>(a), sb = autograd::SavedTensor<T>(b)](
                                 const Tensor<T>& g, autograd::Needs n) {
                               const Tensor<T>& as = sa.get("div");
                               const Tensor<T>& bs = sb.get("div");
                               return autograd::Grads<T>{
                                   n[0] ? sum_to(div(g, bs), as.shape()) : Tensor<T>(),
                                   n[1] ? sum_to(neg(div(mul(g, as), mul(bs, bs))), bs.shape()) : Tensor<T>()};
                             });
}

/// a, b: broadcastable; ties send half the gradient to each side.
template <class T>
Tensor<T> maximum(const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("maximum");
  Tensor<T> out = detail::zip<T>(a, b, [](T x, T y) { return x > y ? x : y; }, "maximum");
  return autograd::record<T>("maximum", out, {a, b},
                             [sa = autograd::SavedTensor<T>(a), sb = autograd::SavedTensor<T>(b)](
                                 const Tensor<T>& g, autograd::Needs n) {
                               const Tensor<T>& as = sa.get("maximum");
                               const Tensor<T>& bs = sb.get("maximum");
                               Tensor<T> wa = detail::zip<T>(as, bs, [](T x, T y) { return T(x > y ? 1 : x == y ? 0.5 : 0); }, "maximum");
                               return autograd::Grads<T>{n[0] ? sum_to(mul(g, wa), as.shape()) : Tensor<T>(),
                                                         n[1] ? sum_to(mul(g, sub(detail::scalar_tensor(T(1)), wa)), bs.shape()) : Tensor<T>()};
                             });
}

template <class T>
Tensor<T> minimum(const Tensor<T>& a, const Tensor<T>& b) {
  return neg(maximum(neg(a), neg(b)));
}

/// x: any, y: broadcastable -> broadcast(x, y)
template <class T>
Tensor<T> pow(const Tensor<T>& x, const Tensor<T>& y) {
  profiler::Scope scope("pow");
  Tensor<T> out = detail::zip<T>(x, y, [](T a, T b) { return static_cast<T>(std::pow(a, b)); }, "pow");
  return autograd::record<T>("pow", out, {x, y},
                             [sx = autograd::SavedTensor<T>(x), sy = autograd::SavedTensor<T>(y)](
                                 const Tensor<T>& g, autograd::Needs n) {
                               const Tensor<T>& xs = sx.get("pow");
                               const Tensor<T>& ys = sy.get("pow");
                               Tensor<T> one = detail::scalar_tensor(T(1));
                               return autograd::Grads<T>{
                                   n[0] ? sum_to(mul(g, mul(ys, pow(xs, sub(ys, one)))), xs.shape()) : Tensor<T>(),
                                   n[1] ? sum_to(mul(g, mul(pow(xs, ys), log(xs))), ys.shape()) : Tensor<T>()};
                             });
}

// ---- unary. x: any -> same shape

template <class T>
Tensor<T> neg(const Tensor<T>& x) {
  profiler::Scope scope("neg");
  return autograd::record<T>("neg", detail::map<T>(x, [](T v) { return static_cast<T>(-v); }), {x},
                             [](const Tensor<T>& g, autograd::Needs) { return autograd::Grads<T>{neg(g)}; });
}

template <class T>
Tensor<T> exp(const Tensor<T>& x) {
  return detail::unary("exp", x, [](T v) { return std::exp(v); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) { return mul(g, exp(xs)); });
}

template <class T>
Tensor<T> log(const Tensor<T>& x) {
  return detail::unary("log", x, [](T v) { return std::log(v); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) { return div(g, xs); });
}

template <class T>
Tensor<T> log1p(const Tensor<T>& x) {
  return detail::unary("log1p", x, [](T v) { return std::log1p(v); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) { return div(g, add(xs, detail::scalar_tensor(T(1)))); });
}

template <class T>
Tensor<T> sqrt(const Tensor<T>& x) {
  return detail::unary("sqrt", x, [](T v) { return std::sqrt(v); }, [](const Tensor<T>& g, const Tensor<T>& xs) {
    return mul(g, mul(rsqrt(xs), detail::scalar_tensor(T(0.5))));
  });
}

template <class T>
Tensor<T> rsqrt(const Tensor<T>& x) {
  return detail::unary("rsqrt", x, [](T v) { return T(1) / std::sqrt(v); }, [](const Tensor<T>& g, const Tensor<T>& xs) {
    return mul(g, mul(div(rsqrt(xs), xs), detail::scalar_tensor(T(-0.5))));
  });
}

/// sign(x) in {-1, 0, 1}; no gradient (it is piecewise constant).
template <class T>
Tensor<T> sign(const Tensor<T>& x) {
  return detail::map<T>(x, [](T v) { return T((v > T(0)) - (v < T(0))); });
}

template <class T>
Tensor<T> abs(const Tensor<T>& x) {
  return detail::unary("abs", x, [](T v) { return std::abs(v); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) { return mul(g, sign(xs)); });
}

template <class T>
Tensor<T> tanh(const Tensor<T>& x) {
  return detail::unary("tanh", x, [](T v) { return std::tanh(v); }, [](const Tensor<T>& g, const Tensor<T>& xs) {
    Tensor<T> t = tanh(xs);
    return mul(g, sub(detail::scalar_tensor(T(1)), mul(t, t)));
  });
}

template <class T>
Tensor<T> sigmoid(const Tensor<T>& x) {
  return detail::unary("sigmoid", x, [](T v) { return T(1) / (T(1) + std::exp(-v)); },
                       [](const Tensor<T>& g, const Tensor<T>& xs) {
                         Tensor<T> s = sigmoid(xs);
                         return mul(g, mul(s, sub(detail::scalar_tensor(T(1)), s)));
                       });
}

template <class T>
Tensor<T> erf(const Tensor<T>& x) {
  return detail::unary("erf", x, [](T v) { return std::erf(v); }, [](const Tensor<T>& g, const Tensor<T>& xs) {
    return mul(g, mul(exp(neg(mul(xs, xs))), detail::scalar_tensor(T(1.1283791670955126))));  // 2/sqrt(pi)
  });
}

/// x: any, p: scalar exponent
template <class T>
Tensor<T> pow(const Tensor<T>& x, Scalar<T> p) {
  return detail::unary("pow", x, [p](T v) { return static_cast<T>(std::pow(v, p)); },
                       [p](const Tensor<T>& g, const Tensor<T>& xs) {
                         return mul(g, mul(pow(xs, p - T(1)), detail::scalar_tensor(p)));
                       });
}

/// Gradient passes where lo <= x <= hi.
template <class T>
Tensor<T> clamp(const Tensor<T>& x, Scalar<T> lo, Scalar<T> hi) {
  check<ValueError>(!(lo > hi), "clamp: lower bound ", lo, " is above upper bound ", hi);
  return detail::unary("clamp", x, [lo, hi](T v) { return v < lo ? lo : v > hi ? hi : v; },
                       [lo, hi](const Tensor<T>& g, const Tensor<T>& xs) {
                         return mul(g, detail::map<T>(xs, [lo, hi](T v) { return T(v >= lo && v <= hi); }));
                       });
}

// ---- comparisons -> bool (no gradient)
#define STRATA_COMPARE(name, expr)                                                           \
  template <class T>                                                                         \
  Tensor<bool> name(const Tensor<T>& a, const Tensor<T>& b) {                                \
    return detail::zip<bool>(a, b, [](T x, T y) { return static_cast<bool>(expr); }, #name); \
  }                                                                                          \
  template <class T>                                                                         \
  Tensor<bool> name(const Tensor<T>& a, Scalar<T> s) {                                       \
    return detail::map<bool>(a, [s](T x) { T y = s; return static_cast<bool>(expr); });      \
  }
STRATA_COMPARE(eq, x == y)
STRATA_COMPARE(ne, x != y)
STRATA_COMPARE(lt, x < y)
STRATA_COMPARE(le, x <= y)
STRATA_COMPARE(gt, x > y)
STRATA_COMPARE(ge, x >= y)
#undef STRATA_COMPARE

inline Tensor<bool> logical_and(const Tensor<bool>& a, const Tensor<bool>& b) {
  return detail::zip<bool>(a, b, [](bool x, bool y) { return x && y; }, "logical_and");
}
inline Tensor<bool> logical_or(const Tensor<bool>& a, const Tensor<bool>& b) {
  return detail::zip<bool>(a, b, [](bool x, bool y) { return x || y; }, "logical_or");
}
inline Tensor<bool> logical_not(const Tensor<bool>& a) {
  return detail::map<bool>(a, [](bool x) { return !x; });
}

/// cond, a, b: broadcastable -> broadcast(cond, a, b); a where cond else b.
template <class T>
Tensor<T> where(const Tensor<bool>& cond, const Tensor<T>& a, const Tensor<T>& b) {
  profiler::Scope scope("where");
  Tensor<T> out = detail::zip3<T>(cond, a, b, [](bool c, T x, T y) { return c ? x : y; }, "where");
  return autograd::record<T>("where", out, {a, b},
                             [cond, sa = a.shape(), sb = b.shape()](const Tensor<T>& g, autograd::Needs n) {
                               Tensor<T> zero = detail::scalar_tensor(T(0));
                               return autograd::Grads<T>{n[0] ? sum_to(where(cond, g, zero), sa) : Tensor<T>(),
                                                         n[1] ? sum_to(where(cond, zero, g), sb) : Tensor<T>()};
                             });
}

/// x: any, mask: broadcastable to x -> x.shape; value where mask.
template <class T>
Tensor<T> masked_fill(const Tensor<T>& x, const Tensor<bool>& mask, Scalar<T> value) {
  check<ShapeError>(broadcast_shapes(x.shape(), mask.shape(), "masked_fill") == x.shape(),
                    "masked_fill: mask of shape ", mask.shape(), " does not broadcast to ", x.shape());
  return where(mask, detail::scalar_tensor(static_cast<T>(value)), x);
}

// ---- operators (tensor-tensor and tensor-scalar)
#define STRATA_OPERATOR(op, fn)                                                                       \
  template <class T>                                                                                  \
  Tensor<T> operator op(const Tensor<T>& a, const Tensor<T>& b) {                                     \
    return fn(a, b);                                                                                  \
  }                                                                                                   \
  template <class T>                                                                                  \
  Tensor<T> operator op(const Tensor<T>& a, Scalar<T> s) {                                            \
    return fn(a, detail::scalar_tensor<T>(s));                                                        \
  }                                                                                                   \
  template <class T>                                                                                  \
  Tensor<T> operator op(Scalar<T> s, const Tensor<T>& b) {                                            \
    return fn(detail::scalar_tensor<T>(s), b);                                                        \
  }
STRATA_OPERATOR(+, add)
STRATA_OPERATOR(-, sub)
STRATA_OPERATOR(*, mul)
STRATA_OPERATOR(/, div)
#undef STRATA_OPERATOR

template <class T>
Tensor<T> operator-(const Tensor<T>& a) {
  return neg(a);
}

}  // namespace strata
