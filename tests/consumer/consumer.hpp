#pragma once
// What the consumer's source files share: a list of checks that prints one
// line per check and remembers whether any failed. The lines carry no timing,
// path or address, so two builds of the consumer (header-only and with
// strata::precompiled) print the same text and the test can compare it.
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>

namespace consumer {

class Checks {
 public:
  explicit Checks(std::string area) : area_(std::move(area)) {}

  void expect(bool ok, const std::string& what) {
    std::printf("%s: %s: %s\n", area_.c_str(), what.c_str(), ok ? "ok" : "FAILED");
    if (!ok) ++failed_;
  }
  // |got - want| <= tol; prints both on a failure (stderr, so that the
  // compared output stays the same).
  void near(double got, double want, double tol, const std::string& what) {
    const bool ok = std::fabs(got - want) <= tol;
    if (!ok) std::fprintf(stderr, "%s: %s: got %.9g, want %.9g (tolerance %.3g)\n", area_.c_str(), what.c_str(), got,
                          want, tol);
    expect(ok, what);
  }
  int failed() const { return failed_; }

 private:
  std::string area_;
  int failed_ = 0;
};

// The optional components, each in its own file (built where the component's
// target exists). Each returns the number of failed checks.
int run_sparse();
int run_nlopt();
int run_mpi();

}  // namespace consumer
