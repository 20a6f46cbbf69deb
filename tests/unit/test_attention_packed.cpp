// scaled_dot_product_attention_packed: the qkv-packed flash op against the
// reference attention on the split heads (output, the one qkv gradient, the
// bias gradient) over head sizes, odd lengths, GQA and every mask kind;
// finite-difference gradchecks in double; shape errors; thread-count
// independence.
#include <gtest/gtest.h>

#include <cstring>
#include <strata/strata.hpp>
#include <string>
#include <vector>

#include "attention_test_helpers.hpp"

using namespace strata;
using namespace attention_test;

namespace {

template <class T>
struct Packed {
  int64_t B, N, H, Hkv, D;
  int64_t width() const { return (H + 2 * Hkv) * D; }
};

// The unpacked computation the packed op stands for: split qkv into heads,
// attend, merge the heads. qkv [B, N, (H + 2·Hkv)·D] -> [B, N, H·D]
template <class T>
Tensor<T> split_attention(const Tensor<T>& qkv, const Packed<T>& s, AttentionOptions<T> opt) {
  auto p = split(qkv, std::vector<int64_t>{s.H * s.D, s.Hkv * s.D, s.Hkv * s.D}, -1);
  auto heads = [&](const Tensor<T>& t, int64_t h) { return t.reshape({s.B, s.N, h, s.D}).transpose(1, 2); };
  opt.impl = AttentionImpl::reference;
  Tensor<T> o = scaled_dot_product_attention(heads(p[0], s.H), heads(p[1], s.Hkv), heads(p[2], s.Hkv), opt);
  return o.transpose(1, 2).reshape({s.B, s.N, s.H * s.D});
}

struct Result {
  Tensor<float> out, dqkv, dbias;
};

// Output and gradients of sum(out ∘ g); packed: the packed flash op, else split_attention.
Result run(bool packed, const Tensor<float>& qkv, const Packed<float>& s, AttentionOptions<float> opt,
           const Tensor<float>& g) {
  Tensor<float> x = qkv.detach().requires_grad_();
  if (opt.bias.defined()) opt.bias = opt.bias.detach().requires_grad_();
  Result r;
  if (packed) {
    opt.impl = AttentionImpl::flash;
    AttentionStats st;
    r.out = scaled_dot_product_attention_packed(x, s.H, s.Hkv, opt, &st);
    EXPECT_EQ(st.ran, AttentionImpl::flash);
  } else {
    r.out = split_attention(x, s, opt);
  }
  sum(mul(r.out, g)).backward();
  r.dqkv = x.grad();
  if (opt.bias.defined()) r.dbias = opt.bias.grad();
  return r;
}

void compare(const std::string& name, const Packed<float>& s, const AttentionOptions<float>& opt, Generator& gen) {
  SCOPED_TRACE(name);
  Tensor<float> qkv = randn<float>(Shape{s.B, s.N, s.width()}, gen);
  Tensor<float> g = randn<float>(Shape{s.B, s.N, s.H * s.D}, gen);
  Result ref = run(false, qkv, s, opt, g);
  Result fl = run(true, qkv, s, opt, g);
  expect_close(fl.out, ref.out, "out");
  expect_close(fl.dqkv, ref.dqkv, "dqkv");
  if (opt.bias.defined()) expect_close(fl.dbias, ref.dbias, "dbias");
}

GroupMask two_groups(int64_t n) {
  // Latent-action-like: the first group reads only itself, the second reads both.
  GroupMask m{{n / 3, n - n / 3}, {n / 3, n - n / 3}, full<bool>(Shape{2, 2}, true)};
  m.allowed.set({0, 1}, false);
  return m;
}

}  // namespace

TEST(AttentionPacked, FlashMatchesSplitReferenceAcrossHeadSizes) {
  Generator gen(41);
  for (int64_t D : {16, 32, 64}) {
    compare("none D=" + std::to_string(D), {2, 70, 2, 2, D}, {}, gen);
    AttentionOptions<float> o;
    o.causal = true;
    compare("causal GQA D=" + std::to_string(D), {1, 131, 4, 2, D}, o, gen);
  }
}

TEST(AttentionPacked, FlashMatchesSplitReferenceForEveryMaskKind) {
  Generator gen(42);
  const Packed<float> s{2, 75, 2, 1, 24};
  AttentionOptions<float> padded;
  padded.key_lengths = {75, 40};
  padded.causal = true;
  compare("causal + key padding, MQA", s, padded, gen);
  AttentionOptions<float> grouped;
  grouped.group = two_groups(s.N);
  grouped.key_lengths = {70, 75};
  compare("group + key padding", s, grouped, gen);
  AttentionOptions<float> boolean;
  boolean.mask = lt(rand<float>(Shape{s.B, 1, s.N, s.N}, gen), 0.7f);
  for (int64_t b = 0; b < s.B; ++b)
    for (int64_t i = 0; i < s.N; ++i) boolean.mask.set({b, 0, i, i}, true);  // every row reads a key
  compare("boolean mask", s, boolean, gen);
  AttentionOptions<float> biased;
  biased.bias = randn<float>(Shape{1, s.H, s.N, s.N}, gen);
  biased.scale = 0.3;
  compare("bias with gradient, explicit scale", s, biased, gen);
}

TEST(AttentionPacked, ReferenceImplementationIsTheSplitComputation) {
  Generator gen(43);
  const Packed<float> s{1, 9, 2, 1, 4};
  Tensor<float> qkv = randn<float>(Shape{s.B, s.N, s.width()}, gen);
  AttentionOptions<float> o;
  o.causal = true;
  o.impl = AttentionImpl::reference;
  AttentionStats st;
  Tensor<float> a = scaled_dot_product_attention_packed(qkv, s.H, s.Hkv, o, &st);
  EXPECT_EQ(st.ran, AttentionImpl::reference);
  expect_close(a, split_attention(qkv, s, o), "out");
}

TEST(AttentionPacked, GradcheckInDouble) {
  Generator gen(44);
  const Packed<double> s{2, 5, 2, 1, 3};
  AttentionOptions<double> o;
  o.causal = true;
  o.key_lengths = {5, 4};
  o.group = GroupMask{{2, 3}, {2, 3}, full<bool>(Shape{2, 2}, true)};
  o.group->allowed.set({0, 1}, false);
  Tensor<double> qkv = randn<double>(Shape{s.B, s.N, (s.H + 2 * s.Hkv) * s.D}, gen);
  Tensor<double> bias = randn<double>(Shape{s.H, 1, s.N}, gen);  // broadcast over queries
  auto fn = [&](const std::vector<Tensor<double>>& in) {
    AttentionOptions<double> opt = o;
    opt.impl = AttentionImpl::flash;
    opt.bias = in[1];
    return scaled_dot_product_attention_packed(in[0], s.H, s.Hkv, opt);
  };
  auto r = gradcheck(fn, {qkv, bias});
  EXPECT_TRUE(r) << r;
}

TEST(AttentionPacked, GradcheckAcrossTilesWithStridedInput) {
  // N past one 64-row tile, and qkv a transposed view (rows not adjacent).
  Generator gen(45);
  const Packed<double> s{2, 67, 1, 1, 2};
  Tensor<double> qkv = randn<double>(Shape{s.N, s.B, 3 * s.D}, gen).transpose(0, 1);
  ASSERT_FALSE(qkv.is_contiguous());
  auto fn = [&](const std::vector<Tensor<double>>& in) {
    AttentionOptions<double> opt;
    opt.impl = AttentionImpl::flash;
    return scaled_dot_product_attention_packed(in[0], s.H, s.Hkv, opt);
  };
  auto r = gradcheck(fn, {qkv});
  EXPECT_TRUE(r) << r;
}

TEST(AttentionPacked, BadShapesAreErrors) {
  Tensor<float> x = zeros<float>(Shape{1, 4, 12});
  EXPECT_NO_THROW(scaled_dot_product_attention_packed(x, 2, 2, {}));             // 6 heads of D = 2
  EXPECT_THROW(scaled_dot_product_attention_packed(x, 3, 2, {}), ValueError);    // 3 % 2 != 0
  EXPECT_THROW(scaled_dot_product_attention_packed(x, 5, 1, {}), ShapeError);    // 7 heads do not divide 12
  EXPECT_THROW(scaled_dot_product_attention_packed(x, 2, 0, {}), ValueError);
  EXPECT_THROW(scaled_dot_product_attention_packed(zeros<float>(Shape{4, 12}), 2, 1, {}), ShapeError);
}

TEST(AttentionPacked, ThreadCountDoesNotChangeABit) {
  Generator gen(46);
  const Packed<float> s{1, 150, 4, 2, 32};  // GQA and one (b, h): the partial dK/dV sums run
  Tensor<float> qkv = randn<float>(Shape{s.B, s.N, s.width()}, gen);
  Tensor<float> g = randn<float>(Shape{s.B, s.N, s.H * s.D}, gen);
  AttentionOptions<float> o;
  o.causal = true;
  int before = get_num_threads();
  set_num_threads(1);
  Result one = run(true, qkv, s, o, g);
  set_num_threads(2);
  Result two = run(true, qkv, s, o, g);
  set_num_threads(before);
  EXPECT_TRUE(bitwise_equal(one.out, two.out));
  EXPECT_TRUE(bitwise_equal(one.dqkv, two.dqkv));
}
