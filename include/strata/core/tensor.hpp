#pragma once
// The Tensor<T> class: a handle to a strided view of ref-counted storage,
// plus the autograd fields. Copying a Tensor copies the handle, not the data
// (as in PyTorch). The methods that are ops are declared here and defined
// with their backward rules a layer up: views (reshape, permute, slice, ...)
// in ops/shape.hpp, in-place updates in ops/inplace.hpp, backward() in
// autograd/engine.hpp. ops/tensor_ops.hpp brings them all.
#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <initializer_list>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "dtype.hpp"
#include "error.hpp"
#include "shape.hpp"
#include "storage.hpp"

namespace strata {

template <class T>
class Tensor;
namespace autograd {
template <class T>
struct Node;
struct BackwardOptions {
  bool retain_graph = false;
  bool create_graph = false;  // build a graph of the backward pass (double backward)
};
}  // namespace autograd

template <class T>
struct TensorImpl {
  std::shared_ptr<Storage> storage;
  Shape shape;
  Strides strides;
  int64_t offset = 0;  // in elements
  // autograd (used only for float and double)
  bool requires_grad = false;
  bool retains_grad = false;  // a non-leaf whose gradient backward() keeps (retain_grad())
  std::shared_ptr<TensorImpl<T>> grad;
  std::shared_ptr<autograd::Node<T>> grad_fn;
};

template <class T>
class Tensor {
  static_assert(is_supported_v<T>, "strata::Tensor: unsupported element type");

 public:
  using value_type = T;
  using Impl = TensorImpl<T>;

  Tensor() = default;
  explicit Tensor(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  // Fresh contiguous, uninitialized tensor.
  explicit Tensor(const Shape& shape) : impl_(std::make_shared<Impl>()) {
    impl_->storage = std::make_shared<Storage>(static_cast<std::size_t>(shape.numel()) * sizeof(T));
    impl_->shape = shape;
    impl_->strides = contiguous_strides(shape);
  }
  // A view of `storage` (no copy).
  Tensor(std::shared_ptr<Storage> storage, const Shape& shape, const Strides& strides, int64_t offset)
      : impl_(std::make_shared<Impl>()) {
    impl_->storage = std::move(storage);
    impl_->shape = shape;
    impl_->strides = strides;
    impl_->offset = offset;
  }

  // ---- metadata
  bool defined() const { return impl_ != nullptr; }
  const Shape& shape() const { return impl().shape; }
  const Shape& sizes() const { return impl().shape; }
  int64_t size(int64_t dim) const { return shape()[wrap_axis(dim, ndim(), "size")]; }
  int ndim() const { return impl().shape.ndim(); }
  int dim() const { return ndim(); }
  int64_t numel() const { return impl().shape.numel(); }
  const Strides& strides() const { return impl().strides; }
  int64_t stride(int64_t dim) const { return strides()[wrap_axis(dim, ndim(), "stride")]; }
  int64_t offset() const { return impl().offset; }
  static constexpr Dtype dtype() { return dtype_of<T>(); }
  const std::shared_ptr<Storage>& storage() const { return impl().storage; }
  bool is_contiguous() const {
    int64_t expect = 1;
    for (int i = ndim() - 1; i >= 0; --i) {
      if (shape()[i] == 1) continue;
      if (strides()[i] != expect) return false;
      expect *= shape()[i];
    }
    return true;
  }
  // Pointer to the first element of the view.
  T* data() const { return static_cast<T*>(impl().storage->data()) + impl().offset; }
  Impl& impl() const {
    check(impl_ != nullptr, "tensor: use of an undefined tensor");
    return *impl_;
  }
  const std::shared_ptr<Impl>& impl_ptr() const { return impl_; }
  bool is_same(const Tensor& o) const { return impl_ == o.impl_; }

  // ---- element access
  int64_t linear_offset(std::initializer_list<int64_t> idx) const {
    check<ShapeError>(static_cast<int>(idx.size()) == ndim(), "index: expected ", ndim(), " indices, got ",
                      idx.size());
    int64_t off = 0;
    int d = 0;
    for (int64_t i : idx) {
      int64_t n = shape()[d];
      check<ShapeError>(i >= -n && i < n, "index: index ", i, " is out of range for dimension ", d, " of size ", n);
      off += (i < 0 ? i + n : i) * strides()[d];
      ++d;
    }
    return off;
  }
  T at(std::initializer_list<int64_t> idx) const { return data()[linear_offset(idx)]; }
  template <class... I>
  T operator()(I... idx) const {
    return at({static_cast<int64_t>(idx)...});
  }
  // Writes one element; counts as an in-place modification.
  void set(std::initializer_list<int64_t> idx, T v) {
    check_inplace("set");
    data()[linear_offset(idx)] = v;
    bump_version();
  }
  T item() const {
    check<ShapeError>(numel() == 1, "item: expected a tensor with one element, got shape ", shape());
    return data()[0];
  }
  std::vector<T> to_vector() const;  // in logical (row-major) order

  // ---- copies and conversion
  Tensor contiguous() const;  // returns *this when already contiguous
  Tensor clone() const;       // always copies; differentiable
  template <class U>
  Tensor<U> to() const;       // dtype conversion (copies; not differentiable)
  Tensor detach() const {     // same storage, no graph
    Tensor t(std::make_shared<Impl>());
    t.impl_->storage = impl().storage;
    t.impl_->shape = impl().shape;
    t.impl_->strides = impl().strides;
    t.impl_->offset = impl().offset;
    return t;
  }

  // ---- views (no copy; defined in ops/shape.hpp)
  Tensor reshape(std::initializer_list<int64_t> shape) const { return reshape(std::vector<int64_t>(shape)); }
  Tensor reshape(const std::vector<int64_t>& shape) const;  // one size may be -1; copies only if it must
  Tensor view(std::initializer_list<int64_t> shape) const { return view(std::vector<int64_t>(shape)); }
  Tensor view(const std::vector<int64_t>& shape) const;  // like reshape but never copies (error instead)
  Tensor flatten() const { return reshape(std::vector<int64_t>{-1}); }
  Tensor permute(const std::vector<int64_t>& dims) const;
  Tensor transpose(int64_t d0, int64_t d1) const;
  Tensor t() const { return transpose(0, 1); }
  Tensor slice(int64_t dim, int64_t start, int64_t end, int64_t step = 1) const;
  Tensor narrow(int64_t dim, int64_t start, int64_t length) const { return slice(dim, start, start + length); }
  Tensor select(int64_t dim, int64_t index) const;  // drops `dim`
  Tensor expand(const Shape& shape) const;
  Tensor expand(std::initializer_list<int64_t> shape) const { return expand(Shape(shape)); }
  Tensor squeeze() const;
  Tensor squeeze(int64_t dim) const;
  Tensor unsqueeze(int64_t dim) const;

  // ---- in-place (not recorded by autograd; raise when they would corrupt it)
  Tensor& zero_();
  Tensor& fill_(T v);
  Tensor& copy_(const Tensor& src);  // broadcasts src
  Tensor& add_(const Tensor& o);
  Tensor& sub_(const Tensor& o);
  Tensor& mul_(const Tensor& o);
  Tensor& div_(const Tensor& o);
  Tensor& add_(T s);
  Tensor& mul_(T s);

  // ---- autograd (float and double only)
  Tensor& requires_grad_(bool on = true) {
    static_assert(is_differentiable_v<T>, "requires_grad_: autograd needs a float or double tensor");
    check(on || !impl().grad_fn, "requires_grad_: cannot turn off requires_grad on a non-leaf tensor; use detach()");
    impl().requires_grad = on;
    return *this;
  }
  bool requires_grad() const { return impl().requires_grad; }
  bool is_leaf() const { return !impl().grad_fn; }
  const std::shared_ptr<autograd::Node<T>>& grad_fn() const { return impl().grad_fn; }
  // The gradient backward() accumulated here: a leaf's, or a non-leaf's that
  // asked for it with retain_grad() (undefined until a backward pass reaches
  // it). Asking a non-leaf that did not is an error, as its gradient is not
  // kept (PyTorch warns and returns None).
  Tensor grad() const {
    check(!impl().grad_fn || impl().retains_grad,
          "grad: this tensor is not a leaf (it was computed by an op), so backward() does not keep its gradient; "
          "call retain_grad() on it before backward()");
    return Tensor(impl().grad);
  }
  // Keeps this non-leaf tensor's gradient after backward(), readable with
  // grad(); a leaf keeps its own anyway. Defined in autograd/engine.hpp.
  Tensor& retain_grad();
  bool retains_grad() const { return impl().retains_grad; }
  void set_grad(const Tensor& g) { impl().grad = g.impl_; }
  void zero_grad() { impl().grad.reset(); }  // like PyTorch's set_to_none=True
  // Backward from a scalar (seed 1) or with an explicit seed gradient of this shape.
  void backward(autograd::BackwardOptions opt = {}) const;
  void backward(const Tensor& seed, autograd::BackwardOptions opt = {}) const;

  // ---- Eigen interop: a zero-copy row-major map of a contiguous 2-D tensor
  using EigenMatrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<EigenMatrix> eigen() const {
    check<ShapeError>(ndim() == 2 && is_contiguous(), "eigen: expected a contiguous 2-D tensor, got shape ",
                      shape(), is_contiguous() ? "" : " (not contiguous)");
    return Eigen::Map<EigenMatrix>(data(), shape()[0], shape()[1]);
  }

  void bump_version() const { impl().storage->bump_version(); }
  uint64_t version() const { return impl().storage->version(); }
  void check_inplace(const char* op) const;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace strata

