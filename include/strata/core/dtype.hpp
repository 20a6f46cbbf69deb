#pragma once
/// @file
/// Element types. A Tensor's element type is fixed at compile time; the runtime
/// Dtype tag exists for files (safetensors, npy) and messages.
#include <Eigen/Core>
#include <cstdint>
#include <string_view>
#include <type_traits>

namespace strata {

/// The 16-bit brain float (Eigen's), for storage and conversion.
using bfloat16 = Eigen::bfloat16;

/// Runtime tag of an element type: float, double, bfloat16, int64_t, int32_t, uint8_t, bool.
enum class Dtype { f32, f64, bf16, i64, i32, u8, boolean };

/// Whether a Tensor can hold T: float, double, bfloat16, int64_t, int32_t, uint8_t or bool.
template <class T>
inline constexpr bool is_supported_v =
    std::is_same_v<T, float> || std::is_same_v<T, double> || std::is_same_v<T, bfloat16> ||
    std::is_same_v<T, int64_t> || std::is_same_v<T, int32_t> || std::is_same_v<T, uint8_t> ||
    std::is_same_v<T, bool>;

/// Types autograd works on. bfloat16 is storage and conversion only.
template <class T>
inline constexpr bool is_differentiable_v = std::is_same_v<T, float> || std::is_same_v<T, double>;

/// A type a Tensor can hold (is_supported_v).
template <class T>
concept Element = is_supported_v<T>;
/// A type autograd works on (is_differentiable_v): float or double.
template <class T>
concept Floating = is_differentiable_v<T>;

/// The Dtype tag of T.
template <class T>
constexpr Dtype dtype_of() {
  static_assert(is_supported_v<T>, "strata: unsupported element type");
  if constexpr (std::is_same_v<T, float>) return Dtype::f32;
  else if constexpr (std::is_same_v<T, double>) return Dtype::f64;
  else if constexpr (std::is_same_v<T, bfloat16>) return Dtype::bf16;
  else if constexpr (std::is_same_v<T, int64_t>) return Dtype::i64;
  else if constexpr (std::is_same_v<T, int32_t>) return Dtype::i32;
  else if constexpr (std::is_same_v<T, uint8_t>) return Dtype::u8;
  else return Dtype::boolean;
}

/// The name of `d` as PyTorch spells it (without "torch."): float32, float64, bfloat16, int64, int32, uint8, bool.
constexpr std::string_view dtype_name(Dtype d) {
  switch (d) {
    case Dtype::f32: return "float32";
    case Dtype::f64: return "float64";
    case Dtype::bf16: return "bfloat16";
    case Dtype::i64: return "int64";
    case Dtype::i32: return "int32";
    case Dtype::u8: return "uint8";
    case Dtype::boolean: return "bool";
  }
  return "?";
}

/// The size of one element of `d`, in bytes.
constexpr std::size_t dtype_size(Dtype d) {
  switch (d) {
    case Dtype::f32: case Dtype::i32: return 4;
    case Dtype::f64: case Dtype::i64: return 8;
    case Dtype::bf16: return 2;
    case Dtype::u8: case Dtype::boolean: return 1;
  }
  return 0;
}

/// Converts between element types; bfloat16 goes through float.
template <class U, class T>
inline U convert(T v) {
  if constexpr (std::is_same_v<T, U>) return v;
  else if constexpr (std::is_same_v<U, bool>) return static_cast<float>(v) != 0.0f;
  else if constexpr (std::is_same_v<T, bfloat16>) return static_cast<U>(static_cast<float>(v));
  else if constexpr (std::is_same_v<U, bfloat16>) return bfloat16(static_cast<float>(v));
  else return static_cast<U>(v);
}

}  // namespace strata
