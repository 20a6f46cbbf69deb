// Must NOT compile: autograd on an integer tensor is a compile-time error.
#include <strata/strata.hpp>

int main() {
  auto t = strata::zeros<int64_t>({2});
  t.requires_grad_();
}
