// The consumer's use of strata::nlopt (built where that component exists):
// L-BFGS on a small least-squares problem with a known minimum.
#include <strata/optim/nlopt.hpp>
#include <strata/strata.hpp>

#include "consumer.hpp"

int consumer::run_nlopt() {
  using namespace strata;
  Checks c("nlopt");
  // min over w of |A w - t|^2 with A = diag(1, 2), t = (3, 4): w = (3, 2).
  Tensor<double> w = zeros<double>({2}).requires_grad_();
  const Tensor<double> scale = tensor<double>({1, 2}), target = tensor<double>({3, 4});
  optim::NloptOptions opt;
  opt.algorithm = nlopt::LD_LBFGS;
  optim::NloptResult r = optim::nlopt_minimize<double>(
      [&] {
        Tensor<double> d = w * scale - target;
        return sum(d * d);
      },
      {w}, opt);
  c.expect(static_cast<bool>(r), "L-BFGS converges");
  c.near(w(0), 3.0, 1e-6, "it finds w0 = 3");
  c.near(w(1), 2.0, 1e-6, "it finds w1 = 2");
  return c.failed();
}
