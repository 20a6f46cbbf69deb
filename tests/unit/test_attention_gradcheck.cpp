// Finite-difference gradient checks of scaled_dot_product_attention in
// double, for the reference and the flash implementation: q, k, v and the
// (broadcast) bias, with masks, GQA and non-contiguous inputs; second
// derivatives through the reference; flash refuses create_graph.
#include <gtest/gtest.h>

#include <strata/strata.hpp>

using namespace strata;

namespace {

GradcheckFn attention_fn(AttentionImpl impl, AttentionOptions<double> o) {
  return [impl, o](const std::vector<Tensor<double>>& in) {
    AttentionOptions<double> opt = o;
    opt.impl = impl;
    if (in.size() > 3) opt.bias = in[3];
    AttentionStats st;
    Tensor<double> out = scaled_dot_product_attention(in[0], in[1], in[2], opt, &st);
    check(st.ran == impl, "attention_fn: the requested implementation did not run");
    return out;
  };
}

const AttentionImpl kImpls[] = {AttentionImpl::reference, AttentionImpl::flash};

}  // namespace

TEST(AttentionGradcheck, CausalGqaBroadcastBiasNonContiguous) {
  Generator gen(31);
  // q [1,4,5,3] as a transposed view of [1,5,4,3]; 2 KV heads (GQA).
  Tensor<double> q = randn<double>(Shape{1, 5, 4, 3}, gen).transpose(1, 2);
  Tensor<double> k = randn<double>(Shape{1, 2, 7, 3}, gen);
  Tensor<double> v = randn<double>(Shape{1, 7, 2, 3}, gen).transpose(1, 2);
  Tensor<double> bias = randn<double>(Shape{1, 4, 1, 7}, gen);  // broadcast over N
  ASSERT_FALSE(q.is_contiguous());
  ASSERT_FALSE(v.is_contiguous());
  AttentionOptions<double> o;
  o.causal = true;
  for (AttentionImpl impl : kImpls) {
    auto r = gradcheck(attention_fn(impl, o), {q, k, v, bias});
    EXPECT_TRUE(r) << attention_impl_name(impl) << ": " << r;
  }
}

TEST(AttentionGradcheck, PaddingGroupAndBoolMask) {
  Generator gen(32);
  Tensor<double> q = randn<double>(Shape{2, 2, 6, 4}, gen), k = randn<double>(Shape{2, 1, 5, 4}, gen),
                 v = randn<double>(Shape{2, 1, 5, 4}, gen), bias = randn<double>(Shape{6, 5}, gen);
  AttentionOptions<double> o;
  o.key_lengths = {5, 3};
  o.group = GroupMask{{2, 4}, {2, 3}, full<bool>(Shape{2, 2}, true)};
  o.group->allowed.set({0, 1}, false);
  o.mask = full<bool>(Shape{2, 1, 6, 5}, true);
  o.mask.set({0, 0, 3, 1}, false);
  o.mask.set({1, 0, 5, 2}, false);
  for (AttentionImpl impl : kImpls) {
    auto r = gradcheck(attention_fn(impl, o), {q, k, v, bias});
    EXPECT_TRUE(r) << attention_impl_name(impl) << ": " << r;
  }
}

TEST(AttentionGradcheck, FlashAcrossSeveralTiles) {
  // N, M past one 64-wide tile: the online softmax rescales across key
  // tiles and the backward sums dK/dV over query-tile chunks.
  Generator gen(33);
  Tensor<double> q = randn<double>(Shape{1, 1, 70, 2}, gen), k = randn<double>(Shape{1, 1, 75, 2}, gen),
                 v = randn<double>(Shape{1, 1, 75, 2}, gen);
  AttentionOptions<double> o;
  o.causal = true;
  auto r = gradcheck(attention_fn(AttentionImpl::flash, o), {q, k, v});
  EXPECT_TRUE(r) << r;
}

TEST(AttentionGradcheck, ReferenceSecondDerivatives) {
  Generator gen(34);
  Tensor<double> q = randn<double>(Shape{1, 2, 3, 2}, gen), k = randn<double>(Shape{1, 1, 4, 2}, gen),
                 v = randn<double>(Shape{1, 1, 4, 2}, gen), bias = randn<double>(Shape{3, 4}, gen);
  AttentionOptions<double> o;
  o.causal = true;
  auto r = gradgradcheck(attention_fn(AttentionImpl::reference, o), {q, k, v, bias});
  EXPECT_TRUE(r) << r;
}

TEST(AttentionGradcheck, FlashRejectsDoubleBackward) {
  Generator gen(35);
  Tensor<double> q = randn<double>(Shape{1, 1, 3, 2}, gen).requires_grad_();
  AttentionOptions<double> o;
  o.impl = AttentionImpl::flash;
  Tensor<double> out = scaled_dot_product_attention(q, q, q, o);
  EXPECT_THROW(sum(out).backward({false, true}), Error);
}

TEST(AttentionGradcheck, AllMaskedRowIsRejectedWithAndWithoutAutograd) {
  Generator gen(36);
  Tensor<double> q = randn<double>(Shape{1, 1, 4, 2}, gen), k = randn<double>(Shape{1, 1, 2, 2}, gen);
  AttentionOptions<double> o;
  o.causal = true;  // N = 4 > M = 2: queries 0, 1 read nothing
  for (AttentionImpl impl : kImpls) {
    auto r = check_rejects(attention_fn(impl, o), {q, k, k});
    EXPECT_TRUE(r) << attention_impl_name(impl) << ": " << r;
  }
}
