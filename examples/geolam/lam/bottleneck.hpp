#pragma once
// B_det of Z^t = B_det(CA(Q_a + P_a, M^{t→t+k})): each action token is compressed to
// code_dim numbers and lifted back, with no sampling and no vector
// quantization. The compressed [B, A, code_dim] code is the compact latent
// action (what probes read, the WAM's target Z*); the lifted tokens are the
// paper's Z, which the FDM and h_geo read. The lift is a deterministic
// function of the code, so both carry the same information.
// Names: "norm" (LayerNorm over D), "compress" (Linear D→code_dim), "lift" (Linear code_dim→D).
#include <memory>
#include <strata/strata.hpp>

namespace geolam {

template <class T = float>
class DeterministicBottleneck : public strata::nn::Module<T> {
 public:
  std::shared_ptr<strata::nn::LayerNorm<T>> norm;
  std::shared_ptr<strata::nn::Linear<T>> compress_proj, lift_proj;

  DeterministicBottleneck(int64_t width, int64_t code_dim, strata::Generator& gen) {
    namespace nn = strata::nn;
    norm = this->register_module("norm", std::make_shared<nn::LayerNorm<T>>(width));
    compress_proj = this->register_module("compress", std::make_shared<nn::Linear<T>>(width, code_dim, gen));
    lift_proj = this->register_module("lift", std::make_shared<nn::Linear<T>>(code_dim, width, gen));
  }
  // tokens: [B, A, D] -> code [B, A, code_dim]
  strata::Tensor<T> compress(const strata::Tensor<T>& tokens) const {
    return compress_proj->forward(norm->forward(tokens));
  }
  // code: [B, A, code_dim] -> Z [B, A, D]
  strata::Tensor<T> lift(const strata::Tensor<T>& code) const { return lift_proj->forward(code); }
};

}  // namespace geolam
