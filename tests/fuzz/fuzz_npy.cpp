// libFuzzer target for the .npy reader. Any exception other than IoError, any
// sanitizer report, and any broken round trip is a finding: an accepted array
// written back by save's writer must read again to the same shape and bytes.
#include <strata/io/npy.hpp>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace {

using strata::IoError;
using strata::io::FileDtype;

void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz_npy: %s\n", what);
    std::abort();
  }
}

std::span<const std::byte> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::byte*>(s.data()), s.size()};
}

template <class T>
void round_trip(std::span<const std::byte> in) {
  strata::Tensor<T> t;
  try {
    t = strata::io::npy_from_bytes<T>(in, "fuzz");
  } catch (const IoError&) {
    return;  // bool bytes other than 0/1
  }
  std::string out = strata::io::npy_to_bytes(t);
  auto h = strata::io::parse_npy_header(as_bytes(out), "rewritten");
  require(h.shape == t.shape().vec(), "round trip changed the shape");
  auto back = strata::io::npy_from_bytes<T>(as_bytes(out), "rewritten");
  std::size_t n = static_cast<std::size_t>(t.numel()) * sizeof(T);
  require(n == 0 || std::memcmp(back.data(), t.data(), n) == 0, "round trip changed the data");
  require(strata::io::npy_to_bytes(back) == out, "the writer's output is not a fixed point");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::span<const std::byte> in(reinterpret_cast<const std::byte*>(data), size);
  strata::io::NpyHeader h;
  try {
    h = strata::io::parse_npy_header(in, "fuzz");
  } catch (const IoError&) {
    return 0;
  }
  try {
    auto x = strata::io::npy_from_bytes_as<double>(in, "fuzz");
    require(x.shape().vec() == h.shape, "load_as changed the shape");
    (void)strata::io::npy_from_bytes_as<int64_t>(in, "fuzz");
  } catch (const IoError&) {
  }
  switch (h.dtype) {
    case FileDtype::f32: round_trip<float>(in); break;
    case FileDtype::f64: round_trip<double>(in); break;
    case FileDtype::i64: round_trip<int64_t>(in); break;
    case FileDtype::i32: round_trip<int32_t>(in); break;
    case FileDtype::u8: round_trip<uint8_t>(in); break;
    case FileDtype::boolean: round_trip<bool>(in); break;
    case FileDtype::f16: case FileDtype::bf16: break;  // read-only here
  }
  return 0;
}
