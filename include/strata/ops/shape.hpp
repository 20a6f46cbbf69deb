#pragma once
/// @file
/// Views: reshape, permute, transpose, slice, select, expand, squeeze,
/// unsqueeze. Each shares storage with its input and records a backward rule
/// that maps the gradient back to the input's shape. Also contiguous(), clone()
/// and to<U>(), the copies.
#include <algorithm>
#include <numeric>
#include <vector>

#include "../autograd/node.hpp"
#include "../core/tensor.hpp"
#include "../core/kernels.hpp"

namespace strata {

template <class T>
Tensor<T> sum_to(const Tensor<T>& x, const Shape& shape);  // ops/reduce.hpp

namespace detail {

// Strides that let `shape` view memory laid out as (old, old_strides), if any.
inline bool view_strides(const Shape& old, const Strides& old_strides, const Shape& shape, Strides& out) {
  out = shape;
  if (old.numel() == 0 || old.ndim() == 0) {
    out = contiguous_strides(shape);
    return true;
  }
  int view_d = shape.ndim() - 1;
  int64_t chunk_stride = old_strides[old.ndim() - 1], tensor_numel = 1, view_numel = 1;
  for (int d = old.ndim() - 1; d >= 0; --d) {
    tensor_numel *= old[d];
    // A chunk of old dims ends where the memory stops being one contiguous run.
    if (d == 0 || (old[d - 1] != 1 && old_strides[d - 1] != tensor_numel * chunk_stride)) {
      while (view_d >= 0 && (view_numel < tensor_numel || shape[view_d] == 1)) {
        out[view_d] = view_numel * chunk_stride;
        view_numel *= shape[view_d];
        --view_d;
      }
      if (view_numel != tensor_numel) return false;
      if (d > 0) {
        chunk_stride = old_strides[d - 1];
        tensor_numel = 1;
        view_numel = 1;
      }
    }
  }
  return view_d == -1;
}

inline Shape infer_shape(const std::vector<int64_t>& spec, int64_t numel, const char* op, const Shape& from) {
  Shape s;
  int infer = -1;
  int64_t known = 1;
  for (std::size_t i = 0; i < spec.size(); ++i) {
    if (spec[i] == -1) {
      check<ShapeError>(infer < 0, op, ": only one dimension can be -1");
      infer = static_cast<int>(i);
      s.push_back(1);
    } else {
      check<ShapeError>(spec[i] >= 0, op, ": invalid size ", spec[i]);
      known *= spec[i];
      s.push_back(spec[i]);
    }
  }
  if (infer >= 0) {
    check<ShapeError>(known != 0 && numel % known == 0, op, ": cannot reshape ", from, " (", numel,
                      " elements) with a -1 dimension");
    s[infer] = numel / known;
  }
  check<ShapeError>(s.numel() == numel, op, ": cannot reshape ", from, " (", numel, " elements) to ", s, " (",
                    s.numel(), " elements)");
  return s;
}

template <class T>
Tensor<T> make_view(const Tensor<T>& x, const Shape& shape, const Strides& strides, int64_t offset) {
  return Tensor<T>(x.storage(), shape, strides, offset);
}

// Copies x into a fresh contiguous tensor (no autograd).
template <class T>
Tensor<T> copy_contiguous(const Tensor<T>& x) {
  return map<T>(x, [](T v) { return v; });
}

// Gradient of a slice: zeros of the input's shape with g in the sliced window.
template <class T>
Tensor<T> slice_backward(const Tensor<T>& g, const Shape& in_shape, int dim, int64_t start, int64_t end,
                         int64_t step) {
  Tensor<T> out(in_shape);
  std::fill(out.data(), out.data() + out.numel(), T(0));
  {
    NoGradGuard ng;
    Tensor<T> window = out.detach().slice(dim, start, end, step);
    update(window, g, [](T, T v) { return v; }, "slice_backward");
  }
  return autograd::record<T>("slice_backward", out, {g}, [dim, start, end, step](const Tensor<T>& gg, autograd::Needs) {
    return autograd::Grads<T>{gg.slice(dim, start, end, step)};
  });
}

}  // namespace detail

template <class T>
Tensor<T> Tensor<T>::reshape(const std::vector<int64_t>& spec) const {
  profiler::Scope scope("reshape");
  Shape shape = detail::infer_shape(spec, numel(), "reshape", this->shape());
  Strides st;
  Tensor<T> out = detail::view_strides(this->shape(), strides(), shape, st)
                      ? detail::make_view(*this, shape, st, offset())
                      : Tensor<T>(detail::copy_contiguous(*this).storage(), shape, contiguous_strides(shape), 0);
  Shape in = this->shape();
  return autograd::record<T>("reshape", out, {*this}, [in](const Tensor<T>& g, autograd::Needs) {
    return autograd::Grads<T>{g.reshape(in.vec())};
  });
}

template <class T>
Tensor<T> Tensor<T>::view(const std::vector<int64_t>& spec) const {
  Shape shape = detail::infer_shape(spec, numel(), "view", this->shape());
  Strides st;
  check<ShapeError>(detail::view_strides(this->shape(), strides(), shape, st), "view: a tensor of shape ",
                    this->shape(), " with strides ", strides(), " cannot be viewed as ", shape,
                    " without a copy; use reshape()");
  return reshape(spec);
}

template <class T>
Tensor<T> Tensor<T>::permute(const std::vector<int64_t>& dims) const {
  check<ShapeError>(static_cast<int>(dims.size()) == ndim(), "permute: expected ", ndim(), " dimensions, got ",
                    dims.size());
  Shape shape, st;
  std::vector<int64_t> inverse(dims.size());
  std::vector<bool> used(dims.size(), false);
  for (std::size_t i = 0; i < dims.size(); ++i) {
    int d = wrap_axis(dims[i], ndim(), "permute");
    check<ShapeError>(!used[static_cast<std::size_t>(d)], "permute: dimension ", d, " repeats");
    used[static_cast<std::size_t>(d)] = true;
    shape.push_back(this->shape()[d]);
    st.push_back(strides()[d]);
    inverse[static_cast<std::size_t>(d)] = static_cast<int64_t>(i);
  }
  return autograd::record<T>("permute", detail::make_view(*this, shape, st, offset()), {*this},
                             [inverse](const Tensor<T>& g, autograd::Needs) {
                               return autograd::Grads<T>{g.permute(inverse)};
                             });
}

template <class T>
Tensor<T> Tensor<T>::transpose(int64_t d0, int64_t d1) const {
  std::vector<int64_t> dims(static_cast<std::size_t>(ndim()));
  std::iota(dims.begin(), dims.end(), 0);
  std::swap(dims[static_cast<std::size_t>(wrap_axis(d0, ndim(), "transpose"))],
            dims[static_cast<std::size_t>(wrap_axis(d1, ndim(), "transpose"))]);
  return permute(dims);
}

template <class T>
Tensor<T> Tensor<T>::slice(int64_t dim, int64_t start, int64_t end, int64_t step) const {
  int d = wrap_axis(dim, ndim(), "slice");
  check<ValueError>(step > 0, "slice: step must be positive, got ", step);
  int64_t n = shape()[d];
  if (start < 0) start += n;
  if (end < 0) end += n;
  start = std::clamp<int64_t>(start, 0, n);
  end = std::clamp<int64_t>(end, start, n);
  Shape shape = this->shape();
  Strides st = strides();
  shape[d] = (end - start + step - 1) / step;
  st[d] = strides()[d] * step;
  Shape in = this->shape();
  return autograd::record<T>("slice", detail::make_view(*this, shape, st, offset() + start * strides()[d]), {*this},
                             [in, d, start, end, step](const Tensor<T>& g, autograd::Needs) {
                               return autograd::Grads<T>{detail::slice_backward(g, in, d, start, end, step)};
                             });
}

template <class T>
Tensor<T> Tensor<T>::select(int64_t dim, int64_t index) const {
  int d = wrap_axis(dim, ndim(), "select");
  int64_t n = shape()[d];
  check<ShapeError>(index >= -n && index < n, "select: index ", index, " is out of range for dimension ", d,
                    " of size ", n);
  if (index < 0) index += n;
  return slice(d, index, index + 1).squeeze(d);
}

template <class T>
Tensor<T> Tensor<T>::expand(const Shape& target) const {
  check<ShapeError>(target.ndim() >= ndim(), "expand: cannot expand ", shape(), " to fewer dimensions ", target);
  Strides st;
  int lead = target.ndim() - ndim();
  for (int i = 0; i < target.ndim(); ++i) {
    int j = i - lead;
    if (j < 0) {
      st.push_back(0);
      continue;
    }
    check<ShapeError>(shape()[j] == target[i] || shape()[j] == 1, "expand: cannot expand ", shape(), " to ", target);
    st.push_back(shape()[j] == target[i] ? strides()[j] : 0);
  }
  Shape in = shape();
  return autograd::record<T>("expand", detail::make_view(*this, target, st, offset()), {*this},
                             [in](const Tensor<T>& g, autograd::Needs) { return autograd::Grads<T>{sum_to(g, in)}; });
}

template <class T>
Tensor<T> Tensor<T>::squeeze() const {
  std::vector<int64_t> s;
  for (int64_t v : shape())
    if (v != 1) s.push_back(v);
  return reshape(s);
}

template <class T>
Tensor<T> Tensor<T>::squeeze(int64_t dim) const {
  int d = wrap_axis(dim, ndim(), "squeeze");
  std::vector<int64_t> s = shape().vec();
  if (s[static_cast<std::size_t>(d)] == 1) s.erase(s.begin() + d);
  return reshape(s);
}

template <class T>
Tensor<T> Tensor<T>::unsqueeze(int64_t dim) const {
  int d = wrap_axis(dim, ndim() + 1, "unsqueeze");
  std::vector<int64_t> s = shape().vec();
  s.insert(s.begin() + d, 1);
  return reshape(s);
}

template <class T>
Tensor<T> Tensor<T>::contiguous() const {
  if (is_contiguous()) return *this;
  return clone();
}

template <class T>
Tensor<T> Tensor<T>::clone() const {
  profiler::Scope scope("clone");
  return autograd::record<T>("clone", detail::copy_contiguous(*this), {*this},
                             [](const Tensor<T>& g, autograd::Needs) { return autograd::Grads<T>{g}; });
}

template <class T>
template <class U>
Tensor<U> Tensor<T>::to() const {
  return detail::map<U>(*this, [](T v) { return convert<U>(v); });
}

template <class T>
std::vector<T> Tensor<T>::to_vector() const {
  Tensor<T> c = is_contiguous() ? *this : detail::copy_contiguous(*this);
  return std::vector<T>(c.data(), c.data() + c.numel());
}

}  // namespace strata

