#pragma once
/// @file
/// Shape: up to 8 dimensions held inline (no heap), plus the stride and
/// broadcasting arithmetic every op shares.
#include <array>
#include <cstdint>
#include <initializer_list>
#include <ostream>
#include <string>
#include <vector>

#include "error.hpp"

namespace strata {

/// The most dimensions a Shape holds.
inline constexpr int kMaxDims = 8;

/// The sizes of up to kMaxDims dimensions, held inline (no heap); Strides is the same type.
class Shape {
 public:
  /// No dimensions: the shape of a scalar.
  Shape() = default;
  /// The sizes `dims`; raises on a negative one.
  Shape(std::initializer_list<int64_t> dims) { assign(dims.begin(), dims.end()); }
  /// The sizes `dims`; raises on a negative one.
  explicit Shape(const std::vector<int64_t>& dims) { assign(dims.begin(), dims.end()); }
  /// The sizes in [first, last); raises on a negative one.
  template <class It>
  Shape(It first, It last) { assign(first, last); }

  /// The number of dimensions.
  int ndim() const { return n_; }
  /// Size i (not bounds-checked).
  int64_t operator[](int i) const { return d_[static_cast<std::size_t>(i)]; }
  /// Size i, writable (not bounds-checked).
  int64_t& operator[](int i) { return d_[static_cast<std::size_t>(i)]; }
  /// Start of the sizes.
  const int64_t* begin() const { return d_.data(); }
  /// End of the sizes.
  const int64_t* end() const { return d_.data() + n_; }
  /// Start of the sizes, writable.
  int64_t* begin() { return d_.data(); }
  /// End of the sizes, writable.
  int64_t* end() { return d_.data() + n_; }
  /// The product of the sizes (1 for no dimensions).
  int64_t numel() const {
    int64_t n = 1;
    for (int i = 0; i < n_; ++i) n *= d_[static_cast<std::size_t>(i)];
    return n;
  }
  /// Appends a dimension of size `v`; raises past kMaxDims.
  void push_back(int64_t v) {
    check<ShapeError>(n_ < kMaxDims, "shape: at most ", kMaxDims, " dimensions are supported");
    d_[static_cast<std::size_t>(n_++)] = v;
  }
  /// Inserts a dimension of size `v` before position `pos`.
  void insert(int pos, int64_t v) {
    push_back(0);
    for (int i = n_ - 1; i > pos; --i) d_[static_cast<std::size_t>(i)] = d_[static_cast<std::size_t>(i - 1)];
    d_[static_cast<std::size_t>(pos)] = v;
  }
  /// Removes dimension `pos`.
  void erase(int pos) {
    for (int i = pos; i + 1 < n_; ++i) d_[static_cast<std::size_t>(i)] = d_[static_cast<std::size_t>(i + 1)];
    --n_;
  }
  /// The sizes as a vector.
  std::vector<int64_t> vec() const { return {begin(), end()}; }
  /// Whether both have the same number of dimensions and the same sizes.
  friend bool operator==(const Shape& a, const Shape& b) {
    if (a.n_ != b.n_) return false;
    for (int i = 0; i < a.n_; ++i)
      if (a[i] != b[i]) return false;
    return true;
  }
  /// The sizes as text: "[2,3]" for a 2 x 3 shape.
  std::string str() const {
    std::string s = "[";
    for (int i = 0; i < n_; ++i) {
      if (i) s += ',';
      s += std::to_string(d_[static_cast<std::size_t>(i)]);  // appended piecewise: g++ 12 warns on "," + string
    }
    return s + "]";
  }
  /// Writes str().
  friend std::ostream& operator<<(std::ostream& os, const Shape& s) { return os << s.str(); }

 private:
  template <class It>
  void assign(It first, It last) {
    n_ = 0;
    for (; first != last; ++first) {
      check<ShapeError>(*first >= 0, "shape: negative dimension ", static_cast<int64_t>(*first));
      push_back(static_cast<int64_t>(*first));
    }
  }
  std::array<int64_t, kMaxDims> d_{};
  int n_ = 0;
};

/// Element strides, one per dimension, in a Shape's inline storage; a stride may be 0 (broadcast).
using Strides = Shape;  // same inline storage; strides may be 0 (broadcast)

/// The row-major strides of a contiguous tensor of shape `s` (1 for the last dimension).
inline Strides contiguous_strides(const Shape& s) {
  Strides st = s;
  int64_t acc = 1;
  for (int i = s.ndim() - 1; i >= 0; --i) {
    st[i] = acc;
    acc *= s[i];
  }
  return st;
}

/// Normalizes a possibly negative axis for an op, with the op's name in the error.
inline int wrap_axis(int64_t axis, int ndim, const char* op) {
  int64_t n = ndim == 0 ? 1 : ndim;
  check<ShapeError>(axis >= -n && axis < n, op, ": axis ", axis, " is out of range for a tensor of ", ndim,
                    " dimensions");
  return static_cast<int>(axis < 0 ? axis + n : axis);
}

/// NumPy broadcasting: align right, sizes equal or 1.
inline Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op) {
  int n = a.ndim() > b.ndim() ? a.ndim() : b.ndim();
  Shape out;
  for (int i = 0; i < n; ++i) {
    int ia = i - (n - a.ndim()), ib = i - (n - b.ndim());
    int64_t da = ia >= 0 ? a[ia] : 1, db = ib >= 0 ? b[ib] : 1;
    check<ShapeError>(da == db || da == 1 || db == 1, op, ": shapes ", a, " and ", b, " cannot be broadcast");
    out.push_back(da == 1 ? db : da);
  }
  return out;
}

}  // namespace strata
