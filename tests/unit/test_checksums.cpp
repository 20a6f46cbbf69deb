// CRC32C against its published check values, the hardware path against the
// tables, and the checksums safetensors files carry: written by default,
// hidden from metadata(), checked on open, and every single-bit flip of a
// file refused with a message naming it.
#include <gtest/gtest.h>
#include <strata/io.hpp>
#include <strata/strata.hpp>

#include <cstdint>
#include <string>
#include <vector>

using namespace strata;
using io::SafetensorsFile;
using io::TensorEntry;

namespace {

std::span<const std::byte> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::byte*>(s.data()), s.size()};
}

// The check values of RFC 3720 (iSCSI), appendix B.4, and the usual "123456789".
TEST(Crc32c, PublishedCheckValues) {
  EXPECT_EQ(io::crc32c(std::string_view("123456789")), 0xE3069283u);
  EXPECT_EQ(io::crc32c(std::string_view("")), 0u);
  const std::string zeros(32, '\0'), ones(32, '\xff');
  std::string ascending, descending;
  for (int i = 0; i < 32; ++i) {
    ascending += static_cast<char>(i);
    descending += static_cast<char>(31 - i);
  }
  for (auto f : {+[](std::span<const std::byte> b) { return io::crc32c(b); },
                 +[](std::span<const std::byte> b) { return io::crc32c_portable(b); }}) {
    EXPECT_EQ(f(as_bytes(zeros)), 0x8A9136AAu);
    EXPECT_EQ(f(as_bytes(ones)), 0x62A8AB43u);
    EXPECT_EQ(f(as_bytes(ascending)), 0x46DD794Eu);
    EXPECT_EQ(f(as_bytes(descending)), 0x113FDB5Cu);
  }
  EXPECT_EQ(io::crc32c_hex(0xE3069283u), "e3069283");
  EXPECT_EQ(io::crc32c_hex(0x0000000Au), "0000000a");
}

// Every length and alignment: the CPU's instruction and the tables agree, and
// a CRC continues across pieces.
TEST(Crc32c, HardwareAgreesWithTablesAndContinues) {
  Generator gen(3);
  const uint64_t base = gen.reserve(4096);
  std::string data(4096, '\0');
  for (std::size_t i = 0; i < data.size(); ++i)
    data[i] = static_cast<char>(static_cast<int>(gen.uniform_at(base, i) * 256.0));
  for (std::size_t start : {0u, 1u, 3u, 7u})
    for (std::size_t n = 0; n + start <= 300; n += 13) {
      const auto piece = as_bytes(data).subspan(start, n);
      EXPECT_EQ(io::crc32c(piece), io::crc32c_portable(piece)) << "start " << start << ", length " << n;
    }
  const auto all = as_bytes(data);
  EXPECT_EQ(io::crc32c(all.subspan(1000), io::crc32c(all.first(1000))), io::crc32c(all));
}

// Past three blocks of 8 KiB the hardware path runs three streams and joins
// them: every length around the block boundaries agrees with the tables.
TEST(Crc32c, InterleavedStreamsAgreeWithTablesOnLongInputs) {
  Generator gen(5);
  const std::size_t size = 3 * 3 * 8192 + 64;
  const uint64_t base = gen.reserve(size);
  std::string data(size, '\0');
  for (std::size_t i = 0; i < size; ++i)
    data[i] = static_cast<char>(static_cast<int>(gen.uniform_at(base, i) * 256.0));
  for (std::size_t n : std::initializer_list<std::size_t>{3 * 8192 - 1, 3 * 8192, 3 * 8192 + 1, 3 * 8192 + 13,
                                                           6 * 8192, 6 * 8192 + 7, size - 3})
    for (std::size_t start : std::initializer_list<std::size_t>{0, 3}) {
      const auto piece = as_bytes(data).subspan(start, n);
      EXPECT_EQ(io::crc32c(piece), io::crc32c_portable(piece)) << "start " << start << ", length " << n;
      EXPECT_EQ(io::crc32c(piece, 0x12345678u), io::crc32c_portable(piece, 0x12345678u)) << "continued, " << n;
    }
  // The join's arithmetic: multiplying by x^(8n) is n zero bytes.
  const std::string zeros(100, '\0');
  const uint32_t r = 0xDEADBEEFu;
  EXPECT_EQ(io::detail::crc32c_multiply(io::detail::crc32c_zeros(100), r),
            io::detail::crc32c_software(r, reinterpret_cast<const unsigned char*>(zeros.data()), zeros.size()));
}

std::vector<TensorEntry> entries() {
  return {TensorEntry::from("w", from_vector<float>({1.0f, -2.0f, 3.5f}, {3})),
          TensorEntry::from("idx", from_vector<int64_t>({5, 6}, {2})),
          TensorEntry::from("mask", from_vector<bool>({true, false}, {2}))};
}

TEST(SafetensorsChecksums, WrittenByDefaultCheckedOnOpenAndHiddenFromMetadata) {
  const std::string with = io::serialize_safetensors(entries(), {{"format", "pt"}});
  EXPECT_NE(with.find(io::kCrc32cHeaderKey), std::string::npos);
  EXPECT_NE(with.find(io::kCrc32cTensorsKey), std::string::npos);
  const SafetensorsFile f = SafetensorsFile::from_bytes(with);
  EXPECT_TRUE(f.has_checksums());
  EXPECT_EQ(f.metadata(), (io::Metadata{{"format", "pt"}}));
  EXPECT_EQ(f.get<float>("w").to_vector(), (std::vector<float>{1.0f, -2.0f, 3.5f}));

  // Re-saving what was read gives the same bytes: the checksums are recomputed, not copied.
  EXPECT_EQ(io::serialize_safetensors(f.entries(), f.metadata()), with);

  // Without them (the reference's bytes, or PyTorch's files) a file opens unchecked.
  const std::string without = io::serialize_safetensors(entries(), {{"format", "pt"}}, {.checksums = false});
  const SafetensorsFile g = SafetensorsFile::from_bytes(without);
  EXPECT_FALSE(g.has_checksums());
  EXPECT_EQ(g.metadata(), f.metadata());
  EXPECT_NO_THROW(g.verify());

  // The two keys are the file's, not the caller's.
  EXPECT_THROW(io::serialize_safetensors(entries(), {{io::kCrc32cHeaderKey, "00000000"}}), ValueError);
  EXPECT_THROW(io::serialize_safetensors(entries(), {{io::kCrc32cTensorsKey, ""}}), ValueError);
  EXPECT_NO_THROW(io::serialize_safetensors(entries(), {{io::kCrc32cHeaderKey, "x"}}, {.checksums = false}));
}

std::string error_of(const std::string& bytes, const io::ReadOptions& o = {}) {
  try {
    SafetensorsFile::from_bytes(bytes, "flipped.safetensors", o);
  } catch (const IoError& e) {
    return e.what();
  }
  return "";
}

// One random bit flipped anywhere, in the length prefix, the header, its
// padding or the data: the file is refused, and the message names it.
TEST(SafetensorsChecksums, EverySingleBitFlipIsRefused) {
  const std::string good = io::serialize_safetensors(entries(), {{"format", "pt"}});
  ASSERT_EQ(error_of(good), "");
  Generator gen(11);
  uint64_t header_end = 0;
  for (int i = 7; i >= 0; --i) header_end = (header_end << 8) | static_cast<unsigned char>(good[static_cast<std::size_t>(i)]);
  header_end += 8;
  int in_data = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const uint64_t base = gen.reserve(2);
    const auto at = static_cast<std::size_t>(gen.uniform_at(base, 0) * static_cast<double>(good.size()));
    const int bit = static_cast<int>(gen.uniform_at(base, 1) * 8.0);
    std::string bad = good;
    bad[at] = static_cast<char>(bad[at] ^ (1 << bit));
    in_data += at >= header_end;
    const std::string e = error_of(bad);
    EXPECT_NE(e.find("flipped.safetensors"), std::string::npos) << "byte " << at << " bit " << bit << ": '" << e << "'";
  }
  EXPECT_GT(in_data, 0);  // the flips reached the data, not only the header

  // A flipped data bit names the tensor; verify = false defers the check to verify().
  std::string bad = good;
  bad[bad.size() - 9] = static_cast<char>(bad[bad.size() - 9] ^ 4);  // inside a tensor's bytes
  const std::string e = error_of(bad);
  EXPECT_NE(e.find("does not match its checksum"), std::string::npos) << e;
  EXPECT_NE(e.find("tensor '"), std::string::npos) << e;
  const SafetensorsFile lazy = SafetensorsFile::from_bytes(bad, "flipped.safetensors", {.verify = false});
  EXPECT_THROW(lazy.verify(), IoError);
}

// A checksum entry that is missing its partner or is not hex is corruption.
TEST(SafetensorsChecksums, MalformedChecksumEntriesAreRefused) {
  const std::string one = io::serialize_safetensors(entries(), {{io::kCrc32cTensorsKey, "00000000"}}, {.checksums = false});
  EXPECT_NE(error_of(one).find("but not"), std::string::npos) << error_of(one);
  const std::string count =
      io::serialize_safetensors(entries(), {{io::kCrc32cTensorsKey, "00000000"}, {io::kCrc32cHeaderKey, "00000000"}},
                                {.checksums = false});
  EXPECT_NE(error_of(count), "");
  const std::string hex =
      io::serialize_safetensors(entries(), {{io::kCrc32cTensorsKey, "0,0,0"}, {io::kCrc32cHeaderKey, "zzzzzzzz"}},
                                {.checksums = false});
  EXPECT_NE(error_of(hex).find("hex"), std::string::npos) << error_of(hex);
}

}  // namespace
