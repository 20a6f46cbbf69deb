// Tensor basics: dtypes, views without copies, contiguous(), element access,
// conversion, printing, Eigen interop, errors.
#include <gtest/gtest.h>

#include <sstream>
#include <strata/strata.hpp>

using namespace strata;

TEST(Tensor, HoldsEveryElementType) {
  auto f = arange<float>(6).reshape({2, 3});
  EXPECT_EQ(f.dtype(), Dtype::f32);
  EXPECT_EQ(Tensor<double>::dtype(), Dtype::f64);
  EXPECT_EQ(Tensor<bfloat16>::dtype(), Dtype::bf16);
  EXPECT_EQ(Tensor<int64_t>::dtype(), Dtype::i64);
  EXPECT_EQ(Tensor<int32_t>::dtype(), Dtype::i32);
  EXPECT_EQ(Tensor<uint8_t>::dtype(), Dtype::u8);
  EXPECT_EQ(Tensor<bool>::dtype(), Dtype::boolean);
  auto b = f.to<bfloat16>();
  EXPECT_EQ(static_cast<float>(b(1, 2)), 5.0f);
  auto back = b.to<float>();
  EXPECT_EQ(back.to_vector(), f.to_vector());
  auto u = full<uint8_t>({2, 2}, 200);
  EXPECT_EQ(u.to<int32_t>()(1, 1), 200);
  EXPECT_TRUE(gt(f, 2.5f).to<bool>()(1, 0));
  EXPECT_FALSE(gt(f, 2.5f)(0, 2));
  // bfloat16 rounds to 8 bits of mantissa
  EXPECT_EQ(static_cast<float>(full<float>({1}, 1.00390625f).to<bfloat16>()(0)), 1.0f);
}

TEST(Tensor, StorageIsAlignedAndRefCounted) {
  auto a = zeros<float>({3, 5});
  EXPECT_EQ(reinterpret_cast<uintptr_t>(a.data()) % 64, 0u);
  auto v = a.reshape({15});
  EXPECT_EQ(v.storage(), a.storage());
  EXPECT_EQ(a.storage().use_count(), 2);
  { auto w = a.t(); EXPECT_EQ(a.storage().use_count(), 3); }
  EXPECT_EQ(a.storage().use_count(), 2);
}

TEST(Tensor, ViewsShareStorage) {
  auto a = arange<float>(24).reshape({2, 3, 4});
  auto p = a.permute({2, 0, 1});
  EXPECT_EQ(p.shape(), Shape({4, 2, 3}));
  EXPECT_EQ(p.storage(), a.storage());
  EXPECT_FALSE(p.is_contiguous());
  EXPECT_EQ(p(3, 1, 2), a(1, 2, 3));
  auto t = a.transpose(0, 2);
  EXPECT_EQ(t(3, 2, 1), a(1, 2, 3));
  auto s = a.slice(2, 1, 4, 2);  // columns 1 and 3
  EXPECT_EQ(s.shape(), Shape({2, 3, 2}));
  EXPECT_EQ(s(1, 2, 1), a(1, 2, 3));
  EXPECT_EQ(s.storage(), a.storage());
  auto n = a.narrow(1, 1, 2);
  EXPECT_EQ(n.shape(), Shape({2, 2, 4}));
  EXPECT_EQ(n(0, 0, 0), 4.0f);
  auto sel = a.select(0, -1);
  EXPECT_EQ(sel.shape(), Shape({3, 4}));
  EXPECT_EQ(sel(0, 0), 12.0f);
  auto e = arange<float>(3).reshape({3, 1}).expand({2, 3, 4});
  EXPECT_EQ(e.strides()[0], 0);
  EXPECT_EQ(e(1, 2, 3), 2.0f);
  auto u = a.unsqueeze(1);
  EXPECT_EQ(u.shape(), Shape({2, 1, 3, 4}));
  EXPECT_EQ(u.squeeze(1).shape(), a.shape());
  EXPECT_EQ(u.unsqueeze(-1).squeeze().shape(), Shape({2, 3, 4}));
  EXPECT_EQ(a.flatten().shape(), Shape({24}));
}

TEST(Tensor, ReshapeCopiesOnlyWhenItMust) {
  auto a = arange<float>(12).reshape({3, 4});
  EXPECT_EQ(a.reshape({4, -1}).storage(), a.storage());
  auto t = a.t();  // [4,3], not contiguous
  auto r = t.reshape({12});
  EXPECT_NE(r.storage(), a.storage());
  EXPECT_EQ(r(1), 4.0f);
  EXPECT_THROW(t.view({12}), ShapeError);
  // a transposed view can still be viewed when the split keeps memory order
  EXPECT_EQ(t.view({2, 2, 3}).storage(), a.storage());
  EXPECT_EQ(t.view({2, 2, 3})(1, 0, 2), a(2, 2));
  EXPECT_TRUE(a.contiguous().is_same(a));
  EXPECT_FALSE(t.contiguous().is_same(t));
  EXPECT_TRUE(t.contiguous().is_contiguous());
  EXPECT_EQ(t.contiguous().to_vector(), t.to_vector());
}

TEST(Tensor, ElementAccessAndItem) {
  auto a = arange<double>(6).reshape({2, 3});
  EXPECT_EQ(a(1, 2), 5.0);
  EXPECT_EQ(a(-1, -1), 5.0);
  EXPECT_EQ(a.at({0, 1}), 1.0);
  a.set({0, 1}, 7.0);
  EXPECT_EQ(a(0, 1), 7.0);
  EXPECT_EQ(sum(a).item(), 21.0);
  EXPECT_THROW(a.item(), ShapeError);
  EXPECT_THROW(a(2, 0), ShapeError);
  EXPECT_THROW(a(0), ShapeError);
}

TEST(Tensor, EigenMapIsZeroCopy) {
  auto a = arange<float>(6).reshape({2, 3});
  auto m = a.eigen();
  EXPECT_EQ(m.rows(), 2);
  EXPECT_EQ(m(1, 2), 5.0f);
  m(0, 0) = 42.0f;
  EXPECT_EQ(a(0, 0), 42.0f);
  EXPECT_THROW(a.t().eigen(), ShapeError);
}

TEST(Tensor, PrintsLikePyTorch) {
  std::ostringstream os;
  os << from_vector<float>({1.5f, -2.0f, 3.25f, 4.0f}, {2, 2});
  EXPECT_EQ(os.str(), "tensor([[ 1.5000, -2.0000],\n        [ 3.2500,  4.0000]])");
  os.str("");
  os << arange<int64_t>(3);
  EXPECT_EQ(os.str(), "tensor([0, 1, 2])");
  os.str("");
  os << arange<float>(3);
  EXPECT_EQ(os.str(), "tensor([0., 1., 2.])");
  os.str("");
  os << scalar<double>(0.5);
  EXPECT_EQ(os.str(), "tensor(0.5000, dtype=float64)");
  os.str("");
  auto x = ones<double>({2}).requires_grad_();
  os << x;
  EXPECT_EQ(os.str(), "tensor([1., 1.], dtype=float64, requires_grad=True)");
  os.str("");
  os << (x * 2.0);
  EXPECT_NE(os.str().find("grad_fn=<mul>"), std::string::npos);
  os.str("");
  os << gt(arange<float>(2), 0.5f);
  EXPECT_EQ(os.str(), "tensor([False,  True])");
  os.str("");
  os << arange<float>(2000);
  EXPECT_NE(os.str().find("..."), std::string::npos);
  EXPECT_LT(os.str().size(), 200u);
}

TEST(Tensor, ErrorsNameTheOpAndShapes) {
  auto a = zeros<float>({2, 3});
  auto b = zeros<float>({4, 5});
  try {
    (void)add(a, b);
    FAIL() << "expected ShapeError";
  } catch (const ShapeError& e) {
    EXPECT_STREQ(e.what(), "add: shapes [2,3] and [4,5] cannot be broadcast");
  }
  EXPECT_THROW(a.reshape({7}), ShapeError);
  EXPECT_THROW(a.permute({0, 0}), ShapeError);
  EXPECT_THROW(a.transpose(0, 5), ShapeError);
  EXPECT_THROW(a.expand({3, 3}), ShapeError);
  EXPECT_THROW(Shape({1, 2, 3, 4, 5, 6, 7, 8, 9}), ShapeError);
  static_assert(std::is_base_of_v<std::runtime_error, Error>);
  static_assert(std::is_base_of_v<Error, DtypeError> && std::is_base_of_v<Error, IoError> &&
                std::is_base_of_v<Error, ValueError>);
}

TEST(Tensor, EightDimensions) {
  auto a = ones<float>({1, 2, 1, 2, 1, 2, 1, 2});
  EXPECT_EQ(a.ndim(), 8);
  EXPECT_EQ(sum(a).item(), 16.0f);
  EXPECT_EQ(a.permute({7, 6, 5, 4, 3, 2, 1, 0}).contiguous().numel(), 16);
}

TEST(Tensor, FromBlobIsZeroCopy) {
  std::vector<double> buf{1, 2, 3, 4};
  bool released = false;
  {
    auto t = from_blob<double>(buf.data(), {2, 2}, [&](void*) { released = true; });
    EXPECT_EQ(t.data(), buf.data());
    EXPECT_EQ(t(1, 0), 3.0);
  }
  EXPECT_TRUE(released);
}

TEST(Isa, FollowsTheCompileFlags) {
  std::string isa = isa_name();
#if defined(STRATA_PORTABLE) && STRATA_PORTABLE
  EXPECT_EQ(isa, "portable");
#elif defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
  EXPECT_EQ(isa, "avx512");
#elif defined(__AVX2__) && defined(__FMA__)
  EXPECT_EQ(isa, "avx2");
#else
  EXPECT_EQ(isa, "portable");
#endif
  std::cout << "kernels compiled for: " << isa << "\n";
}
