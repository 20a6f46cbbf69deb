#pragma once
/// @file
/// The Tensor<T> class: a handle to a strided view of ref-counted storage,
/// plus the autograd fields. Copying a Tensor copies the handle, not the data
/// (as in PyTorch). The methods that are ops are declared here and defined
/// with their backward rules a layer up: views (reshape, permute, slice, ...)
/// in ops/shape.hpp, in-place updates in ops/inplace.hpp, backward() in
/// autograd/engine.hpp. ops/tensor_ops.hpp brings them all.
#include <Eigen/Core>
#include <cstdint>
#include <cstring>
#include <functional>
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
/// Options of a backward pass (Tensor::backward()).
struct BackwardOptions {
  /// Keep the graph's saved tensors after the pass, so a second backward can run through it.
  bool retain_graph = false;
  /// Record the backward pass as a graph too, so the gradients can be differentiated again.
  bool create_graph = false;  // build a graph of the backward pass (double backward)
};
}  // namespace autograd

/// The state a Tensor handle shares with its copies: its view of a storage and its autograd fields.
template <class T>
struct TensorImpl {
  /// The buffer viewed, shared with every other view of it.
  std::shared_ptr<Storage> storage;
  /// Sizes of the view.
  Shape shape;
  /// Element strides of the view, one per dimension (0 on a broadcast dimension).
  Strides strides;
  /// Position of the view's first element in the storage, in elements.
  int64_t offset = 0;  // in elements
  // autograd (used only for float and double)
  /// Whether autograd records the ops on this tensor.
  bool requires_grad = false;
  /// Whether backward() keeps this non-leaf's gradient.
  bool retains_grad = false;  // a non-leaf whose gradient backward() keeps (retain_grad())
  /// The accumulated gradient, null until a backward pass reaches this tensor.
  std::shared_ptr<TensorImpl<T>> grad;
  /// The node of the op that computed this tensor, null for a leaf.
  std::shared_ptr<autograd::Node<T>> grad_fn;
  /// A leaf's gradient sink, shared by every recorded op that reads the leaf,
  /// so that a backward pass delivers the leaf one summed gradient; weak, so
  /// it lives as long as a graph that uses it.
  std::weak_ptr<autograd::Node<T>> grad_accumulator;
  /// Called, in registration order, each time a backward pass has added this
  /// leaf's gradient to `grad` (Tensor::register_post_accumulate_grad_hook).
  std::vector<std::pair<int64_t, std::function<void(const Tensor<T>&)>>> post_accumulate_grad_hooks;
};

/// An n-dimensional array of T: a handle to a strided view of ref-counted storage, plus the autograd fields.
/// Copying a Tensor copies the handle, not the data (as in PyTorch). T is one of the element types of
/// dtype.hpp; autograd needs float or double.
template <class T>
class Tensor {
  static_assert(is_supported_v<T>, "strata::Tensor: unsupported element type");

 public:
  /// The element type.
  using value_type = T;
  /// The state the handle points to.
  using Impl = TensorImpl<T>;

  /// An undefined tensor (defined() is false), to assign to later.
  Tensor() = default;
  /// Wraps existing state (another handle's impl_ptr()); null gives an undefined tensor.
  explicit Tensor(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  /// Fresh contiguous, uninitialized tensor.
  explicit Tensor(const Shape& shape) : impl_(std::make_shared<Impl>()) {
    impl_->storage = std::make_shared<Storage>(static_cast<std::size_t>(shape.numel()) * sizeof(T));
    impl_->shape = shape;
    impl_->strides = contiguous_strides(shape);
  }
  /// A view of `storage` (no copy).
  Tensor(std::shared_ptr<Storage> storage, const Shape& shape, const Strides& strides, int64_t offset)
      : impl_(std::make_shared<Impl>()) {
    impl_->storage = std::move(storage);
    impl_->shape = shape;
    impl_->strides = strides;
    impl_->offset = offset;
  }

  /// @name Metadata
  //@{
  /// Whether this handle points at a tensor (a default-constructed one does not).
  bool defined() const { return impl_ != nullptr; }
  /// The sizes, one per dimension.
  const Shape& shape() const { return impl().shape; }
  /// The sizes; the same as shape() (PyTorch's name).
  const Shape& sizes() const { return impl().shape; }
  /// The size of dimension `dim` (negative counts from the end).
  int64_t size(int64_t dim) const { return shape()[wrap_axis(dim, ndim(), "size")]; }
  /// The number of dimensions (0 for a scalar).
  int ndim() const { return impl().shape.ndim(); }
  /// The number of dimensions; the same as ndim() (PyTorch's name).
  int dim() const { return ndim(); }
  /// The number of elements: the product of the sizes.
  int64_t numel() const { return impl().shape.numel(); }
  /// The element strides, one per dimension.
  const Strides& strides() const { return impl().strides; }
  /// The element stride of dimension `dim` (negative counts from the end).
  int64_t stride(int64_t dim) const { return strides()[wrap_axis(dim, ndim(), "stride")]; }
  /// Position of the first element in the storage, in elements (PyTorch's storage_offset()).
  int64_t offset() const { return impl().offset; }
  /// The runtime tag of the element type.
  static constexpr Dtype dtype() { return dtype_of<T>(); }
  /// The buffer this tensor is a view of.
  const std::shared_ptr<Storage>& storage() const { return impl().storage; }
  /// Whether the elements lie in row-major order without gaps (the stride of a size-1 dimension does not matter).
  bool is_contiguous() const {
    int64_t expect = 1;
    for (int i = ndim() - 1; i >= 0; --i) {
      if (shape()[i] == 1) continue;
      if (strides()[i] != expect) return false;
      expect *= shape()[i];
    }
    return true;
  }
  /// Pointer to the first element of the view.
  T* data() const { return static_cast<T*>(impl().storage->data()) + impl().offset; }
  /// The shared state; raises on an undefined tensor.
  Impl& impl() const {
    check(impl_ != nullptr, "tensor: use of an undefined tensor");
    return *impl_;
  }
  /// The shared state as a pointer, null for an undefined tensor.
  const std::shared_ptr<Impl>& impl_ptr() const { return impl_; }
  /// Whether both handles point at the same tensor (not merely at equal values).
  bool is_same(const Tensor& o) const { return impl_ == o.impl_; }

  //@}
  /// @name Element access
  //@{
  /// The offset from data() of the element at `idx`, one index per dimension (negative counts from the end).
  /// Raises when an index is out of range.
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
  /// The element at `idx` (see linear_offset()).
  T at(std::initializer_list<int64_t> idx) const { return data()[linear_offset(idx)]; }
  /// The element at the given indices: `x(0, 2)` is `x.at({0, 2})`.
  template <class... I>
  T operator()(I... idx) const {
    return at({static_cast<int64_t>(idx)...});
  }
  /// Writes one element; counts as an in-place modification.
  void set(std::initializer_list<int64_t> idx, T v) {
    check_inplace("set");
    data()[linear_offset(idx)] = v;
    bump_version();
  }
  /// The value of a one-element tensor; raises on any other.
  T item() const {
    check<ShapeError>(numel() == 1, "item: expected a tensor with one element, got shape ", shape());
    return data()[0];
  }
  /// The elements copied into a vector, in logical (row-major) order.
  std::vector<T> to_vector() const;  // in logical (row-major) order

  //@}
  /// @name Copies and conversion
  //@{
  /// A contiguous tensor of the same values: `*this` when already contiguous, else clone().
  Tensor contiguous() const;  // returns *this when already contiguous
  /// A contiguous copy, always; differentiable (the gradient flows back to this tensor).
  Tensor clone() const;       // always copies; differentiable
  /// The values converted to element type U, in a new tensor; not differentiable.
  template <class U>
  Tensor<U> to() const;       // dtype conversion (copies; not differentiable)
  /// A view of the same storage outside the graph: no grad_fn, and requires_grad false.
  Tensor detach() const {     // same storage, no graph
    Tensor t(std::make_shared<Impl>());
    t.impl_->storage = impl().storage;
    t.impl_->shape = impl().shape;
    t.impl_->strides = impl().strides;
    t.impl_->offset = impl().offset;
    return t;
  }

  //@}
  /// @name Views
  /// No copy (reshape() copies only when the strides leave no choice); defined in ops/shape.hpp.
  //@{
  /// reshape() with the sizes as a braced list.
  Tensor reshape(std::initializer_list<int64_t> shape) const { return reshape(std::vector<int64_t>(shape)); }
  /// The same elements with sizes `shape`, one of which may be -1 (inferred).
  /// A view when the strides allow one, else a copy.
  Tensor reshape(const std::vector<int64_t>& shape) const;  // one size may be -1; copies only if it must
  /// view() with the sizes as a braced list.
  Tensor view(std::initializer_list<int64_t> shape) const { return view(std::vector<int64_t>(shape)); }
  /// Like reshape(), but never copies: raises when the strides allow no view.
  Tensor view(const std::vector<int64_t>& shape) const;  // like reshape but never copies (error instead)
  /// The elements as one dimension (reshape to {-1}).
  Tensor flatten() const { return reshape(std::vector<int64_t>{-1}); }
  /// A view with the dimensions reordered: dimension i of the result is dimension `dims[i]` of this one.
  Tensor permute(const std::vector<int64_t>& dims) const;
  /// A view with dimensions `d0` and `d1` swapped.
  Tensor transpose(int64_t d0, int64_t d1) const;
  /// transpose(0, 1): a matrix's transpose.
  Tensor t() const { return transpose(0, 1); }
  /// A view of the indices [start, end) along `dim` in steps of `step` (> 0), as Python's `x[start:end:step]`.
  /// Negative bounds count from the end, and both are clamped to the size.
  Tensor slice(int64_t dim, int64_t start, int64_t end, int64_t step = 1) const;
  /// slice(dim, start, start + length).
  Tensor narrow(int64_t dim, int64_t start, int64_t length) const { return slice(dim, start, start + length); }
  /// The view at `index` along `dim`, which is dropped: one dimension fewer.
  Tensor select(int64_t dim, int64_t index) const;  // drops `dim`
  /// A view broadcast to `shape`: size-1 and new leading dimensions repeat with stride 0, nothing is copied.
  Tensor expand(const Shape& shape) const;
  /// expand() with the sizes as a braced list.
  Tensor expand(std::initializer_list<int64_t> shape) const { return expand(Shape(shape)); }
  /// The same elements without the size-1 dimensions.
  Tensor squeeze() const;
  /// The same elements without dimension `dim` if its size is 1, else unchanged.
  Tensor squeeze(int64_t dim) const;
  /// The same elements with a size-1 dimension inserted at `dim`.
  Tensor unsqueeze(int64_t dim) const;

  //@}
  /// @name In-place
  /// Not recorded by autograd; raise when they would corrupt it (see check_inplace()). Each returns `*this`;
  /// defined in ops/inplace.hpp.
  //@{
  /// Sets every element to 0.
  Tensor& zero_();
  /// Sets every element to `v`.
  Tensor& fill_(T v);
  /// Copies the values of `src` in, broadcast to this shape.
  Tensor& copy_(const Tensor& src);  // broadcasts src
  /// Adds `o` elementwise, broadcast to this shape.
  Tensor& add_(const Tensor& o);
  /// Subtracts `o` elementwise, broadcast to this shape.
  Tensor& sub_(const Tensor& o);
  /// Multiplies by `o` elementwise, broadcast to this shape.
  Tensor& mul_(const Tensor& o);
  /// Divides by `o` elementwise, broadcast to this shape.
  Tensor& div_(const Tensor& o);
  /// Adds `s` to every element.
  Tensor& add_(T s);
  /// Multiplies every element by `s`.
  Tensor& mul_(T s);

  //@}
  /// @name Autograd
  /// Float and double only.
  //@{
  /// Makes autograd record the ops on this tensor, or stop with `on` false (which a non-leaf refuses); returns `*this`.
  Tensor& requires_grad_(bool on = true) {
    static_assert(is_differentiable_v<T>, "requires_grad_: autograd needs a float or double tensor");
    check(on || !impl().grad_fn, "requires_grad_: cannot turn off requires_grad on a non-leaf tensor; use detach()");
    impl().requires_grad = on;
    return *this;
  }
  /// Whether autograd records the ops on this tensor.
  bool requires_grad() const { return impl().requires_grad; }
  /// Whether no recorded op computed this tensor (it has no grad_fn()).
  bool is_leaf() const { return !impl().grad_fn; }
  /// The node of the op that computed this tensor, null for a leaf.
  const std::shared_ptr<autograd::Node<T>>& grad_fn() const { return impl().grad_fn; }
  /// The gradient backward() accumulated here: a leaf's, or a non-leaf's that
  /// asked for it with retain_grad() (undefined until a backward pass reaches
  /// it). Asking a non-leaf that did not is an error, as its gradient is not
  /// kept (PyTorch warns and returns None).
  Tensor grad() const {
    check(!impl().grad_fn || impl().retains_grad,
          "grad: this tensor is not a leaf (it was computed by an op), so backward() does not keep its gradient; "
          "call retain_grad() on it before backward()");
    return Tensor(impl().grad);
  }
  /// Keeps this non-leaf tensor's gradient after backward(), readable with
  /// grad(); a leaf keeps its own anyway. Defined in autograd/engine.hpp.
  Tensor& retain_grad();
  /// Whether this non-leaf keeps its gradient (retain_grad() was called).
  bool retains_grad() const { return impl().retains_grad; }
  /// Makes `g` the stored gradient (the tensor itself, not a copy).
  void set_grad(const Tensor& g) { impl().grad = g.impl_; }
  /// Drops the stored gradient: grad() is undefined until the next backward pass.
  void zero_grad() { impl().grad.reset(); }  // like PyTorch's set_to_none=True
  /// Calls `hook(leaf)` each time a backward pass has finished adding this
  /// leaf's gradient to grad(): once per pass, with every path's contribution
  /// summed (PyTorch's register_post_accumulate_grad_hook). Returns an id for
  /// remove_post_accumulate_grad_hook. Defined in autograd/engine.hpp.
  int64_t register_post_accumulate_grad_hook(std::function<void(const Tensor&)> hook);
  /// Removes a hook by the id its registration returned (an unknown id is ignored).
  void remove_post_accumulate_grad_hook(int64_t id);
  /// Backward from a scalar (seed 1) or with an explicit seed gradient of this shape.
  void backward(autograd::BackwardOptions opt = {}) const;
  /// Backward with `seed` as the gradient of this tensor.
  void backward(const Tensor& seed, autograd::BackwardOptions opt = {}) const;

  //@}
  /// @name Eigen interop
  /// A zero-copy row-major map of a contiguous 2-D tensor.
  //@{
  /// The row-major dynamic-size Eigen matrix type that eigen() maps.
  using EigenMatrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  /// The elements as an Eigen::Map, without a copy; raises unless the tensor is contiguous and 2-D.
  Eigen::Map<EigenMatrix> eigen() const {
    check<ShapeError>(ndim() == 2 && is_contiguous(), "eigen: expected a contiguous 2-D tensor, got shape ",
                      shape(), is_contiguous() ? "" : " (not contiguous)");
    return Eigen::Map<EigenMatrix>(data(), shape()[0], shape()[1]);
  }

  //@}
  /// Counts an in-place write to the storage, so autograd can tell that a tensor it saved has changed.
  void bump_version() const { impl().storage->bump_version(); }
  /// The storage's count of in-place writes (see bump_version()).
  uint64_t version() const { return impl().storage->version(); }
  /// Raises unless the in-place op `op` may write here: not into a tensor that requires grad while grad mode is on,
  /// and not into a broadcast (stride-0) dimension. Defined in ops/inplace.hpp.
  void check_inplace(const char* op) const;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace strata

