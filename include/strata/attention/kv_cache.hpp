#pragma once
/// @file
/// KVCache: keys and values of past positions per layer, for incremental
/// decoding. append() copies new [B,Hkv,m,D] keys/values in along M (into a
/// buffer grown by doubling, so a decode of n tokens copies O(n) data, not
/// O(n²)); attend() runs new queries against everything cached, where
/// causal = true means bottom-right alignment: the n new queries are the last
/// n positions, so query i reads cached keys j <= i + L - n.
///
/// The cache holds values, not graphs: what is appended is detached (decoding
/// is inference). The tensors keys()/values() return are views of the buffer
/// that later appends never change (they only write past the current length).
#include <cstdint>
#include <cstring>
#include <vector>

#include "../core/factories.hpp"
#include "sdpa.hpp"

namespace strata {

template <class T>
class KVCache {
 public:
  explicit KVCache(int64_t layers) {
    check<ValueError>(layers >= 1, "KVCache: expected at least one layer, got ", layers);
    layers_.resize(static_cast<std::size_t>(layers));
  }

  int64_t num_layers() const { return static_cast<int64_t>(layers_.size()); }

  /// k, v: [B,Hkv,m,D], appended along the sequence dimension.
  void append(int64_t layer, const Tensor<T>& k, const Tensor<T>& v) {
    Layer& L = at(layer, "append");
    check<ShapeError>(k.ndim() == 4 && k.shape() == v.shape(), "KVCache::append: expected k and v of the same shape ",
                      "[B,Hkv,m,D], got k ", k.shape(), " and v ", v.shape());
    int64_t B = k.shape()[0], Hkv = k.shape()[1], m = k.shape()[2], D = k.shape()[3];
    if (L.len > 0 || L.k.defined())
      check<ShapeError>(B == L.k.shape()[0] && Hkv == L.k.shape()[1] && D == L.k.shape()[3],
                        "KVCache::append: layer ", layer, " holds [B,Hkv,*,D] = ", L.k.shape(),
                        " and cannot take keys of shape ", k.shape());
    int64_t need = L.len + m;
    if (!L.k.defined() || need > L.k.shape()[2]) {
      int64_t cap = std::max<int64_t>(need, L.k.defined() ? 2 * L.k.shape()[2] : need);
      Tensor<T> nk = zeros<T>(Shape{B, Hkv, cap, D}), nv = zeros<T>(Shape{B, Hkv, cap, D});
      if (L.len > 0) {
        copy_rows(nk, L.k, 0, L.len);
        copy_rows(nv, L.v, 0, L.len);
      }
      L.k = nk;
      L.v = nv;
    }
    Tensor<T> kc = k.detach().contiguous(), vc = v.detach().contiguous();
    copy_in(L.k, kc, L.len);
    copy_in(L.v, vc, L.len);
    L.len = need;
  }

  /// [B,Hkv,length,D]
  Tensor<T> keys(int64_t layer) const { return view(at(layer, "keys"), true); }
  Tensor<T> values(int64_t layer) const { return view(at(layer, "values"), false); }
  int64_t length(int64_t layer) const { return at(layer, "length").len; }
  void clear() {
    for (Layer& L : layers_) L = Layer{};
  }

  /// q [B,H,n,D] against the cached keys/values of `layer` -> [B,H,n,D].
  Tensor<T> attend(int64_t layer, const Tensor<T>& q, AttentionOptions<T> opt = {}) const {
    const Layer& L = at(layer, "attend");
    check<ValueError>(L.len > 0, "KVCache::attend: layer ", layer, " is empty; append keys and values first");
    return scaled_dot_product_attention(q, view(L, true), view(L, false), opt);
  }

 private:
  struct Layer {
    Tensor<T> k, v;  // [B,Hkv,capacity,D]
    int64_t len = 0;
  };

  const Layer& at(int64_t layer, const char* what) const {
    check<ValueError>(layer >= 0 && layer < num_layers(), "KVCache::", what, ": layer ", layer,
                      " is out of range for a cache of ", num_layers(), " layers");
    return layers_[static_cast<std::size_t>(layer)];
  }
  Layer& at(int64_t layer, const char* what) {
    return const_cast<Layer&>(static_cast<const KVCache*>(this)->at(layer, what));
  }
  static Tensor<T> view(const Layer& L, bool keys) {
    check<ValueError>(L.k.defined(), "KVCache: the layer is empty");
    return (keys ? L.k : L.v).slice(2, 0, L.len);
  }
  // dst[:, :, 0:n] = src[:, :, 0:n] (both contiguous buffers).
  static void copy_rows(Tensor<T>& dst, const Tensor<T>& src, int64_t from, int64_t n) {
    int64_t BH = dst.shape()[0] * dst.shape()[1], D = dst.shape()[3];
    int64_t cd = dst.shape()[2], cs = src.shape()[2];
    for (int64_t i = 0; i < BH; ++i)
      std::memcpy(dst.data() + (i * cd + from) * D, src.data() + (i * cs + from) * D,
                  static_cast<std::size_t>(n * D) * sizeof(T));
  }
  // Writes src [B,Hkv,m,D] at positions [at, at+m): past every view handed
  // out so far, so no existing view changes and no version bump is needed.
  static void copy_in(Tensor<T>& dst, const Tensor<T>& src, int64_t at) {
    int64_t BH = dst.shape()[0] * dst.shape()[1], D = dst.shape()[3], cd = dst.shape()[2], m = src.shape()[2];
    for (int64_t i = 0; i < BH; ++i)
      std::memcpy(dst.data() + (i * cd + at) * D, src.data() + i * m * D, static_cast<std::size_t>(m * D) * sizeof(T));
  }

  std::vector<Layer> layers_;
};

}  // namespace strata
