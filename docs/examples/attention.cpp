// The guide's attention example (docs/guide/attention.md):
// scaled_dot_product_attention's implementations, the causal mask's
// bottom-right alignment (and how to get PyTorch's top-left one), key padding,
// group masks, bias, grouped-query attention, the packed op and the KV cache.
// ctest runs it; it exits non-zero, naming the check, if any of them fails.
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <strata/strata.hpp>

#include "guide_check.hpp"

using namespace strata;

using guide::close;
using guide::error_of;
using guide::expect;
using guide::failures;

namespace {
// [N, M] with allowed(i, j) true where a query may read a key.
template <class F>
Tensor<bool> mask_of(int64_t N, int64_t M, F allowed) {
  Tensor<bool> m(Shape{N, M});
  for (int64_t i = 0; i < N; ++i)
    for (int64_t j = 0; j < M; ++j) m.set({i, j}, allowed(i, j));
  return m;
}
// AttentionOptions set field by field: its Tensor, vector and optional
// members have no default member initializers, so g++ 12's -Wextra warns on a
// designated initializer that leaves them out.
AttentionOptions<float> causal_options() {
  AttentionOptions<float> o;
  o.causal = true;
  return o;
}
AttentionOptions<float> mask_options(const Tensor<bool>& mask) {
  AttentionOptions<float> o;
  o.mask = mask;
  return o;
}
}  // namespace

int main() {
  Generator gen(3);
  const int64_t B = 2, H = 4, Hkv = 2, N = 3, M = 5, D = 8;
  Tensor<float> q = randn<float>({B, H, N, D}, gen);
  Tensor<float> k = randn<float>({B, Hkv, M, D}, gen), v = randn<float>({B, Hkv, M, D}, gen);

  // ---- the default runs flash; the reference is the same function
  AttentionStats stats;
  Tensor<float> out = scaled_dot_product_attention(q, k, v, {}, &stats);
  AttentionOptions<float> reference;
  reference.impl = AttentionImpl::reference;
  Tensor<float> ref = scaled_dot_product_attention(q, k, v, reference);
  expect(out.shape() == Shape{B, H, N, D} && stats.ran == AttentionImpl::flash, "automatic runs flash");
  expect(close(out, ref), "flash equals the reference");

  // ---- scale: the default is 1/sqrt(D); any other is the same as scaling q
  {
    AttentionOptions<float> half;
    half.scale = 0.5;
    expect(close(scaled_dot_product_attention(q, k, v, half),
                 scaled_dot_product_attention(q * static_cast<float>(0.5 * std::sqrt(D)), k, v)),
           "scale = s equals the default on q · s·sqrt(D)");
  }

  // ---- GQA: query head h reads KV head h / (H / Hkv), as repeat_interleave
  Tensor<int64_t> kv_of_head = from_vector<int64_t>({0, 0, 1, 1});
  expect(close(out, scaled_dot_product_attention(q, index_select(k, 1, kv_of_head), index_select(v, 1, kv_of_head))),
         "GQA equals repeating each KV head");

  // ---- causal is aligned bottom-right: query i reads key j iff j <= i + M - N
  Tensor<float> causal = scaled_dot_product_attention(q, k, v, causal_options());
  Tensor<bool> bottom_right = mask_of(N, M, [&](int64_t i, int64_t j) { return j <= i + M - N; });
  expect(close(causal, scaled_dot_product_attention(q, k, v, mask_options(bottom_right))),
         "causal is the bottom-right mask");
  // PyTorch's is_causal aligns top-left (j <= i); with N != M, pass that mask yourself.
  Tensor<bool> top_left = mask_of(N, M, [](int64_t i, int64_t j) { return j <= i; });
  Tensor<float> torch_causal = scaled_dot_product_attention(q, k, v, mask_options(top_left));
  expect(!close(causal, torch_causal), "with N != M the two alignments differ");
  {
    Tensor<float> q5 = randn<float>({B, H, M, D}, gen);  // N == M: the two agree
    Tensor<bool> square = mask_of(M, M, [](int64_t i, int64_t j) { return j <= i; });
    expect(close(scaled_dot_product_attention(q5, k, v, causal_options()),
                 scaled_dot_product_attention(q5, k, v, mask_options(square))),
           "with N == M the two alignments agree");
  }
  // More queries than keys: the first rows would read no key at all.
  Tensor<float> q6 = randn<float>({B, H, M + 1, D}, gen);
  expect(error_of<ValueError>([&] { (void)scaled_dot_product_attention(q6, k, v, causal_options()); })
                 .find("query 0 (batch 0) may attend to no key") != std::string::npos,
         "a query row left without keys is a ValueError");

  // ---- key padding: batch element 1 has 3 real keys
  {
    AttentionOptions<float> padding;
    padding.key_lengths = {5, 3};
    Tensor<float> padded = scaled_dot_product_attention(q, k, v, padding);
    Tensor<float> alone = scaled_dot_product_attention(q.slice(0, 1, 2), k.slice(0, 1, 2).slice(2, 0, 3),
                                                       v.slice(0, 1, 2).slice(2, 0, 3));
    expect(close(padded.slice(0, 1, 2), alone), "key_lengths equals dropping the padded keys");
  }

  // ---- group masks: query groups {0}, {1, 2}; key groups {0, 1}, {2, 3, 4}
  {
    AttentionOptions<float> grouped;
    grouped.group = GroupMask{{1, 2}, {2, 3}, tensor<bool>({true, false, true, true}, {2, 2})};
    Tensor<bool> same = mask_of(N, M, [](int64_t i, int64_t j) { return i > 0 || j < 2; });
    expect(close(scaled_dot_product_attention(q, k, v, grouped),
                 scaled_dot_product_attention(q, k, v, mask_options(same))),
           "a group mask equals its boolean mask");
  }

  // ---- bias: added after scaling, broadcast to [B,H,N,M], differentiable
  {
    Tensor<float> bias = zeros<float>({1, 1, N, M}).requires_grad_();
    AttentionOptions<float> biasing;
    biasing.bias = bias;
    Tensor<float> biased = scaled_dot_product_attention(q, k, v, biasing);
    expect(close(biased, out), "a zero bias changes nothing");
    sum(biased * biased).backward();
    expect(bias.grad().shape() == bias.shape(), "the bias gets a gradient of its own shape");
  }

  // ---- the packed op: one [B, N, (H + 2·Hkv)·D] projection in, [B, N, H·D] out
  {
    const int64_t T = 6;
    Tensor<float> qkv = randn<float>({B, T, (H + 2 * Hkv) * D}, gen);
    Tensor<float> packed = scaled_dot_product_attention_packed(qkv, H, Hkv, causal_options());
    auto heads = [&](int64_t from, int64_t count) {  // [B, T, count·D] columns -> [B, count, T, D]
      return qkv.slice(2, from * D, (from + count) * D).reshape({B, T, count, D}).transpose(1, 2);
    };
    Tensor<float> split = scaled_dot_product_attention(heads(0, H), heads(H, Hkv), heads(H + Hkv, Hkv),
                                                       causal_options());
    expect(close(packed, split.transpose(1, 2).reshape({B, T, H * D})), "packed equals split heads");
  }

  // ---- the KV cache: prefill 4 tokens, then decode 2 one at a time
  {
    const int64_t T = 6;
    Tensor<float> qs = randn<float>({B, H, T, D}, gen);
    Tensor<float> ks = randn<float>({B, Hkv, T, D}, gen), vs = randn<float>({B, Hkv, T, D}, gen);
    Tensor<float> full = scaled_dot_product_attention(qs, ks, vs, causal_options());
    KVCache<float> cache(1);  // one layer
    cache.append(0, ks.slice(2, 0, 4), vs.slice(2, 0, 4));
    bool same = close(cache.attend(0, qs.slice(2, 0, 4), causal_options()), full.slice(2, 0, 4));
    for (int64_t t = 4; t < T; ++t) {
      cache.append(0, ks.slice(2, t, t + 1), vs.slice(2, t, t + 1));
      // causal = true: the one new query is the last position, so it reads every cached key
      same = same && close(cache.attend(0, qs.slice(2, t, t + 1), causal_options()), full.slice(2, t, t + 1));
    }
    expect(same && cache.length(0) == T, "decoding with the cache equals full causal attention");
  }

  // ---- tiles a mask removes are skipped (64 x 64 tiles)
  {
    Tensor<float> q1 = randn<float>({1, 1, 128, D}, gen), k1 = randn<float>({1, 1, 128, D}, gen);
    (void)scaled_dot_product_attention(q1, k1, k1, causal_options(), &stats);
    std::printf("causal 128 x 128: %lld tiles computed, %lld skipped\n", static_cast<long long>(stats.tiles_computed),
                static_cast<long long>(stats.tiles_skipped));
    expect(stats.tiles_computed == 3 && stats.tiles_skipped == 1, "the tile above the diagonal is skipped");
  }

  // ---- double backward: the reference only; flash's backward is a raw kernel
  {
    Tensor<float> qg = q.detach().requires_grad_();
    Tensor<float> l = sum(scaled_dot_product_attention(qg, k, v, reference));
    l.backward({.create_graph = true});
    expect(qg.grad().requires_grad(), "the reference records its backward");
    qg.zero_grad();
    Tensor<float> lf = sum(scaled_dot_product_attention(qg, k, v));
    expect(error_of<Error>([&] { lf.backward({.create_graph = true}); }).find("no double-backward rule") !=
               std::string::npos,
           "create_graph through flash is an error");
    qg.zero_grad();
  }

  if (failures) return 1;
  std::printf("attention: all checks passed\n");
  return 0;
}
