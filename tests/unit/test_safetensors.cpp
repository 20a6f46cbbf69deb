// safetensors: golden bytes from the format's specification, round trips for
// every dtype, zero-copy views, dtype checks, every malformed-file case, and a
// round trip with PyTorch (Debian's python3-torch) where it is installed.
#include <gtest/gtest.h>
#include <strata/io.hpp>
#include <strata/strata.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>

#include "../fuzz/safetensors_cases.hpp"

using namespace strata;
using io::FileDtype;
using io::SafetensorsFile;
using io::TensorEntry;

namespace {

// The reference writer's bytes exactly: no checksum entries.
const io::WriteOptions kReference{.checksums = false};

std::string bytes_of(std::initializer_list<int> v) {
  std::string s;
  for (int b : v) s += static_cast<char>(b);
  return s;
}

std::filesystem::path temp_dir() {
  auto d = std::filesystem::temp_directory_path() /
           ("strata_st_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::create_directories(d);
  return d;
}

// Written by hand from the specification: three tensors of three dtypes and a
// __metadata__ block. Layout rules (as the reference writer): tensors sorted
// by dtype alignment, largest first (I64, then F32, then BOOL), then by name;
// compact JSON with __metadata__ first; padded with spaces to a multiple of 8.
// The JSON text is 212 bytes, so 4 spaces of padding: N = 216 = 0xd8.
const std::string kGoldenHeader =
    "{\"__metadata__\":{\"epoch\":\"3\",\"format\":\"pt\"},"
    "\"idx\":{\"dtype\":\"I64\",\"shape\":[1],\"data_offsets\":[0,8]},"
    "\"w\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,16]},"
    "\"mask\":{\"dtype\":\"BOOL\",\"shape\":[3],\"data_offsets\":[16,19]}}"
    "    ";
std::string golden_file() {
  return bytes_of({0xd8, 0, 0, 0, 0, 0, 0, 0}) + kGoldenHeader +
         bytes_of({5, 0, 0, 0, 0, 0, 0, 0,                  // idx: int64 5
                   0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0,  // w: float 1.0, -2.0
                   1, 0, 1});                               // mask: true, false, true
}

}  // namespace

TEST(Safetensors, GoldenBytesRead) {
  ASSERT_EQ(kGoldenHeader.size(), 216u);
  auto f = SafetensorsFile::from_bytes(golden_file());
  EXPECT_EQ(f.keys(), (std::vector<std::string>{"idx", "mask", "w"}));
  EXPECT_EQ(f.metadata(), (io::Metadata{{"epoch", "3"}, {"format", "pt"}}));
  EXPECT_EQ(f.dtype("idx"), FileDtype::i64);
  EXPECT_EQ(f.dtype("w"), FileDtype::f32);
  EXPECT_EQ(f.dtype("mask"), FileDtype::boolean);
  EXPECT_EQ(f.shape("w"), (std::vector<int64_t>{2}));
  EXPECT_EQ(f.data_offset(), 8u + 216u);
  EXPECT_EQ(f.get<int64_t>("idx").to_vector(), (std::vector<int64_t>{5}));
  EXPECT_EQ(f.get<float>("w").to_vector(), (std::vector<float>{1.0f, -2.0f}));
  EXPECT_EQ(f.get<bool>("mask").to_vector(), (std::vector<bool>{true, false, true}));
}

TEST(Safetensors, GoldenBytesWrite) {
  // Given in another order than the file's: the writer must sort.
  std::vector<TensorEntry> e = {
      TensorEntry::from("mask", from_vector<bool>({true, false, true}, {3})),
      TensorEntry::from("w", from_vector<float>({1.0f, -2.0f}, {2})),
      TensorEntry::from("idx", from_vector<int64_t>({5}, {1})),
  };
  EXPECT_EQ(io::serialize_safetensors(e, {{"format", "pt"}, {"epoch", "3"}}, kReference), golden_file());
  auto dir = temp_dir();
  io::save_safetensors((dir / "g.safetensors").string(), e, {{"format", "pt"}, {"epoch", "3"}}, kReference);
  EXPECT_EQ(io::read_file((dir / "g.safetensors").string()), golden_file());
  std::filesystem::remove_all(dir);
}

// The reference implementation's own test vectors (safetensors/src/tensor.rs:
// test_serialization, test_serialization_forced_alignement, test_empty).
TEST(Safetensors, MatchesReferenceTestVectors) {
  auto x = from_vector<float>({0, 1, 2, 3, 4, 5}, {1, 2, 3});
  std::string expect1 =
      bytes_of({64, 0, 0, 0, 0, 0, 0, 0}) + "{\"attn.0\":{\"dtype\":\"F32\",\"shape\":[1,2,3],\"data_offsets\":[0,24]}}" +
      bytes_of({0, 0, 0, 0, 0, 0, 128, 63, 0, 0, 0, 64, 0, 0, 64, 64, 0, 0, 128, 64, 0, 0, 160, 64});
  EXPECT_EQ(io::serialize_safetensors({TensorEntry::from("attn.0", x)}, {}, kReference), expect1);
  std::string expect2 = bytes_of({72, 0, 0, 0, 0, 0, 0, 0}) +
                        "{\"attn0\":{\"dtype\":\"F32\",\"shape\":[1,1,2,3],\"data_offsets\":[0,24]}}       " +
                        bytes_of({0, 0, 0, 0, 0, 0, 128, 63, 0, 0, 0, 64, 0, 0, 64, 64, 0, 0, 128, 64, 0, 0, 160, 64});
  EXPECT_EQ(io::serialize_safetensors({TensorEntry::from("attn0", x.reshape({1, 1, 2, 3}))}, {}, kReference), expect2);
  EXPECT_EQ(io::serialize_safetensors({}, {}, kReference), bytes_of({8, 0, 0, 0, 0, 0, 0, 0}) + "{}      ");
  EXPECT_EQ(io::serialize_safetensors({}, {{"framework", "pt"}}, kReference),
            bytes_of({40, 0, 0, 0, 0, 0, 0, 0}) + "{\"__metadata__\":{\"framework\":\"pt\"}}     ");
  for (const auto& s : {expect1, expect2}) {
    auto f = SafetensorsFile::from_bytes(s);
    ASSERT_EQ(f.size(), 1u);
    EXPECT_EQ(f.get<float>(f.keys()[0]).to_vector(), x.to_vector());
  }
}

TEST(Safetensors, WriterOrdersByAlignmentThenName) {
  std::vector<TensorEntry> e = {
      TensorEntry::from("a_bool", from_vector<bool>({true}, {1})),
      TensorEntry::from("b_u8", from_vector<uint8_t>({1}, {1})),
      TensorEntry::from("c_bf16", from_vector<bfloat16>({bfloat16(1.0f)}, {1})),
      TensorEntry::raw("d_f16", FileDtype::f16, {1}, {std::byte{0}, std::byte{0x3c}}),
      TensorEntry::from("e_i32", from_vector<int32_t>({1}, {1})),
      TensorEntry::from("f_f32", from_vector<float>({1}, {1})),
      TensorEntry::from("g_f64", from_vector<double>({1}, {1})),
      TensorEntry::from("h_i64", from_vector<int64_t>({1}, {1})),
      TensorEntry::from("z_i64", from_vector<int64_t>({2}, {1})),
  };
  auto f = SafetensorsFile::from_bytes(io::serialize_safetensors(e));
  std::vector<std::string> order = {"h_i64", "z_i64", "g_f64", "f_f32", "e_i32", "c_bf16", "d_f16", "b_u8", "a_bool"};
  uint64_t at = 0;
  for (const auto& n : order) {
    EXPECT_EQ(f.info(n).begin, at) << n;
    at = f.info(n).end;
  }
  // Descending alignment: every tensor starts aligned for its own type.
  for (const auto& n : order)
    EXPECT_EQ((f.data_offset() + f.info(n).begin) % io::file_dtype_size(f.dtype(n)), 0u) << n;
}

namespace {
template <class T>
void round_trip(const Tensor<T>& t) {
  auto dir = temp_dir();
  auto path = (dir / "x.safetensors").string();
  io::save_safetensors<T>(path, {{"x", t}}, {{"k", "v"}});
  SafetensorsFile f(path);
  EXPECT_EQ(f.dtype("x"), io::file_dtype_of<T>());
  EXPECT_EQ(f.shape("x"), t.shape().vec());
  EXPECT_EQ(f.metadata().at("k"), "v");
  auto a = f.get<T>("x"), b = f.view<T>("x");
  auto want = t.to_vector();
  EXPECT_EQ(a.to_vector(), want);
  EXPECT_EQ(b.to_vector(), want);
  EXPECT_EQ(a.shape(), t.shape());
  std::filesystem::remove_all(dir);
}
}  // namespace

TEST(Safetensors, RoundTripEveryDtype) {
  Generator gen(7);
  round_trip(randn<float>({3, 4}, gen));
  round_trip(randn<double>({2, 3, 2}, gen));
  round_trip(randn<float>({5}, gen).to<bfloat16>());
  round_trip(from_vector<int64_t>({-5, std::numeric_limits<int64_t>::max(), 0}, {3}));
  round_trip(from_vector<int32_t>({-7, 1 << 30, 3, 4}, {2, 2}));
  round_trip(from_vector<uint8_t>({0, 128, 255}, {3}));
  round_trip(from_vector<bool>({true, false, false, true}, {2, 2}));
  round_trip(from_vector<float>({3.5f}, {}));  // 0-d
  round_trip(zeros<double>({0, 4}));            // empty
}

TEST(Safetensors, NonContiguousInputIsWrittenInLogicalOrder) {
  auto x = from_vector<float>({1, 2, 3, 4, 5, 6}, {2, 3}).t();
  ASSERT_FALSE(x.is_contiguous());
  auto f = SafetensorsFile::from_bytes(io::serialize_safetensors({TensorEntry::from("x", x)}));
  EXPECT_EQ(f.get<float>("x").to_vector(), (std::vector<float>{1, 4, 2, 5, 3, 6}));
  EXPECT_EQ(f.shape("x"), (std::vector<int64_t>{3, 2}));
}

TEST(Safetensors, Float16ReadsConverted) {
  // 1, -2, 65504 (max), 2^-24 (smallest subnormal), 2^-14 (smallest normal), +inf, nan, -0
  std::vector<uint16_t> h = {0x3c00, 0xc000, 0x7bff, 0x0001, 0x0400, 0x7c00, 0x7e00, 0x8000};
  std::vector<std::byte> b;
  for (uint16_t v : h) {
    b.push_back(static_cast<std::byte>(v & 0xff));
    b.push_back(static_cast<std::byte>(v >> 8));
  }
  auto f = SafetensorsFile::from_bytes(io::serialize_safetensors({TensorEntry::raw("h", FileDtype::f16, {8}, b)}));
  EXPECT_EQ(f.dtype("h"), FileDtype::f16);
  EXPECT_THROW(f.get<float>("h"), DtypeError);
  auto x = f.get_as<float>("h").to_vector();
  EXPECT_EQ(x[0], 1.0f);
  EXPECT_EQ(x[1], -2.0f);
  EXPECT_EQ(x[2], 65504.0f);
  EXPECT_EQ(x[3], std::ldexp(1.0f, -24));
  EXPECT_EQ(x[4], std::ldexp(1.0f, -14));
  EXPECT_EQ(x[5], std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(x[6]));
  EXPECT_EQ(x[7], 0.0f);
  EXPECT_TRUE(std::signbit(x[7]));
  // Raw bytes are as written.
  auto raw = f.bytes("h");
  ASSERT_EQ(raw.size(), 16u);
  EXPECT_EQ(static_cast<int>(raw[1]), 0x3c);
}

TEST(Safetensors, GetAsConvertsAndChecksRange) {
  auto f = SafetensorsFile::from_bytes(io::serialize_safetensors({
      TensorEntry::from("d", from_vector<double>({1.5, -2.0}, {2})),
      TensorEntry::from("big", from_vector<float>({3e9f}, {1})),
      TensorEntry::from("nan", from_vector<float>({NAN}, {1})),
      TensorEntry::from("i", from_vector<int64_t>({300, 2}, {2})),
  }));
  EXPECT_EQ(f.get_as<float>("d").to_vector(), (std::vector<float>{1.5f, -2.0f}));
  EXPECT_EQ(f.get_as<int64_t>("d").to_vector(), (std::vector<int64_t>{1, -2}));
  EXPECT_EQ(f.get_as<double>("i").to_vector(), (std::vector<double>{300.0, 2.0}));
  EXPECT_THROW(f.get_as<int32_t>("big"), IoError);
  EXPECT_THROW(f.get_as<int64_t>("nan"), IoError);
  EXPECT_THROW(f.get_as<uint8_t>("i"), IoError);  // 300 does not fit
  EXPECT_EQ(f.get_as<int32_t>("i").to_vector(), (std::vector<int32_t>{300, 2}));
}

TEST(Safetensors, ZeroCopyViewLivesInTheMappingAndOutlivesTheFile) {
  auto dir = temp_dir();
  auto path = (dir / "z.safetensors").string();
  auto w = from_vector<float>({1, 2, 3, 4, 5, 6}, {2, 3});
  io::save_safetensors<float>(path, {{"w", w}, {"b", from_vector<float>({9}, {1})}});
  Tensor<float> v;
  {
    SafetensorsFile f(path);
    v = f.view<float>("w");
    auto file = f.file_bytes();
    auto p = reinterpret_cast<const std::byte*>(v.data());
    EXPECT_GE(p, file.data() + f.data_offset());
    EXPECT_LE(p + v.numel() * sizeof(float), file.data() + file.size());
    EXPECT_EQ(p, f.bytes("w").data());
    EXPECT_NE(reinterpret_cast<const std::byte*>(f.get<float>("w").data()), p);  // get copies
  }
  // The SafetensorsFile is gone; the view keeps the mapping.
  EXPECT_EQ(v.to_vector(), w.to_vector());
  EXPECT_EQ(v.shape(), w.shape());
  // In-place writes go to private pages, never to the file.
  v.mul_(2.0f);
  EXPECT_EQ(v.at({1, 2}), 12.0f);
  EXPECT_EQ(SafetensorsFile(path).get<float>("w").to_vector(), w.to_vector());
  std::filesystem::remove_all(dir);
}

TEST(Safetensors, DtypeMismatchIsDtypeError) {
  auto f = SafetensorsFile::from_bytes(golden_file());
  EXPECT_THROW(f.get<double>("w"), DtypeError);
  EXPECT_THROW(f.view<int32_t>("w"), DtypeError);
  EXPECT_THROW(f.get<uint8_t>("mask"), DtypeError);
  try {
    f.get<double>("w");
    FAIL() << "expected DtypeError";
  } catch (const DtypeError& e) {
    EXPECT_NE(std::string(e.what()).find("'w' is F32, not F64"), std::string::npos) << e.what();
  }
  EXPECT_THROW(f.get<float>("nope"), ValueError);
}

TEST(Safetensors, MisalignedViewIsRefusedButGetCopies) {
  // Header of 12 bytes (no padding, as a careless writer might) puts F32 data at byte 20.
  std::string h = "{" + strata_cases::f32_entry("a", "[1]", "[0,4]") + "}";
  h.resize(((h.size() + 3) / 8) * 8 + 4, ' ');  // 8 + N == 4 (mod 8)
  std::string file = strata_cases::st_file(h, bytes_of({0, 0, 0x80, 0x3f}));
  auto f = SafetensorsFile::from_bytes(file);
  ASSERT_EQ(f.data_offset() % 8, 4u);
  EXPECT_EQ(f.get<float>("a").item(), 1.0f);
  auto p = reinterpret_cast<uintptr_t>(f.bytes("a").data());
  if (p % alignof(float) != 0) EXPECT_THROW(f.view<float>("a"), IoError);
  else EXPECT_EQ(f.view<float>("a").item(), 1.0f);
  // An 8-byte type at a 4 (mod 8) offset from an 8-aligned base is never aligned.
  std::string h2 = "{\"a\":{\"dtype\":\"F64\",\"shape\":[1],\"data_offsets\":[0,8]}}";
  h2.resize(((h2.size() + 3) / 8) * 8 + 4, ' ');
  auto g = SafetensorsFile::from_bytes(strata_cases::st_file(h2, std::string(8, '\0')));
  ASSERT_EQ(reinterpret_cast<uintptr_t>(g.file_bytes().data()) % 8, 0u);
  EXPECT_THROW(g.view<double>("a"), IoError);
  EXPECT_EQ(g.get<double>("a").item(), 0.0);
}

TEST(Safetensors, BoolBytesOtherThanZeroOrOneAreRejected) {
  // Without checksums, so the reader's own check of the values is what refuses them.
  auto s = io::serialize_safetensors({TensorEntry::from("m", from_vector<bool>({true, false}, {2}))}, {}, kReference);
  s[s.size() - 1] = '\x02';
  auto f = SafetensorsFile::from_bytes(s);
  EXPECT_THROW(f.get<bool>("m"), IoError);
  EXPECT_THROW(f.view<bool>("m"), IoError);
  EXPECT_THROW(f.get_as<float>("m"), IoError);
  EXPECT_THROW(f.get_as<uint8_t>("m"), IoError);
}

TEST(Safetensors, WriterRejectsBadEntries) {
  auto x = from_vector<float>({1, 2}, {2});
  EXPECT_THROW(io::serialize_safetensors({TensorEntry::from("a", x), TensorEntry::from("a", x)}), ValueError);
  EXPECT_THROW(io::serialize_safetensors({TensorEntry::from("__metadata__", x)}), ValueError);
  EXPECT_THROW(io::serialize_safetensors({TensorEntry::raw("r", FileDtype::f32, {3}, std::vector<std::byte>(8))}),
               ShapeError);
  EXPECT_THROW(io::serialize_safetensors({TensorEntry::from("\xff", x)}), ValueError);  // not UTF-8
  EXPECT_THROW(io::serialize_safetensors({}, {{"k", "\xc3"}}), ValueError);
  EXPECT_THROW(io::save_safetensors("/nonexistent-dir/x.safetensors", {TensorEntry::from("a", x)}), IoError);
}

TEST(Safetensors, NamesAndMetadataWithEscapesRoundTrip) {
  std::string odd = "a \"quoted\"\\name\n\twith \x01 and \xc3\xa9";
  auto f = SafetensorsFile::from_bytes(
      io::serialize_safetensors({TensorEntry::from(odd, from_vector<float>({1}, {1}))}, {{odd, odd}}));
  EXPECT_EQ(f.keys(), std::vector<std::string>{odd});
  EXPECT_EQ(f.metadata().at(odd), odd);
}

TEST(Safetensors, EveryMalformedFileIsAnIoErrorSayingWhatIsWrong) {
  auto cases = strata_cases::safetensors_malformed();
  ASSERT_GE(cases.size(), 30u);
  for (const auto& c : cases) {
    try {
      auto f = SafetensorsFile::from_bytes(c.bytes, c.name);
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const IoError& e) {
      std::string msg = e.what();
      EXPECT_NE(msg.find(c.expect), std::string::npos) << c.name << ": message was: " << msg;
      EXPECT_NE(msg.find("safetensors: '" + c.name + "'"), std::string::npos) << msg;
    } catch (const std::exception& e) {
      ADD_FAILURE() << c.name << ": not an IoError: " << e.what();
    }
  }
  for (const auto& c : strata_cases::safetensors_valid()) EXPECT_NO_THROW(SafetensorsFile::from_bytes(c.bytes)) << c.name;
}

// A file of `n` empty tensors (or `n` metadata entries), built by hand.
std::string many_entries_file(std::size_t tensors, std::size_t metadata) {
  std::string h = "{";
  if (metadata > 0) {
    h += "\"__metadata__\":{";
    for (std::size_t i = 0; i < metadata; ++i) h += (i ? ",\"m" : "\"m") + std::to_string(i) + "\":\"\"";
    h += "}";
  }
  for (std::size_t i = 0; i < tensors; ++i)
    h += (i || metadata ? ",\"t" : "\"t") + std::to_string(i) + "\":{\"dtype\":\"F32\",\"shape\":[0],\"data_offsets\":[0,0]}";
  h += "}";
  while (h.size() % 8 != 0) h += ' ';
  std::string f(8, '\0');
  for (int i = 0; i < 8; ++i) f[static_cast<std::size_t>(i)] = static_cast<char>((h.size() >> (8 * i)) & 0xff);
  return f + h;
}

TEST(Safetensors, TensorAndMetadataCountsAreBounded) {
  // At the limits: opened.
  EXPECT_EQ(SafetensorsFile::from_bytes(many_entries_file(io::kSafetensorsMaxTensors, 0)).size(),
            io::kSafetensorsMaxTensors);
  EXPECT_EQ(SafetensorsFile::from_bytes(many_entries_file(1, io::kSafetensorsMaxMetadata)).metadata().size(),
            io::kSafetensorsMaxMetadata);
  // One past, and a million (a 58 MB header): refused, saying which limit.
  for (std::size_t n : {io::kSafetensorsMaxTensors + 1, std::size_t{1'000'000}}) {
    try {
      SafetensorsFile::from_bytes(many_entries_file(n, 0), "many.safetensors");
      ADD_FAILURE() << n << " tensors accepted";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("more than 262144 tensors"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("many.safetensors"), std::string::npos) << e.what();
    }
  }
  try {
    SafetensorsFile::from_bytes(many_entries_file(1, io::kSafetensorsMaxMetadata + 1));
    ADD_FAILURE() << "metadata past the limit accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("more than 65536 entries"), std::string::npos) << e.what();
  }
}

TEST(Safetensors, FileErrorsNameThePath) {
  try {
    SafetensorsFile f("/nonexistent/model.safetensors");
    FAIL();
  } catch (const IoError& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find("/nonexistent/model.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find("No such file or directory"), std::string::npos) << msg;
  }
  EXPECT_THROW(SafetensorsFile f(std::filesystem::temp_directory_path().string()), IoError);  // a directory
}

TEST(Safetensors, ModuleStateDictRoundTrip) {
  Generator g1(1), g2(2);
  nn::Linear<float> a(3, 2, g1), b(3, 2, g2);
  ASSERT_NE(a.weight.to_vector(), b.weight.to_vector());
  auto dir = temp_dir();
  auto path = (dir / "m.safetensors").string();
  io::save_safetensors(path, a.state_dict());
  SafetensorsFile f(path);
  EXPECT_EQ(f.keys(), (std::vector<std::string>{"bias", "weight"}));
  b.load_state_dict(f.state_dict<float>());
  EXPECT_EQ(b.weight.to_vector(), a.weight.to_vector());
  EXPECT_EQ(b.bias.to_vector(), a.bias.to_vector());
  // A float64 file loads into a float module through conversion.
  io::save_safetensors<double>(path, {{"weight", a.weight.to<double>()}, {"bias", a.bias.to<double>()}});
  nn::Linear<float> c(3, 2, g2);
  c.load_state_dict(io::load_safetensors<float>(path));
  EXPECT_EQ(c.weight.to_vector(), a.weight.to_vector());
  // Entries of a file re-save to the same bytes.
  EXPECT_EQ(io::serialize_safetensors(SafetensorsFile(path).entries()), io::read_file(path));
  std::filesystem::remove_all(dir);
}

TEST(IoFile, MappedFileAndFileWriter) {
  auto dir = temp_dir();
  auto path = (dir / "f.bin").string();
  {
    io::FileWriter w(path);
    w.write(std::string_view("abc"));
    std::byte b[2] = {std::byte{0}, std::byte{0xff}};
    w.write(std::span<const std::byte>(b, 2));
    EXPECT_EQ(w.bytes_written(), 5u);
    w.sync();
    w.close();
    w.close();  // idempotent
    EXPECT_THROW(w.write(std::string_view("x")), IoError);
  }
  io::MappedFile m(path);
  ASSERT_EQ(m.size(), 5u);
  EXPECT_EQ(static_cast<char>(m.data()[2]), 'c');
  EXPECT_EQ(static_cast<int>(m.data()[4]), 0xff);
  io::MappedFile moved(std::move(m));
  EXPECT_EQ(moved.size(), 5u);
  EXPECT_EQ(m.size(), 0u);  // NOLINT: moved-from is empty by contract
  EXPECT_EQ(m.data(), nullptr);
  io::write_file(path, std::string_view(""));
  io::MappedFile empty(path);
  EXPECT_EQ(empty.size(), 0u);
  EXPECT_EQ(io::read_file(path), "");
  EXPECT_THROW(io::FileWriter((dir / "no" / "such").string()), IoError);
  std::filesystem::remove_all(dir);
}

TEST(Safetensors, LargeTensorRoundTripThroughTheMapping) {
  auto dir = temp_dir();
  auto path = (dir / "big.safetensors").string();
  Generator gen(11);
  auto x = randn<float>({1024, 1024}, gen);
  io::save_safetensors<float>(path, {{"x", x}});
  EXPECT_EQ(std::filesystem::file_size(path), SafetensorsFile(path).data_offset() + 4u * 1024 * 1024);
  auto v = SafetensorsFile(path).view<float>("x");
  EXPECT_EQ(v.to_vector(), x.to_vector());
  std::filesystem::remove_all(dir);
}

// ---------------------------------------------------------------- PyTorch
namespace {
bool have_torch() { return std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") == 0; }

// Reads and writes safetensors with struct/json (Debian has no Python
// safetensors package). Reads in.safetensors, checks what strata wrote, and
// writes out.safetensors from a torch.nn.Linear's state_dict, an input and the
// Linear's output, laid out its own way (reverse name order, no dtype sort).
const char* kPyScript = R"PY(
import json, struct, sys, torch
d = sys.argv[1]
DT = {"F32": torch.float32, "F64": torch.float64, "BF16": torch.bfloat16, "F16": torch.float16,
      "I64": torch.int64, "I32": torch.int32, "U8": torch.uint8, "BOOL": torch.bool}
NAME = {v: k for k, v in DT.items()}

def load(path):
    b = open(path, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    h = json.loads(b[8:8 + n])
    meta = h.pop("__metadata__", {})
    out = {}
    for k, v in h.items():
        s, e = v["data_offsets"]
        raw = bytearray(b[8 + n + s:8 + n + e])
        t = torch.frombuffer(raw, dtype=DT[v["dtype"]]) if raw else torch.empty(0, dtype=DT[v["dtype"]])
        out[k] = t.reshape(v["shape"])
    return out, meta

def save(path, tensors, meta):
    header, data, off = {}, b"", 0
    if meta:
        header["__metadata__"] = meta
    for k in sorted(tensors, reverse=True):
        t = tensors[k].contiguous()
        raw = t.view(torch.uint8).numpy().tobytes() if t.numel() else b""
        header[k] = {"dtype": NAME[t.dtype], "shape": list(t.shape), "data_offsets": [off, off + len(raw)]}
        data += raw
        off += len(raw)
    hb = json.dumps(header).encode()
    hb += b" " * ((8 - len(hb) % 8) % 8)
    open(path, "wb").write(struct.pack("<Q", len(hb)) + hb + data)

t, meta = load(d + "/in.safetensors")
assert meta == {"from": "strata"}, meta
assert torch.equal(t["f32"], torch.arange(12, dtype=torch.float32).reshape(3, 4) / 4)
assert torch.equal(t["f64"], torch.tensor([[1.0, -2.5]], dtype=torch.float64))
assert torch.equal(t["bf16"], torch.tensor([0.5, -3.0, 256.0], dtype=torch.bfloat16))
assert torch.equal(t["i64"], torch.tensor([-(2**40), 7]))
assert torch.equal(t["i32"], torch.tensor([[1, -2], [3, 4]], dtype=torch.int32))
assert torch.equal(t["u8"], torch.tensor([0, 200, 255], dtype=torch.uint8))
assert torch.equal(t["bool"], torch.tensor([True, False, True]))
assert t["empty"].shape == (0, 2)

torch.manual_seed(0)
lin = torch.nn.Linear(4, 3)
x = torch.randn(5, 4)
with torch.no_grad():
    y = lin(x)
out = dict(lin.state_dict())
out["x"] = x
out["y"] = y
out["half"] = torch.tensor([1.5, -0.25, 1024.0], dtype=torch.float16)
out["mask"] = torch.tensor([[True], [False]])
save(d + "/out.safetensors", out, {"framework": "pt"})
)PY";
}  // namespace

TEST(Safetensors, PyTorchRoundTrip) {
  if (!have_torch()) GTEST_SKIP() << "/usr/bin/python3 with torch (Debian python3-torch) is not installed";
  auto dir = temp_dir();
  std::vector<TensorEntry> e = {
      TensorEntry::from("f32", arange<float>(12).reshape({3, 4}).mul_(0.25f)),
      TensorEntry::from("f64", from_vector<double>({1.0, -2.5}, {1, 2})),
      TensorEntry::from("bf16", from_vector<bfloat16>({bfloat16(0.5f), bfloat16(-3.0f), bfloat16(256.0f)}, {3})),
      TensorEntry::from("i64", from_vector<int64_t>({-(int64_t{1} << 40), 7}, {2})),
      TensorEntry::from("i32", from_vector<int32_t>({1, -2, 3, 4}, {2, 2})),
      TensorEntry::from("u8", from_vector<uint8_t>({0, 200, 255}, {3})),
      TensorEntry::from("bool", from_vector<bool>({true, false, true}, {3})),
      TensorEntry::from("empty", zeros<float>({0, 2})),
  };
  io::save_safetensors((dir / "in.safetensors").string(), e, {{"from", "strata"}});
  {
    std::ofstream(dir / "rt.py") << kPyScript;
  }
  std::string cmd = "/usr/bin/python3 " + (dir / "rt.py").string() + " " + dir.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;

  SafetensorsFile f((dir / "out.safetensors").string());
  EXPECT_EQ(f.metadata().at("framework"), "pt");
  EXPECT_EQ(f.dtype("weight"), FileDtype::f32);
  EXPECT_EQ(f.shape("weight"), (std::vector<int64_t>{3, 4}));
  // PyTorch's Linear state_dict loads into strata's Linear by name, and computes the same output.
  Generator gen(3);
  nn::Linear<float> lin(4, 3, gen);
  lin.load_state_dict({{"weight", f.get<float>("weight")}, {"bias", f.view<float>("bias")}});
  auto y = lin(f.get<float>("x"));
  auto want = f.get<float>("y");
  ASSERT_EQ(y.shape(), want.shape());
  auto yv = y.to_vector(), wv = want.to_vector();
  for (std::size_t i = 0; i < yv.size(); ++i) EXPECT_NEAR(yv[i], wv[i], 1e-5f) << i;
  EXPECT_EQ(f.get_as<float>("half").to_vector(), (std::vector<float>{1.5f, -0.25f, 1024.0f}));
  EXPECT_EQ(f.get<bool>("mask").to_vector(), (std::vector<bool>{true, false}));
  EXPECT_EQ(f.shape("mask"), (std::vector<int64_t>{2, 1}));
  std::filesystem::remove_all(dir);
}
