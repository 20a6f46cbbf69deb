#pragma once
/// @file
/// Adam and AdamW, the updates of torch.optim.Adam / torch.optim.AdamW, per
/// element at update t of a parameter:
/// @verbatim
///   AdamW only:  p = p * (1 - lr * wd)                 (decoupled weight decay)
///   Adam only:   g = g + wd * p                        (L2 penalty in the gradient)
///   m = beta1 * m + (1 - beta1) * g
///   v = beta2 * v + (1 - beta2) * g * g
///   p = p - (lr / (1 - beta1^t)) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
/// @endverbatim
/// State slots: "exp_avg" (m), "exp_avg_sq" (v).
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <type_traits>

#include "../core/parallel.hpp"
#include "optimizer.hpp"

#if defined(__SSE2__) || defined(__AVX__) || defined(__AVX512F__)
#include <immintrin.h>
#endif
#if defined(__ARM_NEON) && defined(__aarch64__)
#include <arm_neon.h>
#endif

namespace strata::optim::detail {

// Correctly rounded sqrt on Eigen packets. Eigen's own float psqrt is an
// rsqrt estimate plus a Newton step under EIGEN_FAST_MATH (its default), 1 ulp
// off for about a third of the inputs, and std::sqrt in a loop is not
// vectorized by GCC or clang without -fno-math-errno; PyTorch's Adam uses the
// exact sqrt. Eigen's packets are these intrinsic types.
#if defined(__AVX512F__)
inline __m512 exact_psqrt(__m512 x) { return _mm512_sqrt_ps(x); }
inline __m512d exact_psqrt(__m512d x) { return _mm512_sqrt_pd(x); }
#endif
#if defined(__AVX__)
inline __m256 exact_psqrt(__m256 x) { return _mm256_sqrt_ps(x); }
inline __m256d exact_psqrt(__m256d x) { return _mm256_sqrt_pd(x); }
#endif
#if defined(__SSE2__)
inline __m128 exact_psqrt(__m128 x) { return _mm_sqrt_ps(x); }
inline __m128d exact_psqrt(__m128d x) { return _mm_sqrt_pd(x); }
#endif
#if defined(__ARM_NEON) && defined(__aarch64__)
inline float32x4_t exact_psqrt(float32x4_t x) { return vsqrtq_f32(x); }
inline float64x2_t exact_psqrt(float64x2_t x) { return vsqrtq_f64(x); }
#endif

template <class T>
struct ExactSqrt {
  // Scalar-only (PacketAccess off) where no packet overload above exists.
  static constexpr bool kPacket =
      requires(typename Eigen::internal::packet_traits<T>::type p) { exact_psqrt(p); };
  T operator()(const T& x) const { return std::sqrt(x); }
  template <class Packet>
  Packet packetOp(const Packet& x) const {
    return exact_psqrt(x);
  }
};

}  // namespace strata::optim::detail

/// @cond
// Eigen's traits for the detail functor above: internal, kept out of the reference.
template <class T>
struct Eigen::internal::functor_traits<strata::optim::detail::ExactSqrt<T>> {
  enum { Cost = 5 * NumTraits<T>::MulCost, PacketAccess = strata::optim::detail::ExactSqrt<T>::kPacket };
};
/// @endcond

namespace strata::optim {

struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;
};
/// AdamW's default weight decay is PyTorch's (0.01).
struct AdamWOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 1e-2;
};

/// The shared implementation of Adam and AdamW.
template <class T>
class AdamBase : public Optimizer<T> {
  using Base = Optimizer<T>;

 public:
  const AdamOptions& options() const { return opt_; }

 protected:
  using typename Base::ParamState;
  AdamBase(const char* kind, bool decoupled, std::vector<ParamGroup<T>> groups, AdamOptions opt)
      : Base(kind, {"exp_avg", "exp_avg_sq"}, std::move(groups), opt.lr, opt.weight_decay),
        opt_(opt),
        decoupled_(decoupled) {
    check<ValueError>(opt.beta1 >= 0.0 && opt.beta1 < 1.0 && opt.beta2 >= 0.0 && opt.beta2 < 1.0, kind,
                      ": betas must be in [0, 1), got (", opt.beta1, ", ", opt.beta2, ")");
    check<ValueError>(opt.eps >= 0.0, kind, ": eps must be non-negative, got ", opt.eps);
  }

  void update(const ParamGroup<T>& group, Tensor<T>& p, const Tensor<T>& grad, ParamState& s) override {
    for (auto& slot : s.slots)
      if (!slot.defined()) slot = zeros<T>(p.shape());
    const double t = static_cast<double>(s.step);
    const T b1 = static_cast<T>(opt_.beta1), b2 = static_cast<T>(opt_.beta2);
    const T one_b1 = static_cast<T>(1.0 - opt_.beta1), one_b2 = static_cast<T>(1.0 - opt_.beta2);
    const T step_size = static_cast<T>(group.lr / (1.0 - std::pow(opt_.beta1, t)));
    const T bc2_sqrt = static_cast<T>(std::sqrt(1.0 - std::pow(opt_.beta2, t)));
    const T eps = static_cast<T>(opt_.eps);
    const T l2 = static_cast<T>(group.weight_decay);
    const T shrink = static_cast<T>(1.0 - group.lr * group.weight_decay);
    T* w = p.data();
    const T* gp = grad.data();
    T* m = s.slots[0].data();
    T* v = s.slots[1].data();
    const int64_t n = p.numel();
    using Array = Eigen::Array<T, Eigen::Dynamic, 1>;
    // Blocks of kBlock elements keep the three passes below over m, v and w
    // in L1. Chunks (the grain rounded up) and blocks start at multiples of
    // kBlock, so which elements Eigen handles as scalars (unaligned head,
    // tail) does not depend on the thread count, nor, then, do the bits.
    constexpr int64_t kBlock = 512;
    const int64_t grain = (elementwise_grain(n) + kBlock - 1) / kBlock * kBlock;
    // One loop per weight-decay mode: with the mode decided outside, each is
    // a straight vectorized pass. g: the gradient (L2 added for Adam) and
    // w0: p that the step moves (decayed for AdamW), as expressions of G, W.
    auto run = [&](auto mode) {
      parallel_for(n, grain, [&](int64_t lo, int64_t hi) {
        for (int64_t b = lo; b < hi; b += kBlock) {
          const int64_t len = std::min(kBlock, hi - b);
          Eigen::Map<Array> W(w + b, len), M(m + b, len), V(v + b, len);
          Eigen::Map<const Array> G(gp + b, len);
          auto adam = [&](const auto& g, const auto& w0) {
            M = M * b1 + one_b1 * g;
            V = V * b2 + one_b2 * (g * g);
            W = w0 - step_size * (M / (V.unaryExpr(detail::ExactSqrt<T>()) / bc2_sqrt + eps));
          };
          if constexpr (decltype(mode)::value == 0) adam(G, W);
          else if constexpr (decltype(mode)::value == 1) adam(G, W * shrink);  // AdamW
          else adam(G + l2 * W, W);                                             // Adam's L2
        }
      });
    };
    if (group.weight_decay == 0.0) run(std::integral_constant<int, 0>{});
    else if (decoupled_) run(std::integral_constant<int, 1>{});
    else run(std::integral_constant<int, 2>{});
    s.slots[0].bump_version();
    s.slots[1].bump_version();
  }
  std::vector<std::pair<std::string, double>> hyper() const override {
    return {{"beta1", opt_.beta1}, {"beta2", opt_.beta2}, {"eps", opt_.eps}};
  }

 private:
  AdamOptions opt_;
  bool decoupled_;
};

template <class T>
class Adam : public AdamBase<T> {
 public:
  Adam(std::vector<Tensor<T>> params, AdamOptions opt = {})
      : AdamBase<T>("Adam", false, Optimizer<T>::single_group(std::move(params)), opt) {}
  Adam(std::vector<ParamGroup<T>> groups, AdamOptions opt = {})
      : AdamBase<T>("Adam", false, std::move(groups), opt) {}
  /// Adam(params, lr), the PyTorch habit: the other options at their defaults.
  Adam(std::vector<Tensor<T>> params, double lr) : Adam(std::move(params), AdamOptions{.lr = lr}) {}
  Adam(std::vector<ParamGroup<T>> groups, double lr) : Adam(std::move(groups), AdamOptions{.lr = lr}) {}
};

template <class T>
class AdamW : public AdamBase<T> {
 public:
  AdamW(std::vector<Tensor<T>> params, AdamWOptions opt = {})
      : AdamBase<T>("AdamW", true, Optimizer<T>::single_group(std::move(params)), to_adam(opt)) {}
  AdamW(std::vector<ParamGroup<T>> groups, AdamWOptions opt = {})
      : AdamBase<T>("AdamW", true, std::move(groups), to_adam(opt)) {}
  /// AdamW(params, lr), the PyTorch habit: the other options at their defaults.
  AdamW(std::vector<Tensor<T>> params, double lr) : AdamW(std::move(params), AdamWOptions{.lr = lr}) {}
  AdamW(std::vector<ParamGroup<T>> groups, double lr) : AdamW(std::move(groups), AdamWOptions{.lr = lr}) {}

 private:
  static AdamOptions to_adam(const AdamWOptions& o) { return {o.lr, o.beta1, o.beta2, o.eps, o.weight_decay}; }
};

}  // namespace strata::optim
