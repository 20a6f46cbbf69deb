// .npy: golden bytes from the format's specification, round trips for every
// dtype, version 2.0 reading, every malformed-file case, and a cross-check
// against numpy (Debian's python3-numpy under /usr/bin/python3) where installed.
#include <gtest/gtest.h>
#include <strata/io.hpp>
#include <strata/strata.hpp>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>

#include "../fuzz/npy_cases.hpp"

using namespace strata;

namespace {

std::filesystem::path temp_dir() {
  auto d = std::filesystem::temp_directory_path() /
           ("strata_npy_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::create_directories(d);
  return d;
}

// By hand from numpy's format description: magic "\x93NUMPY", version 1.0,
// header length 118 (0x76, little-endian u16), then the dict (57 characters),
// numpy's 20 spare spaces for the first axis (21 digits minus the 1 of "2"),
// 40 spaces of padding and '\n', so that 10 + 118 = 128 is a multiple of 64;
// then two little-endian float32: 1.0 and -2.0.
std::string golden() {
  std::string s("\x93NUMPY\x01\x00\x76\x00", 10);
  s += "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";
  s += std::string(60, ' ');
  s += '\n';
  s += std::string("\x00\x00\x80\x3f\x00\x00\x00\xc0", 8);
  return s;
}

std::span<const std::byte> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::byte*>(s.data()), s.size()};
}

template <class T>
void round_trip(const Tensor<T>& t) {
  auto dir = temp_dir();
  auto path = (dir / "x.npy").string();
  io::save_npy(path, t);
  auto back = io::load_npy<T>(path);
  EXPECT_EQ(back.shape(), t.shape());
  EXPECT_EQ(back.to_vector(), t.to_vector());
  auto h = io::parse_npy_header(as_bytes(io::read_file(path)));
  EXPECT_EQ(h.data_offset % 64, 0u);
  EXPECT_EQ(h.dtype, io::file_dtype_of<T>());
  std::filesystem::remove_all(dir);
}

}  // namespace

TEST(Npy, GoldenBytes) {
  ASSERT_EQ(golden().size(), 136u);
  auto x = io::npy_from_bytes<float>(as_bytes(golden()));
  EXPECT_EQ(x.shape(), Shape({2}));
  EXPECT_EQ(x.to_vector(), (std::vector<float>{1.0f, -2.0f}));
  EXPECT_EQ(io::npy_to_bytes(from_vector<float>({1.0f, -2.0f}, {2})), golden());
}

TEST(Npy, RoundTripEveryDtype) {
  Generator gen(3);
  round_trip(randn<float>({3, 4}, gen));
  round_trip(randn<double>({2, 2, 3}, gen));
  round_trip(from_vector<int64_t>({std::numeric_limits<int64_t>::min(), 0, 5}, {3}));
  round_trip(from_vector<int32_t>({-1, 2, 3, 1 << 30}, {4, 1}));
  round_trip(from_vector<uint8_t>({0, 255, 17}, {1, 3}));
  round_trip(from_vector<bool>({true, false, true}, {3}));
  round_trip(from_vector<double>({2.5}, {}));  // 0-d: shape ()
  round_trip(zeros<float>({0, 7}));
  round_trip(zeros<float>({123456789012, 0}));  // a 12-digit first axis
}

TEST(Npy, NonContiguousIsWrittenInLogicalOrder) {
  auto x = from_vector<int32_t>({1, 2, 3, 4, 5, 6}, {2, 3}).t();
  ASSERT_FALSE(x.is_contiguous());
  auto back = io::npy_from_bytes<int32_t>(as_bytes(io::npy_to_bytes(x)));
  EXPECT_EQ(back.to_vector(), (std::vector<int32_t>{1, 4, 2, 5, 3, 6}));
  EXPECT_EQ(back.shape(), Shape({3, 2}));
}

TEST(Npy, HeaderShapes) {
  auto h0 = io::npy_to_bytes(from_vector<float>({1}, {}));
  EXPECT_NE(h0.find("'shape': (), }"), std::string::npos);
  auto h2 = io::npy_to_bytes(zeros<uint8_t>({2, 3}));
  EXPECT_NE(h2.find("{'descr': '|u1', 'fortran_order': False, 'shape': (2, 3), }"), std::string::npos);
  auto hb = io::npy_to_bytes(zeros<bool>({1}));
  EXPECT_NE(hb.find("'descr': '|b1'"), std::string::npos);
}

TEST(Npy, ReadsVersion2AndOtherSpellings) {
  for (const auto& c : strata_cases::npy_valid()) EXPECT_NO_THROW(io::parse_npy_header(as_bytes(c.bytes))) << c.name;
  auto v2 = strata_cases::npy_valid().back();
  ASSERT_EQ(v2.name, "valid_v2");
  auto h = io::parse_npy_header(as_bytes(v2.bytes));
  EXPECT_EQ(h.major, 2);
  EXPECT_EQ(h.data_offset, 12 + (v2.bytes.size() - 12 - 8));
  auto x = io::npy_from_bytes<int32_t>(as_bytes(v2.bytes));
  EXPECT_EQ(x.shape(), Shape({1, 2}));
  EXPECT_EQ(x.to_vector(), (std::vector<int32_t>{1, 2}));
  // '<u1' and '<b1' are accepted as well as '|u1' and '|b1'.
  auto u = strata_cases::npy_file(1, strata_cases::npy_dict("<u1", "False", "(2,)"), "\x07\x08");
  EXPECT_EQ(io::npy_from_bytes<uint8_t>(as_bytes(u)).to_vector(), (std::vector<uint8_t>{7, 8}));
  auto b = strata_cases::npy_file(1, strata_cases::npy_dict("<b1", "False", "(2,)"), std::string("\x01\x00", 2));
  EXPECT_EQ(io::npy_from_bytes<bool>(as_bytes(b)).to_vector(), (std::vector<bool>{true, false}));
}

TEST(Npy, DtypeMismatchAndConversion) {
  auto s = golden();
  EXPECT_THROW(io::npy_from_bytes<double>(as_bytes(s)), DtypeError);
  EXPECT_EQ(io::npy_from_bytes_as<double>(as_bytes(s)).to_vector(), (std::vector<double>{1.0, -2.0}));
  EXPECT_EQ(io::npy_from_bytes_as<int32_t>(as_bytes(s)).to_vector(), (std::vector<int32_t>{1, -2}));
  EXPECT_THROW(io::npy_from_bytes_as<uint8_t>(as_bytes(s)), IoError);  // -2 does not fit
  // float16 reads through conversion: 1.0, -2.0 as halves.
  auto h = strata_cases::npy_file(1, strata_cases::npy_dict("<f2", "False", "(2,)"), std::string("\x00\x3c\x00\xc0", 4));
  EXPECT_EQ(io::npy_from_bytes_as<float>(as_bytes(h)).to_vector(), (std::vector<float>{1.0f, -2.0f}));
  EXPECT_THROW(io::npy_from_bytes<float>(as_bytes(h)), DtypeError);
}

TEST(Npy, BoolBytesOtherThanZeroOrOneAreRejected) {
  auto s = io::npy_to_bytes(from_vector<bool>({true, false}, {2}));
  s.back() = '\x05';
  EXPECT_THROW(io::npy_from_bytes<bool>(as_bytes(s)), IoError);
  EXPECT_THROW(io::npy_from_bytes_as<float>(as_bytes(s)), IoError);
}

TEST(Npy, EveryMalformedFileIsAnIoErrorSayingWhatIsWrong) {
  auto cases = strata_cases::npy_malformed();
  ASSERT_GE(cases.size(), 30u);
  for (const auto& c : cases) {
    try {
      io::parse_npy_header(as_bytes(c.bytes), c.name);
      ADD_FAILURE() << c.name << ": accepted";
    } catch (const IoError& e) {
      std::string msg = e.what();
      EXPECT_NE(msg.find(c.expect), std::string::npos) << c.name << ": message was: " << msg;
      EXPECT_NE(msg.find("npy: '" + c.name + "'"), std::string::npos) << msg;
    } catch (const std::exception& e) {
      ADD_FAILURE() << c.name << ": not an IoError: " << e.what();
    }
  }
}

TEST(Npy, FileErrorsNameThePath) {
  try {
    io::load_npy<float>("/nonexistent/a.npy");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("'/nonexistent/a.npy': No such file or directory"), std::string::npos)
        << e.what();
  }
  auto dir = temp_dir();
  io::write_file((dir / "bad.npy").string(), std::string("\x93NUMPY\x01\x00\x02\x00{}", 12));
  try {
    io::load_npy<float>((dir / "bad.npy").string());
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find((dir / "bad.npy").string()), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

// ---------------------------------------------------------------- numpy
namespace {
bool have_numpy() { return std::system("/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1") == 0; }
const char* kPyScript = R"PY(
import sys, numpy as np
d = sys.argv[1]
a = np.load(d + "/from_strata.npy")
assert a.dtype == np.float32 and a.shape == (2, 3), (a.dtype, a.shape)
assert (a == np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5).all()
b = np.load(d + "/from_strata_bool.npy")
assert b.dtype == np.bool_ and b.tolist() == [[True], [False]]
np.save(d + "/np_f64.npy", np.array([[1.25, -3.0, 7.0]]))
np.save(d + "/np_i64.npy", np.arange(4, dtype=np.int64) - 2)
np.save(d + "/np_scalar.npy", np.array(9, dtype=np.int32))
np.save(d + "/np_same.npy", np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5)
np.save(d + "/np_u8.npy", np.zeros((12345678, 0), dtype=np.uint8))
np.save(d + "/np_fortran.npy", np.asfortranarray(np.ones((2, 3), dtype=np.float32)))
)PY";
}  // namespace

TEST(Npy, NumpyCrossCheck) {
  if (!have_numpy()) GTEST_SKIP() << "/usr/bin/python3 with numpy is not installed";
  auto dir = temp_dir();
  auto x = arange<float>(6).reshape({2, 3}).mul_(0.5f);
  io::save_npy((dir / "from_strata.npy").string(), x);
  io::save_npy((dir / "from_strata_bool.npy").string(), from_vector<bool>({true, false}, {2, 1}));
  { std::ofstream(dir / "np.py") << kPyScript; }
  std::string cmd = "/usr/bin/python3 " + (dir / "np.py").string() + " " + dir.string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;

  auto f = io::load_npy<double>((dir / "np_f64.npy").string());
  EXPECT_EQ(f.shape(), Shape({1, 3}));
  EXPECT_EQ(f.to_vector(), (std::vector<double>{1.25, -3.0, 7.0}));
  EXPECT_EQ(io::load_npy<int64_t>((dir / "np_i64.npy").string()).to_vector(), (std::vector<int64_t>{-2, -1, 0, 1}));
  auto s = io::load_npy<int32_t>((dir / "np_scalar.npy").string());
  EXPECT_EQ(s.ndim(), 0);
  EXPECT_EQ(s.item(), 9);
  EXPECT_EQ(io::load_npy<uint8_t>((dir / "np_u8.npy").string()).shape(), Shape({12345678, 0}));
  EXPECT_THROW(io::load_npy<float>((dir / "np_fortran.npy").string()), IoError);
  // Our writer lays the file out exactly as np.save does.
  EXPECT_EQ(io::read_file((dir / "np_same.npy").string()), io::read_file((dir / "from_strata.npy").string()));
  EXPECT_EQ(io::read_file((dir / "np_u8.npy").string()), io::npy_to_bytes(zeros<uint8_t>({12345678, 0})));
  std::filesystem::remove_all(dir);
}
