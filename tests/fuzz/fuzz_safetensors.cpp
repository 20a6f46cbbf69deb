// libFuzzer target for the safetensors reader. Any exception other than
// IoError, any sanitizer report, and any broken round trip is a finding:
// whatever the reader accepts, the writer must write back and the reader must
// read again to the same tensors, and the writer's output is a fixed point.
#include <strata/io/safetensors.hpp>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <optional>
#include <string>

namespace {

using strata::IoError;
using strata::io::FileDtype;
using strata::io::SafetensorsFile;

void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz_safetensors: %s\n", what);
    std::abort();
  }
}

template <class T>
void touch(const SafetensorsFile& f, const std::string& k) {
  // IoError is a legal outcome here: misaligned views, bool bytes other than 0/1.
  try {
    auto v = f.view<T>(k);
    auto g = f.get<T>(k);
    require(v.numel() == g.numel(), "view and get disagree on the element count");
  } catch (const IoError&) {
  }
}

void exercise(const SafetensorsFile& f) {
  for (const auto& k : f.keys()) {
    switch (f.dtype(k)) {
      case FileDtype::f32: touch<float>(f, k); break;
      case FileDtype::f64: touch<double>(f, k); break;
      case FileDtype::bf16: touch<strata::bfloat16>(f, k); break;
      case FileDtype::f16: break;  // no tensor type; get_as below
      case FileDtype::i64: touch<int64_t>(f, k); break;
      case FileDtype::i32: touch<int32_t>(f, k); break;
      case FileDtype::u8: touch<uint8_t>(f, k); break;
      case FileDtype::boolean: touch<bool>(f, k); break;
    }
    try {
      auto x = f.get_as<float>(k);
      require(x.shape().vec() == f.shape(k), "get_as changed the shape");
    } catch (const IoError&) {
    }
    try {
      (void)f.get_as<int32_t>(k);
    } catch (const IoError&) {
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  std::string rewritten;
  {
    std::optional<SafetensorsFile> parsed;
    try {
      parsed.emplace(SafetensorsFile::from_bytes(bytes, "fuzz"));
    } catch (const IoError&) {
      return 0;
    }
    const SafetensorsFile& f = *parsed;
    exercise(f);
    rewritten = strata::io::serialize_safetensors(f.entries(), f.metadata());
    auto g = SafetensorsFile::from_bytes(rewritten, "rewritten");
    require(g.keys() == f.keys(), "round trip changed the names");
    require(g.metadata() == f.metadata(), "round trip changed the metadata");
    for (const auto& k : f.keys()) {
      require(g.dtype(k) == f.dtype(k), "round trip changed a dtype");
      require(g.shape(k) == f.shape(k), "round trip changed a shape");
      auto a = f.bytes(k), b = g.bytes(k);
      require(a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin()), "round trip changed the data");
    }
    require(strata::io::serialize_safetensors(g.entries(), g.metadata()) == rewritten,
            "the writer's output is not a fixed point");
  }
  return 0;
}
