// The guide's tensors-and-views example (docs/guide/tensors-and-views.md):
// factories, element types, shape and strides, the views and what they share,
// contiguous(), broadcasting and printing. ctest runs it; it exits non-zero,
// naming the check, if any of them fails.
#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::expect;
using guide::failures;
using guide::throws;

namespace {
std::string printed(const auto& t) {
  std::ostringstream os;
  os << t;
  return os.str();
}
}  // namespace

int main() {
  // ---- factories
  Tensor<float> z = zeros<float>({2, 3});
  Tensor<float> f = full<float>({2}, 7.0f);
  Tensor<float> a = arange<float>(6);                // 0 1 2 3 4 5
  Tensor<double> l = linspace<double>(0.0, 1.0, 5);  // 0 .25 .5 .75 1
  Tensor<float> id = eye<float>(3);
  Tensor<int64_t> ints = tensor<int64_t>({1, 2, 3, 4}, {2, 2});
  Tensor<float> m = from_vector<float>({1, 2, 3, 4, 5, 6}, {2, 3});
  Generator gen(42);
  Tensor<float> r = randn<float>({4, 4}, gen);
  expect(z.shape() == Shape{2, 3} && z.numel() == 6 && z.ndim() == 2, "zeros: shape");
  expect(f.to_vector() == std::vector<float>{7, 7}, "full: values");
  expect(a.to_vector() == std::vector<float>{0, 1, 2, 3, 4, 5}, "arange: values");
  expect(l(3) == 0.75, "linspace: values");
  expect(id(1, 1) == 1.0f && id(0, 1) == 0.0f, "eye: values");
  expect(ints.at({1, 0}) == 3, "tensor: row-major values");
  {
    Generator again(42);  // the same seed gives the same numbers
    expect(randn<float>({4, 4}, again).to_vector() == r.to_vector(), "randn: a seed repeats its draw");
  }

  // ---- element types: fixed at compile time; to<U>() converts (a copy)
  static_assert(Tensor<float>::dtype() == Dtype::f32);
  expect(dtype_name(ints.dtype()) == "int64", "dtype_name");
  Tensor<int32_t> as_int = m.to<int32_t>();
  Tensor<bfloat16> half = m.to<bfloat16>();  // storage and conversion only: no autograd on bf16
  expect(as_int(1, 2) == 6 && static_cast<float>(half(0, 1)) == 2.0f, "to<U>: values");

  // ---- shape and strides: a row-major tensor's strides are in elements
  Tensor<float> x = arange<float>(24).reshape({2, 3, 4});
  expect(x.strides() == Strides{12, 4, 1} && x.size(-1) == 4 && x.is_contiguous(), "strides of a fresh tensor");

  // ---- views share storage with their base; none of these copy
  Tensor<float> t = x.transpose(1, 2);  // [2, 4, 3], strides [12, 1, 4]
  expect(t.shape() == Shape{2, 4, 3} && t.strides() == Strides{12, 1, 4}, "transpose: shape and strides");
  expect(t.storage() == x.storage() && !t.is_contiguous(), "transpose: a view, not contiguous");
  Tensor<float> p = x.permute({2, 0, 1});  // [4, 2, 3]
  expect(p.shape() == Shape{4, 2, 3} && p(3, 1, 2) == x(1, 2, 3), "permute: element mapping");
  Tensor<float> s = x.slice(2, 1, 4, 2);  // x[:, :, 1:4:2]
  expect(s.shape() == Shape{2, 3, 2} && s(0, 0, 1) == 3.0f && s.storage() == x.storage(), "slice with a step");
  Tensor<float> row = x.select(0, 1);  // x[1]: drops the dimension
  expect(row.shape() == Shape{3, 4} && row(0, 0) == 12.0f, "select");
  Tensor<float> col = arange<float>(3).unsqueeze(1);  // [3, 1]
  Tensor<float> wide = col.expand({3, 5});            // stride 0 along the new columns
  expect(wide.strides() == Strides{1, 0} && wide(2, 4) == 2.0f, "expand: stride 0");
  expect(x.reshape({6, 4}).storage() == x.storage(), "reshape of a contiguous tensor is a view");

  // A write through a view is seen by the base.
  Tensor<float> v = x.select(0, 0);
  v.set({0, 0}, 100.0f);
  expect(x(0, 0, 0) == 100.0f, "a write through a view reaches the base");

  // ---- contiguous(), and the one view that cannot be made: view() refuses, reshape() copies
  Tensor<float> c = t.contiguous();
  expect(c.is_contiguous() && c.storage() != t.storage() && c.to_vector() == t.to_vector(), "contiguous() copies");
  expect(x.contiguous().storage() == x.storage(), "contiguous() of a contiguous tensor is the tensor");
  expect(throws<ShapeError>([&] { (void)t.view({2, 12}); }), "view() of a transpose refuses to copy");
  expect(t.reshape({2, 12}).storage() != x.storage(), "reshape() of a transpose copies");

  // ---- broadcasting: NumPy's rules, sizes aligned on the right
  Tensor<float> colv = from_vector<float>({1, 2, 3}, {3, 1});
  Tensor<float> rowv = from_vector<float>({10, 20, 30, 40}, {4});
  Tensor<float> sum34 = colv + rowv;  // [3, 1] + [4] -> [3, 4]
  expect(sum34.shape() == Shape{3, 4} && sum34(2, 3) == 43.0f, "broadcast [3,1] + [4]");
  expect((m * 2.0f)(1, 2) == 12.0f, "tensor-scalar operator");
  expect(throws<ShapeError>([&] { (void)(m + rowv); }), "[2,3] + [4] does not broadcast");

  // ---- printing, as PyTorch prints
  const std::string shown = printed(arange<float>(6).reshape({2, 3}));
  std::printf("%s\n", shown.c_str());
  expect(shown == "tensor([[0., 1., 2.],\n        [3., 4., 5.]])", "print: whole floats");
  expect(printed(from_vector<double>({0.5, 1.25})) == "tensor([0.5000, 1.2500], dtype=float64)",
         "print: double names its dtype");
  expect(printed(ints) == "tensor([[1, 2],\n        [3, 4]])", "print: int64");

  if (failures) return 1;
  std::printf("tensors and views: all checks passed\n");
  return 0;
}
