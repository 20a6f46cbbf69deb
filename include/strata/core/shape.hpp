#pragma once
// Shape: up to 8 dimensions held inline (no heap), plus the stride and
// broadcasting arithmetic every op shares.
#include <array>
#include <cstdint>
#include <initializer_list>
#include <ostream>
#include <string>
#include <vector>

#include "error.hpp"

namespace strata {

inline constexpr int kMaxDims = 8;

class Shape {
 public:
  Shape() = default;
  Shape(std::initializer_list<int64_t> dims) { assign(dims.begin(), dims.end()); }
  explicit Shape(const std::vector<int64_t>& dims) { assign(dims.begin(), dims.end()); }
  template <class It>
  Shape(It first, It last) { assign(first, last); }

  int ndim() const { return n_; }
  int64_t operator[](int i) const { return d_[static_cast<std::size_t>(i)]; }
  int64_t& operator[](int i) { return d_[static_cast<std::size_t>(i)]; }
  const int64_t* begin() const { return d_.data(); }
  const int64_t* end() const { return d_.data() + n_; }
  int64_t* begin() { return d_.data(); }
  int64_t* end() { return d_.data() + n_; }
  int64_t numel() const {
    int64_t n = 1;
    for (int i = 0; i < n_; ++i) n *= d_[static_cast<std::size_t>(i)];
    return n;
  }
  void push_back(int64_t v) {
    check<ShapeError>(n_ < kMaxDims, "shape: at most ", kMaxDims, " dimensions are supported");
    d_[static_cast<std::size_t>(n_++)] = v;
  }
  void insert(int pos, int64_t v) {
    push_back(0);
    for (int i = n_ - 1; i > pos; --i) d_[static_cast<std::size_t>(i)] = d_[static_cast<std::size_t>(i - 1)];
    d_[static_cast<std::size_t>(pos)] = v;
  }
  void erase(int pos) {
    for (int i = pos; i + 1 < n_; ++i) d_[static_cast<std::size_t>(i)] = d_[static_cast<std::size_t>(i + 1)];
    --n_;
  }
  std::vector<int64_t> vec() const { return {begin(), end()}; }
  friend bool operator==(const Shape& a, const Shape& b) {
    if (a.n_ != b.n_) return false;
    for (int i = 0; i < a.n_; ++i)
      if (a[i] != b[i]) return false;
    return true;
  }
  std::string str() const {
    std::string s = "[";
    for (int i = 0; i < n_; ++i) {
      if (i) s += ',';
      s += std::to_string(d_[static_cast<std::size_t>(i)]);  // appended piecewise: g++ 12 warns on "," + string
    }
    return s + "]";
  }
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

using Strides = Shape;  // same inline storage; strides may be 0 (broadcast)

inline Strides contiguous_strides(const Shape& s) {
  Strides st = s;
  int64_t acc = 1;
  for (int i = s.ndim() - 1; i >= 0; --i) {
    st[i] = acc;
    acc *= s[i];
  }
  return st;
}

// Normalizes a possibly negative axis for an op, with the op's name in the error.
inline int wrap_axis(int64_t axis, int ndim, const char* op) {
  int64_t n = ndim == 0 ? 1 : ndim;
  check<ShapeError>(axis >= -n && axis < n, op, ": axis ", axis, " is out of range for a tensor of ", ndim,
                    " dimensions");
  return static_cast<int>(axis < 0 ? axis + n : axis);
}

// NumPy broadcasting: align right, sizes equal or 1.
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
