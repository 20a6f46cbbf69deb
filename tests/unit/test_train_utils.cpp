// Training-run utilities: progress bar, metrics logs, gnuplot plots, the PNG
// writer and image grids (decoded by an independent reader below), and the
// deterministic data loader.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <strata/strata.hpp>
#include <strata/train.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace {

namespace fs = std::filesystem;
using namespace strata::train;

fs::path temp_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("strata_train_test_" + std::to_string(::getpid()) + "_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}
std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  std::string l;
  while (std::getline(in, l)) out.push_back(l);
  return out;
}
std::string read_text(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// ---------------------------------------------------------------- progress

TEST(Progress, NonTtyPrintsOneLinePerEveryStepsAndAtTheEnd) {
  std::ostringstream os;
  double now = 0;
  {
    Progress bar(10, {.desc = "train", .every = 3, .out = &os, .tty = false, .clock = [&] { return now; }});
    for (int i = 1; i <= 10; ++i) {
      now = i;  // one step per second
      bar.update(1, {{"loss", 1.0 / i}});
    }
  }  // destructor finishes
  auto lines = lines_of(os.str());
  ASSERT_EQ(lines.size(), 4u) << os.str();  // steps 3, 6, 9 and the final 10
  EXPECT_EQ(lines[0], "train 3/10  30% 1 it/s ETA 00:07 loss=0.3333");
  EXPECT_EQ(lines[1], "train 6/10  60% 1 it/s ETA 00:04 loss=0.1667");
  EXPECT_EQ(lines[2], "train 9/10  90% 1 it/s ETA 00:01 loss=0.1111");
  EXPECT_EQ(lines[3], "train 10/10 100% 1 it/s ETA 00:00 loss=0.1");
  EXPECT_EQ(os.str().find('\r'), std::string::npos);
  EXPECT_EQ(os.str().find('\x1b'), std::string::npos);
}

TEST(Progress, NonTtyFinalLineNotRepeated) {
  std::ostringstream os;
  double now = 0;
  Progress bar(4, {.every = 2, .out = &os, .tty = false, .clock = [&] { return now; }});
  for (int i = 0; i < 4; ++i) {
    now += 0.5;
    bar.update();
  }
  bar.finish();
  bar.finish();
  auto lines = lines_of(os.str());
  ASSERT_EQ(lines.size(), 2u) << os.str();
  EXPECT_EQ(lines[0], "2/4  50% 2 it/s ETA 00:01");
  EXPECT_EQ(lines[1], "4/4 100% 2 it/s ETA 00:00");
}

TEST(Progress, TtyRedrawsOneLineInPlace) {
  std::ostringstream os;
  double now = 0;
  Progress bar(4, {.desc = "fit", .bar_width = 8, .min_redraw_seconds = 0, .out = &os, .tty = true,
                   .clock = [&] { return now; }});
  now = 2;
  bar.update(1, {{"loss", 2.5}, {"lr", 0.001}});
  EXPECT_EQ(os.str(), "\rfit 1/4 [==>     ]  25% 0.5 it/s ETA 00:06 loss=2.5 lr=0.001\x1b[K");
  now = 4;
  bar.update(1, {{"loss", 1.25}});
  bar.finish();
  const std::string s = os.str();
  EXPECT_EQ(std::count(s.begin(), s.end(), '\n'), 1);  // only the end of the run
  EXPECT_EQ(s.back(), '\n');
  EXPECT_EQ(std::count(s.begin(), s.end(), '\r'), 3);  // two updates and the final draw
  EXPECT_NE(s.find("\rfit 2/4 [====>   ]  50% 0.5 it/s ETA 00:04 loss=1.25 lr=0.001\x1b[K"), std::string::npos) << s;
}

TEST(Progress, TtyRedrawIsThrottled) {
  std::ostringstream os;
  double now = 0;
  Progress bar(100, {.min_redraw_seconds = 1.0, .out = &os, .tty = true, .clock = [&] { return now; }});
  for (int i = 0; i < 100; ++i) {
    now += 0.01;  // 100 steps in one second: the first draws, the rest are too soon, the last completes
    bar.update();
  }
  bar.finish();
  const std::string s = os.str();
  EXPECT_EQ(std::count(s.begin(), s.end(), '\r'), 3) << s;  // step 1, step 100, finish
}

TEST(Progress, ResumedRunCountsRateFromItsFirstStep) {
  std::ostringstream os;
  double now = 100;
  Progress bar(100, {.every = 25, .initial = 50, .out = &os, .tty = false, .clock = [&] { return now; }});
  now = 110;
  bar.set_step(75);
  now = 110.01;
  bar.set_step(100);
  bar.finish();
  auto lines = lines_of(os.str());
  ASSERT_EQ(lines.size(), 2u) << os.str();
  EXPECT_EQ(lines[0], "75/100  75% 2.5 it/s ETA 00:10");
  EXPECT_EQ(lines[1], "100/100 100% 5 it/s ETA 00:00");
  std::ostringstream fast;
  Progress quick(2000, {.every = 1000, .out = &fast, .tty = false, .clock = [&] { return now; }});
  now += 0.5;
  quick.set_step(1000);
  EXPECT_EQ(fast.str(), "1000/2000  50% 2000 it/s ETA 00:01\n");
}

TEST(Progress, DurationFormatting) {
  EXPECT_EQ(strata::train::detail::format_duration(0), "00:00");
  EXPECT_EQ(strata::train::detail::format_duration(75), "01:15");
  EXPECT_EQ(strata::train::detail::format_duration(3725), "1:02:05");
  EXPECT_EQ(strata::train::detail::format_duration(NAN), "--:--");
}

// ---------------------------------------------------------------- metrics

TEST(Metrics, JsonlParsesWithNlohmannAndCsvHasStableColumns) {
  auto d = temp_dir("metrics");
  {
    MetricsLogger log({.jsonl = (d / "m.jsonl").string(), .csv = (d / "m.csv").string(),
                       .columns = {"loss", "lr", "note"}});
    log.log(1, "train", {{"loss", 0.5}, {"lr", 1e-3}});
    log.log(2, "train", {{"lr", 2e-3}, {"loss", 0.25}});  // other key order: same columns
    log.log(2, "eval", {{"loss", NAN}, {"note", "a,b \"q\""}});
  }
  auto jl = lines_of(read_text(d / "m.jsonl"));
  ASSERT_EQ(jl.size(), 3u);
  auto j0 = nlohmann::ordered_json::parse(jl[0]);
  std::vector<std::string> keys;
  for (auto& [k, v] : j0.items()) keys.push_back(k);
  EXPECT_EQ(keys, (std::vector<std::string>{"step", "split", "loss", "lr"}));
  EXPECT_EQ(j0["step"].get<int64_t>(), 1);
  EXPECT_EQ(j0["split"].get<std::string>(), "train");
  EXPECT_EQ(j0["loss"].get<double>(), 0.5);
  EXPECT_EQ(j0["lr"].get<double>(), 1e-3);
  auto j2 = nlohmann::json::parse(jl[2]);
  EXPECT_EQ(j2["split"], "eval");
  EXPECT_TRUE(j2["loss"].is_null());
  EXPECT_EQ(j2["note"], "a,b \"q\"");

  auto cl = lines_of(read_text(d / "m.csv"));
  ASSERT_EQ(cl.size(), 4u);
  EXPECT_EQ(cl[0], "step,split,loss,lr,note");
  EXPECT_EQ(cl[1], "1,train,0.5,0.001,");
  EXPECT_EQ(cl[2], "2,train,0.25,0.002,");
  EXPECT_EQ(cl[3], "2,eval,nan,,\"a,b \"\"q\"\"\"");
  EXPECT_EQ(parse_csv_line(cl[3]), (std::vector<std::string>{"2", "eval", "nan", "", "a,b \"q\""}));
}

TEST(Metrics, DoublesRoundTripExactly) {
  auto d = temp_dir("roundtrip");
  const double x = 0.1 + 0.2, y = 1.0 / 3.0;
  {
    MetricsLogger log({.jsonl = (d / "m.jsonl").string(), .csv = (d / "m.csv").string()});
    log.log(7, "train", {{"a", x}, {"b", y}, {"n", int64_t{1} << 40}});
  }
  auto j = nlohmann::json::parse(lines_of(read_text(d / "m.jsonl"))[0]);
  EXPECT_EQ(j["a"].get<double>(), x);
  EXPECT_EQ(j["b"].get<double>(), y);
  EXPECT_EQ(j["n"].get<int64_t>(), int64_t{1} << 40);
  for (const char* f : {"m.jsonl", "m.csv"}) {
    auto rows = read_metrics((d / f).string());
    ASSERT_EQ(rows.size(), 1u) << f;
    ASSERT_EQ(rows[0].size(), 5u) << f;
    EXPECT_EQ(rows[0][0].first, "step");
    EXPECT_EQ(rows[0][0].second.number(), 7.0);
    EXPECT_EQ(rows[0][1].second.string(), "train");
    EXPECT_EQ(rows[0][2].second.number(), x) << f;
    EXPECT_EQ(rows[0][3].second.number(), y) << f;
  }
}

TEST(Metrics, NewCsvKeyIsErrorAndNothingIsWritten) {
  auto d = temp_dir("newkey");
  MetricsLogger log({.jsonl = (d / "m.jsonl").string(), .csv = (d / "m.csv").string()});
  log.log(1, "train", {{"loss", 1.0}});
  try {
    log.log(2, "eval", {{"loss", 1.0}, {"acc", 0.5}});
    FAIL() << "expected ValueError";
  } catch (const strata::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("'acc'"), std::string::npos) << e.what();
  }
  log.log(3, "train", {{"loss", 0.5}});
  EXPECT_EQ(lines_of(read_text(d / "m.jsonl")).size(), 2u);
  EXPECT_EQ(lines_of(read_text(d / "m.csv")), (std::vector<std::string>{"step,split,loss", "1,train,1", "3,train,0.5"}));
  EXPECT_THROW(log.log(4, "train", {{"step", 1.0}}), strata::ValueError);
}

TEST(Metrics, AppendKeepsHistoryAndHeader) {
  auto d = temp_dir("append");
  MetricsOptions o{.jsonl = (d / "m.jsonl").string(), .csv = (d / "m.csv").string()};
  { MetricsLogger(o).log(1, "train", {{"loss", 1.0}, {"lr", 0.1}}); }
  o.append = true;
  { MetricsLogger(o).log(2, "train", {{"lr", 0.2}}); }
  EXPECT_EQ(lines_of(read_text(d / "m.csv")),
            (std::vector<std::string>{"step,split,loss,lr", "1,train,1,0.1", "2,train,,0.2"}));
  EXPECT_EQ(lines_of(read_text(d / "m.jsonl")).size(), 2u);
}

TEST(Metrics, ReaderRejectsMalformedJson) {
  auto d = temp_dir("bad");
  for (const char* bad : {"{\"a\":1", "{\"a\":[1]}", "{\"a\" 1}", "{\"a\":1} x", "{\"a\":\"\\q\"}", "[1]", "{\"a\":-}"}) {
    std::ofstream(d / "b.jsonl") << "{\"ok\":1}\n" << bad << "\n";
    try {
      read_metrics((d / "b.jsonl").string());
      ADD_FAILURE() << "accepted " << bad;
    } catch (const strata::IoError& e) {
      EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(read_metrics((d / "missing.jsonl").string()), strata::IoError);
}

// ---------------------------------------------------------------- PNG (own reader)

// An independent reader: bitwise CRC and Adler (no tables), chunk walk,
// stored-block inflate, filter-0 scanlines.
uint32_t crc_bitwise(const uint8_t* p, std::size_t n) {
  uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}
uint32_t be32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}
struct Decoded {
  uint32_t width = 0, height = 0;
  int color_type = -1;
  std::vector<std::string> chunk_types;
  std::vector<uint8_t> pixels;
};
Decoded decode_png(const std::vector<uint8_t>& f) {
  Decoded out;
  const uint8_t sig[8] = {137, 80, 78, 71, 13, 10, 26, 10};
  if (f.size() < 8 || !std::equal(sig, sig + 8, f.begin())) throw std::runtime_error("bad signature");
  std::vector<uint8_t> z;
  std::size_t pos = 8;
  while (pos + 12 <= f.size()) {
    uint32_t len = be32(&f[pos]);
    if (pos + 12 + len > f.size()) throw std::runtime_error("chunk past end");
    std::string type(f.begin() + static_cast<long>(pos + 4), f.begin() + static_cast<long>(pos + 8));
    if (crc_bitwise(&f[pos + 4], len + 4) != be32(&f[pos + 8 + len])) throw std::runtime_error("bad CRC in " + type);
    const uint8_t* data = &f[pos + 8];
    out.chunk_types.push_back(type);
    if (type == "IHDR") {
      out.width = be32(data);
      out.height = be32(data + 4);
      if (data[8] != 8) throw std::runtime_error("depth");
      out.color_type = data[9];
    } else if (type == "IDAT") {
      z.insert(z.end(), data, data + len);
    }
    pos += 12 + len;
  }
  if (pos != f.size()) throw std::runtime_error("trailing bytes");
  if ((z[0] * 256 + z[1]) % 31 != 0 || (z[0] & 15) != 8) throw std::runtime_error("zlib header");
  std::vector<uint8_t> raw;
  std::size_t i = 2;
  while (true) {
    uint8_t h = z.at(i++);
    if (((h >> 1) & 3) != 0) throw std::runtime_error("not a stored block");
    uint32_t len = z.at(i) | (uint32_t{z.at(i + 1)} << 8), nlen = z.at(i + 2) | (uint32_t{z.at(i + 3)} << 8);
    if ((len ^ 0xFFFFu) != nlen) throw std::runtime_error("LEN/NLEN");
    if (len > 65535) throw std::runtime_error("block too long");
    i += 4;
    raw.insert(raw.end(), z.begin() + static_cast<long>(i), z.begin() + static_cast<long>(i + len));
    i += len;
    if (h & 1) break;
  }
  uint32_t a = 1, b = 0;
  for (uint8_t v : raw) {
    a = (a + v) % 65521;
    b = (b + a) % 65521;
  }
  if (be32(&z.at(i)) != ((b << 16) | a) || i + 4 != z.size()) throw std::runtime_error("adler32");
  const int ch = out.color_type == 0 ? 1 : out.color_type == 2 ? 3 : out.color_type == 6 ? 4 : 2;
  const std::size_t row = std::size_t{out.width} * static_cast<std::size_t>(ch);
  if (raw.size() != (row + 1) * out.height) throw std::runtime_error("raw size");
  for (uint32_t y = 0; y < out.height; ++y) {
    if (raw[y * (row + 1)] != 0) throw std::runtime_error("filter");
    out.pixels.insert(out.pixels.end(), raw.begin() + static_cast<long>(y * (row + 1) + 1),
                      raw.begin() + static_cast<long>((y + 1) * (row + 1)));
  }
  return out;
}
std::vector<uint8_t> read_bytes(const fs::path& p) {
  std::string s = read_text(p);
  return std::vector<uint8_t>(s.begin(), s.end());
}

TEST(Png, ChecksumsMatchKnownValues) {
  const std::string s = "123456789";
  auto p = reinterpret_cast<const uint8_t*>(s.data());
  EXPECT_EQ(crc32(p, s.size()), 0xCBF43926u);  // the standard check value
  EXPECT_EQ(crc32(p + 4, 5, crc32(p, 4)), 0xCBF43926u);
  const std::string w = "Wikipedia";
  EXPECT_EQ(adler32(reinterpret_cast<const uint8_t*>(w.data()), w.size()), 0x11E60398u);
  std::vector<uint8_t> big(100000);
  for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<uint8_t>(i * 7 + 3);
  uint32_t a = 1, b = 0;
  for (uint8_t v : big) {
    a = (a + v) % 65521;
    b = (b + a) % 65521;
  }
  EXPECT_EQ(adler32(big.data(), big.size()), (b << 16) | a);
}

TEST(Png, GridSizeStructureAndPixels) {
  const int64_t n = 5, h = 3, w = 4, c = 3;
  std::vector<uint8_t> v(static_cast<std::size_t>(n * h * w * c));
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<uint8_t>(i % 251);
  auto batch = strata::from_vector(v, {n, h, w, c});
  auto grid = image_grid(batch, {.nrow = 2, .padding = 1, .pad_value = 200});
  ASSERT_EQ(grid.shape(), (strata::Shape{3 * 4 + 1, 2 * 5 + 1, 3}));
  // Naive reference: every pixel either padding or the right source pixel.
  for (int64_t y = 0; y < 13; ++y)
    for (int64_t x = 0; x < 11; ++x)
      for (int64_t k = 0; k < c; ++k) {
        int64_t gy = y - 1, gx = x - 1;
        int64_t img = (gy / 4) * 2 + gx / 5, iy = gy % 4, ix = gx % 5;
        bool pad = gy < 0 || gx < 0 || iy == 3 || ix == 4 || img >= n;
        uint8_t want = pad ? 200 : v[static_cast<std::size_t>(((img * h + iy) * w + ix) * c + k)];
        ASSERT_EQ(grid(y, x, k), want) << y << "," << x << "," << k;
      }
  auto d = temp_dir("png");
  write_png((d / "g.png").string(), grid);
  auto dec = decode_png(read_bytes(d / "g.png"));
  EXPECT_EQ(dec.chunk_types, (std::vector<std::string>{"IHDR", "IDAT", "IEND"}));
  EXPECT_EQ(dec.width, 11u);
  EXPECT_EQ(dec.height, 13u);
  EXPECT_EQ(dec.color_type, 2);
  EXPECT_EQ(dec.pixels, grid.to_vector());
}

TEST(Png, FloatNonContiguousBatchAndGray) {
  // [N,W,H,1] transposed to [N,H,W,1]: a non-contiguous view.
  auto nwhc = strata::arange<float>(0, 2 * 3 * 2).reshape({2, 3, 2, 1}) / 11.0f;
  auto nhwc = nwhc.transpose(1, 2);
  ASSERT_FALSE(nhwc.is_contiguous());
  auto grid = image_grid(nhwc, {.nrow = 8, .padding = 0});
  ASSERT_EQ(grid.shape(), (strata::Shape{2, 6, 1}));
  for (int64_t i = 0; i < 2; ++i)
    for (int64_t y = 0; y < 2; ++y)
      for (int64_t x = 0; x < 3; ++x) {
        float val = std::min(1.0f, static_cast<float>(i * 6 + x * 2 + y) / 11.0f);
        EXPECT_EQ(grid(y, i * 3 + x, 0), static_cast<uint8_t>(std::lround(val * 255.0))) << i << y << x;
      }
  auto d = temp_dir("gray");
  write_png((d / "g.png").string(), grid.reshape({2, 6}));
  auto dec = decode_png(read_bytes(d / "g.png"));
  EXPECT_EQ(dec.color_type, 0);
  EXPECT_EQ(dec.pixels, grid.to_vector());
  // Values outside [0, 1] and NaN are clamped.
  auto odd = strata::tensor<double>({-1.0, 2.0, NAN, 0.5}, {1, 2, 2});
  auto g2 = image_grid(odd, {.padding = 0});
  EXPECT_EQ(g2.to_vector(), (std::vector<uint8_t>{0, 255, 0, 128}));
}

TEST(Png, LargeImageSpansManyBlocksAndChunks) {
  const int64_t h = 700, w = 600;
  std::vector<uint8_t> v(static_cast<std::size_t>(h * w * 3));
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = static_cast<uint8_t>((i * 31) ^ (i >> 9));
  auto img = strata::from_vector(v, {h, w, 3});
  auto bytes = encode_png(img);
  auto dec = decode_png(bytes);
  EXPECT_GT(std::count(dec.chunk_types.begin(), dec.chunk_types.end(), "IDAT"), 1);
  EXPECT_EQ(dec.pixels, v);
}

TEST(Png, RejectsBadShapes) {
  EXPECT_THROW(encode_png(strata::zeros<uint8_t>({2, 2, 5})), strata::ShapeError);
  EXPECT_THROW(encode_png(strata::zeros<uint8_t>({4})), strata::ShapeError);
  EXPECT_THROW(image_grid(strata::zeros<float>({2, 2})), strata::ShapeError);
  EXPECT_THROW(write_png("/nonexistent_dir_strata/x.png", strata::zeros<uint8_t>({2, 2})), strata::IoError);
}

// ---------------------------------------------------------------- gnuplot

bool have_gnuplot() { return std::system("command -v gnuplot >/dev/null 2>&1") == 0; }

TEST(Plot, LossCurvesToPng) {
  if (!have_gnuplot()) GTEST_SKIP() << "gnuplot not installed";
  auto d = temp_dir("plot");
  for (const char* ext : {"jsonl", "csv"}) {
    const std::string m = (d / (std::string("m.") + ext)).string();
    {
      MetricsLogger log(ext == std::string("csv") ? MetricsOptions{.csv = m, .columns = {"loss", "lr"}}
                                                  : MetricsOptions{.jsonl = m});
      for (int s = 0; s < 50; ++s) {
        log.log(s, "train", {{"loss", 1.0 / (1 + s)}, {"lr", 1e-3}});
        if (s % 10 == 0) log.log(s, "eval", {{"loss", 1.2 / (1 + s)}});
      }
    }
    const std::string png = (d / (std::string("loss_") + ext + ".png")).string();
    std::string why;
    ASSERT_TRUE(plot_metrics(m, png, {.keys = {"loss"}, .title = "it's a test", .log_y = true, .width = 320,
                                      .height = 200}, &why))
        << why;
    auto bytes = read_bytes(png);
    ASSERT_GT(bytes.size(), 33u);
    EXPECT_EQ(std::string(bytes.begin() + 1, bytes.begin() + 4), "PNG");
    EXPECT_EQ(be32(&bytes[16]), 320u);  // IHDR width
    EXPECT_EQ(be32(&bytes[20]), 200u);
  }
}

TEST(Plot, PointsWithErrorBarsAndLabelledTicks) {
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0) GTEST_SKIP() << "gnuplot not installed";
  auto d = temp_dir("points");
  const std::string png = (d / "points.png").string();
  std::string why;
  ASSERT_TRUE(plot_points({{.title = "with intervals", .x = {250, 500, 1000}, .y = {42, 50, 80}, .lo = {29, 37, 67},
                            .hi = {56, 63, 89}},
                           {.title = "plain", .x = {250, 1000}, .y = {10, 20}}},
                          png, {.title = "t", .xlabel = "layouts", .ylabel = "%", .log_x = true, .y_min = 0, .y_max = 100,
                           .width = 300, .height = 220},
                          &why))
      << why;
  auto bytes = read_bytes(png);
  ASSERT_GT(bytes.size(), 33u);
  EXPECT_EQ(std::string(bytes.begin() + 1, bytes.begin() + 4), "PNG");
  EXPECT_EQ(be32(&bytes[16]), 300u);
  EXPECT_EQ(be32(&bytes[20]), 220u);
  // Labelled ticks (rows of a table).
  ASSERT_TRUE(plot_points({{.title = "rows", .x = {0, 1}, .y = {0.4, 0.5}, .lo = {0.3, 0.45}, .hi = {0.5, 0.55}}},
                          png, {.lines = false, .xtics = {{0, "full"}, {1, "it's pixel"}}}, &why))
      << why;
  // Malformed series are refused before gnuplot runs.
  EXPECT_FALSE(plot_points({{.title = "bad", .x = {1, 2}, .y = {1}}}, png, {}, &why));
  EXPECT_NE(why.find("bad"), std::string::npos) << why;
  EXPECT_FALSE(plot_points({{.title = "bars", .x = {1, 2}, .y = {1, 2}, .lo = {0}}}, png, {}, &why));
  EXPECT_FALSE(plot_points({}, png, {}, &why));
}

TEST(Plot, MissingGnuplotReturnsFalseWithMessage) {
  auto d = temp_dir("nognuplot");
  const std::string m = (d / "m.jsonl").string();
  { MetricsLogger({.jsonl = m}).log(1, "train", {{"loss", 1.0}}); }
  std::string why;
  EXPECT_FALSE(plot_metrics(m, (d / "x.png").string(), {.gnuplot = "/nonexistent/gnuplot"}, &why));
  EXPECT_NE(why.find("not found"), std::string::npos) << why;
  EXPECT_FALSE(fs::exists(d / "x.png"));
  EXPECT_FALSE(plot_metrics((d / "none.jsonl").string(), (d / "x.png").string(), {}, &why));
  EXPECT_NE(why.find("cannot open"), std::string::npos) << why;
}

// ---------------------------------------------------------------- loader

TEST(Loader, EpochIsAPermutationDeterministicPerSeedAndEpoch) {
  Sampler s(1000, {.batch_size = 10, .seed = 42});
  auto p0 = s.permutation(0);
  auto sorted = p0;
  std::sort(sorted.begin(), sorted.end());
  std::vector<int64_t> iota(1000);
  std::iota(iota.begin(), iota.end(), 0);
  EXPECT_EQ(sorted, iota);
  EXPECT_NE(p0, iota);
  EXPECT_EQ(Sampler(1000, {.batch_size = 3, .seed = 42}).permutation(0), p0);  // batch size does not matter
  EXPECT_NE(s.permutation(1), p0);
  EXPECT_NE(Sampler(1000, {.seed = 43}).permutation(0), p0);
  EXPECT_EQ(s.permutation(5), Sampler(1000, {.seed = 42}).permutation(5));
  EXPECT_EQ(Sampler(10, {.shuffle = false}).permutation(3), std::vector<int64_t>(iota.begin(), iota.begin() + 10));
  // Each position takes every value about equally often over epochs (a biased shuffle would not).
  std::vector<int> first(5, 0);
  Sampler small(5, {.seed = 1});
  for (int e = 0; e < 5000; ++e) ++first[static_cast<std::size_t>(small.permutation(e)[0])];
  for (int c : first) EXPECT_NEAR(c, 1000, 150);
}

TEST(Loader, BatchingAndDropLast) {
  Sampler keep(10, {.batch_size = 3, .shuffle = false});
  EXPECT_EQ(keep.batches_per_epoch(), 4);
  EXPECT_EQ(keep.batch(0, 3), (std::vector<int64_t>{9}));
  Sampler drop(10, {.batch_size = 3, .shuffle = false, .drop_last = true});
  EXPECT_EQ(drop.batches_per_epoch(), 3);
  std::vector<std::vector<int64_t>> got;
  for (int i = 0; i < 4; ++i) got.push_back(drop.next());
  EXPECT_EQ(got, (std::vector<std::vector<int64_t>>{{0, 1, 2}, {3, 4, 5}, {6, 7, 8}, {0, 1, 2}}));
  EXPECT_EQ(drop.state(), (LoaderState{1, 1}));
  EXPECT_THROW(Sampler(2, {.batch_size = 3, .drop_last = true}).next(), strata::ValueError);
  EXPECT_THROW(Sampler(2, {.batch_size = 0}), strata::ValueError);
}

TEST(Loader, ShardsAreDisjointEqualAndCover) {
  for (int64_t n : {100, 103}) {
    const int64_t world = 4;
    std::set<int64_t> seen;
    std::vector<int64_t> all;
    for (int64_t r = 0; r < world; ++r) {
      Sampler s(n, {.batch_size = 8, .seed = 9, .rank = r, .world_size = world});
      auto sh = s.shard(2);
      EXPECT_EQ(static_cast<int64_t>(sh.size()), n / world);
      all.insert(all.end(), sh.begin(), sh.end());
      seen.insert(sh.begin(), sh.end());
      // The rank's batches in order are its shard.
      std::vector<int64_t> cat;
      for (int64_t b = 0; b < s.batches_per_epoch(); ++b) {
        auto bb = s.batch(2, b);
        cat.insert(cat.end(), bb.begin(), bb.end());
      }
      EXPECT_EQ(cat, sh);
    }
    EXPECT_EQ(seen.size(), all.size()) << "shards overlap";
    EXPECT_EQ(static_cast<int64_t>(seen.size()), (n / world) * world);
    if (n % world == 0) {
      EXPECT_EQ(*seen.begin(), 0);
      EXPECT_EQ(*seen.rbegin(), n - 1);
    }
  }
  EXPECT_THROW(Sampler(10, {.rank = 2, .world_size = 2}), strata::ValueError);
}

using Batch = std::vector<int64_t>;

std::vector<Batch> take(Prefetcher<Batch>& p, int k) {
  std::vector<Batch> out;
  for (int i = 0; i < k; ++i) out.push_back(p.next());
  return out;
}

TEST(Loader, PrefetchDepthDoesNotChangeTheOrder) {
  Sampler s(23, {.batch_size = 4, .seed = 5, .rank = 1, .world_size = 2});  // 11 per rank, 3 batches per epoch
  Sampler ref = s;
  std::vector<Batch> want;
  for (int i = 0; i < 20; ++i) want.push_back(ref.next());
  auto make = [](const std::vector<int64_t>& idx) {
    std::this_thread::sleep_for(std::chrono::microseconds(200));
    return idx;
  };
  for (int64_t depth : {0, 1, 4}) {
    Prefetcher<Batch> p(s, make, depth);
    EXPECT_EQ(take(p, 20), want) << "depth " << depth;
    EXPECT_EQ(p.state(), ref.state());
  }
}

TEST(Loader, MakeBatchExceptionReachesTheConsumer) {
  Sampler s(40, {.batch_size = 4, .seed = 3});
  Sampler ref = s;
  std::vector<Batch> want;
  for (int i = 0; i < 6; ++i) want.push_back(ref.next());
  const Batch poison = want[4];
  for (int64_t depth : {0, 4}) {
    Prefetcher<Batch> p(s, [&](const std::vector<int64_t>& idx) {
      if (idx == poison) throw std::runtime_error("bad sample");
      return idx;
    }, depth);
    EXPECT_EQ(take(p, 4), std::vector<Batch>(want.begin(), want.begin() + 4));
    for (int again = 0; again < 2; ++again) {
      try {
        p.next();
        ADD_FAILURE() << "expected the exception, depth " << depth;
      } catch (const std::runtime_error& e) {
        EXPECT_STREQ(e.what(), "bad sample");
      }
    }
    EXPECT_EQ(p.state(), (LoaderState{0, 4}));  // the failed batch was not consumed
  }
}

TEST(Loader, DestructorStopsTheWorker) {
  std::atomic<int> made{0};
  {
    Prefetcher<Batch> p(Sampler(1000, {.batch_size = 1}), [&](const std::vector<int64_t>& idx) {
      ++made;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      return idx;
    }, 3);
    p.next();
  }
  const int after = made.load();
  EXPECT_LE(after, 1 + 3 + 1);  // the one consumed, a full queue, one in flight
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(made.load(), after);  // nothing runs after destruction
}

TEST(Loader, ResumeFromSavedState) {
  Sampler s(30, {.batch_size = 4, .seed = 11});  // 8 batches per epoch
  auto make = [](const std::vector<int64_t>& idx) { return idx; };
  Prefetcher<Batch> full(s, make, 2);
  auto uninterrupted = take(full, 20);

  Prefetcher<Batch> first(s, make, 3);
  auto head = take(first, 11);
  LoaderState saved = first.state();
  EXPECT_EQ(saved, (LoaderState{1, 3}));
  // A new process: a fresh sampler, restored.
  Sampler s2(30, {.batch_size = 4, .seed = 11});
  s2.set_state(saved);
  Prefetcher<Batch> second(s2, make, 1);
  auto tail = take(second, 9);
  head.insert(head.end(), tail.begin(), tail.end());
  EXPECT_EQ(head, uninterrupted);
  // Rewinding the same prefetcher.
  first.set_state({0, 0});
  EXPECT_EQ(take(first, 20), uninterrupted);
  EXPECT_THROW(s2.set_state({0, 9}), strata::ValueError);
}

}  // namespace
