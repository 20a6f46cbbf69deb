// Writes the seed corpus: files from strata's own writers plus every malformed
// case the unit tests check. Regenerate after changing the case lists:
//   cmake --build <build> --target fuzz_make_corpus && <build>/tests/fuzz/fuzz_make_corpus tests/fuzz/corpus
#include <filesystem>
#include <iostream>

#include "npy_cases.hpp"
#include "safetensors_cases.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: fuzz_make_corpus <corpus-dir>\n";
    return 2;
  }
  std::filesystem::path root(argv[1]);
  auto emit = [&](const char* parser, const std::vector<strata_cases::Case>& cases) {
    std::filesystem::create_directories(root / parser);
    for (const auto& c : cases) strata::io::write_file((root / parser / c.name).string(), c.bytes);
    std::cout << parser << ": " << cases.size() << " files\n";
  };
  auto st = strata_cases::safetensors_valid();
  for (auto& c : strata_cases::safetensors_malformed()) st.push_back(c);
  emit("safetensors", st);
  auto np = strata_cases::npy_valid();
  for (auto& c : strata_cases::npy_malformed()) np.push_back(c);
  emit("npy", np);
  return 0;
}
