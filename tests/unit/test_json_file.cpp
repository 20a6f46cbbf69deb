// JSON files with their own digest: written with it, read back equal, every
// single-bit flip refused naming the file, and files without a digest (by
// hand, by other tools) still read.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include <strata/io/json_file.hpp>

namespace fs = std::filesystem;
using namespace strata;

namespace {

fs::path json_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("strata-json-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

nlohmann::ordered_json sample_doc() {
  return {{"format", "sample"}, {"version", 1}, {"ratio", 0.1}, {"files", {{{"file", "a.bin"}, {"bytes", 12}}}},
          {"note", "caf\u00e9"}};
}

TEST(JsonFile, RoundTripsWithItsDigestLast) {
  const fs::path dir = json_dir("roundtrip");
  const std::string path = (dir / "doc.json").string();
  io::write_json_file(path, sample_doc());
  const std::string text = io::read_file(path);
  const std::size_t at = text.rfind("\"strata.crc32c\": \"");
  ASSERT_NE(at, std::string::npos);
  EXPECT_EQ(text.substr(at + 26), "\"\n}\n") << "the digest is the last key";
  const nlohmann::json back = io::read_json_file(path);
  EXPECT_EQ(back, nlohmann::json::parse(sample_doc().dump())) << "the digest key is not part of the document";
  // Writing the read document again gives the same bytes: the digest is a function of the content.
  io::write_json_file(path, back);
  EXPECT_EQ(io::read_file(path), io::json_text_with_digest(nlohmann::ordered_json::parse(back.dump())));
  for (const auto& e : fs::directory_iterator(dir)) EXPECT_EQ(e.path().filename(), "doc.json") << "no temp file left";
  fs::remove_all(dir);
}

TEST(JsonFile, EverySingleBitFlipIsRefusedNamingTheFile) {
  const fs::path dir = json_dir("flip");
  const std::string path = (dir / "manifest.json").string();
  const std::string good = io::json_text_with_digest(sample_doc());
  int refused = 0, trials = 0;
  for (std::size_t i = 0; i < good.size(); ++i)
    for (int b = 0; b < 8; ++b) {
      std::string bad = good;
      bad[i] = static_cast<char>(bad[i] ^ (1 << b));
      io::write_file(path, bad);
      ++trials;
      try {
        io::read_json_file(path);
        ADD_FAILURE() << "byte " << i << " bit " << b << " was accepted";
      } catch (const IoError& e) {
        ++refused;
        EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      }
    }
  EXPECT_EQ(refused, trials);
  fs::remove_all(dir);
}

TEST(JsonFile, AFileWithoutADigestReadsAndOtherDamageIsNamed) {
  const fs::path dir = json_dir("plain");
  const std::string path = (dir / "plain.json").string();
  io::write_file(path, "{\"format\": \"by hand\"}\n");
  EXPECT_EQ(io::read_json_file(path), (nlohmann::json{{"format", "by hand"}}));
  io::write_file(path, "[1, 2]");
  EXPECT_THROW(io::read_json_file(path), IoError) << "not an object";
  io::write_file(path, "{\"a\": ");
  EXPECT_THROW(io::read_json_file(path), IoError) << "not JSON";
  io::write_file(path, "{\"strata.checksum\": \"crc32c\", \"strata.crc32c\": \"12\"}");
  EXPECT_THROW(io::read_json_file(path), IoError) << "a malformed digest";
  io::write_file(path, "{\"strata.checksum\": \"crc32c\"}");
  EXPECT_THROW(io::read_json_file(path), IoError) << "a digest announced but missing";
  EXPECT_THROW(io::read_json_file((dir / "missing.json").string()), IoError);
  EXPECT_THROW(io::json_text_with_digest(nlohmann::ordered_json::array()), IoError);
  fs::remove_all(dir);
}

}  // namespace
