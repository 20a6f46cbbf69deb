#pragma once
/// @file
/// nn::Embedding: a table lookup, weight [num_embeddings, dim] ~ N(0, 1) as
/// PyTorch initializes it. The lookup is index_select, whose backward is an
/// index_add, so a row used several times gets the sum of its gradients
/// (deterministically, in index order).
#include "../ops/index.hpp"
#include "init.hpp"
#include "module.hpp"

namespace strata::nn {

template <class T = float>
class Embedding : public Module<T> {
 public:
  Tensor<T> weight;

  Embedding(int64_t num_embeddings, int64_t dim, Generator& gen) : num_(num_embeddings), dim_(dim) {
    check<ValueError>(num_embeddings > 0 && dim > 0, "Embedding: sizes must be positive, got num_embeddings=",
                      num_embeddings, ", dim=", dim);
    weight = this->register_parameter("weight", randn<T>({num_embeddings, dim}, gen));
  }
  /// index: [...] (values in [0, num_embeddings)) -> [..., dim]
  Tensor<T> forward(const Tensor<int64_t>& index) const {
    std::vector<int64_t> out_shape = index.shape().vec();
    out_shape.push_back(dim_);
    return index_select(weight, 0, index.reshape({-1})).reshape(out_shape);
  }
  Tensor<T> operator()(const Tensor<int64_t>& index) const { return forward(index); }
  int64_t num_embeddings() const { return num_; }
  int64_t embedding_dim() const { return dim_; }

 private:
  int64_t num_, dim_;
};

}  // namespace strata::nn
