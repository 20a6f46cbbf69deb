#pragma once
// Content hashes that name what a file was made from: FNV-1a 64 over a
// canonical byte stream, printed as 16 hex digits. They identify inputs (an
// encoder, a frozen model, a dataset, a feature cache) so a consumer can say
// "made from another X" instead of silently mixing them; they are not a
// defence against a deliberate forgery.
//
//   geolam::Fnv1a64 h;  h.text("format");  h.tensor(t);  h.hex()
//   geolam::module_fingerprint(model.state_dict())   // names and values
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <strata/strata.hpp>

namespace geolam {

class Fnv1a64 {
 public:
  void bytes(const void* p, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (std::size_t i = 0; i < n; ++i) h_ = (h_ ^ b[i]) * 0x100000001b3ULL;
  }
  void text(const std::string& s) {
    bytes(s.data(), s.size());
    bytes("", 1);  // a terminator, so "ab"+"c" and "a"+"bc" differ
  }
  void integer(int64_t v) { bytes(&v, sizeof v); }
  // The float values in row-major order (whatever the strides).
  void values(const strata::Tensor<float>& t) {
    const strata::Tensor<float> c = t.contiguous();
    bytes(c.data(), static_cast<std::size_t>(c.numel()) * sizeof(float));
  }
  // Rank, sizes, then values: tensors of equal bytes but other shapes differ.
  void tensor(const strata::Tensor<float>& t) {
    integer(t.ndim());
    for (int d = 0; d < t.ndim(); ++d) integer(t.size(d));
    values(t);
  }
  std::string hex() const {
    const char* digits = "0123456789abcdef";
    std::string s(16, '0');
    for (int i = 0; i < 16; ++i) s[static_cast<std::size_t>(15 - i)] = digits[(h_ >> (4 * i)) & 15];
    return s;
  }

 private:
  uint64_t h_ = 0xcbf29ce484222325ULL;
};

// A module's identity from its named tensors (a state_dict): each name, then
// its values, in the order given. Shapes are implied by the architecture
// that owns the names, so they are not hashed (the GFM fingerprint of LAM
// checkpoints and E_v's hash in the feature cache are both this).
inline std::string module_fingerprint(const std::vector<std::pair<std::string, strata::Tensor<float>>>& tensors) {
  Fnv1a64 h;
  for (const auto& [name, t] : tensors) {
    h.text(name);
    h.values(t);
  }
  return h.hex();
}

}  // namespace geolam
