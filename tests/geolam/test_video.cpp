// Video input: decoding real and generated files, errors, endpoint sampling,
// and the import into episode files.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <sstream>
#include <set>
#include <string>
#include <vector>

#include "geolam/data/dataset.hpp"
#include "geolam/data/endpoints.hpp"
#include "geolam/data/video.hpp"
#include "geolam/data/video_import.hpp"
#include "video_test_util.hpp"

namespace {

using geolam::VideoError;
using geolam::VideoReader;
using geolam::VideoReaderOptions;
using strata::Shape;
using strata::Tensor;
using video_test::TempDir;

VideoReaderOptions at_size(int w, int h) {
  VideoReaderOptions o;
  o.width = w;
  o.height = h;
  return o;
}

// frames [T, H, W, 3] filled by f(t, y, x, c).
template <class F>
Tensor<uint8_t> make_frames(int64_t t_count, int64_t h, int64_t w, F f) {
  Tensor<uint8_t> out(Shape{t_count, h, w, 3});
  uint8_t* p = out.data();
  for (int64_t t = 0; t < t_count; ++t)
    for (int64_t y = 0; y < h; ++y)
      for (int64_t x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c) *p++ = static_cast<uint8_t>(f(t, y, x, c));
  return out;
}

// frames [T, H, W, 3] of hashed noise: no frame, row or pixel repeats another,
// and ffv1 cannot compress it (a file's frame data dwarfs its header).
Tensor<uint8_t> noise_frames(int64_t t_count, int64_t h, int64_t w) {
  return make_frames(t_count, h, w, [h, w](int64_t t, int64_t y, int64_t x, int c) {
    return static_cast<uint32_t>(((t * h + y) * w + x) * 3 + c) * 2654435761u >> 24;
  });
}

double mean_abs_diff(const Tensor<uint8_t>& a, const Tensor<uint8_t>& b) {
  const auto va = a.contiguous().to_vector(), vb = b.contiguous().to_vector();
  double s = 0;
  for (std::size_t i = 0; i < va.size(); ++i) s += std::abs(static_cast<int>(va[i]) - static_cast<int>(vb[i]));
  return s / static_cast<double>(va.size());
}

double stddev(const Tensor<uint8_t>& a) {
  const auto v = a.contiguous().to_vector();
  double m = 0, q = 0;
  for (uint8_t x : v) m += x;
  m /= static_cast<double>(v.size());
  for (uint8_t x : v) q += (x - m) * (x - m);
  return std::sqrt(q / static_cast<double>(v.size()));
}

// The pixel (y, x) of an RGB frame [H, W, 3].
std::vector<int> pixel(const Tensor<uint8_t>& rgb, int64_t y, int64_t x) {
  return {rgb(y, x, 0), rgb(y, x, 1), rgb(y, x, 2)};
}

void expect_color(const Tensor<uint8_t>& rgb, int64_t y, int64_t x, std::vector<int> want, int tol) {
  const auto got = pixel(rgb, y, x);
  for (int c = 0; c < 3; ++c)
    EXPECT_NEAR(got[static_cast<std::size_t>(c)], want[static_cast<std::size_t>(c)], tol)
        << "pixel (" << y << ", " << x << ") channel " << c;
}

template <class F>
std::string expect_video_error(F f) {
  try {
    f();
  } catch (const VideoError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a VideoError";
  return "";
}

// The dataset folder checks are shared with the synthetic-world generator
// (geolam::stage_dataset_folder) and throw its EpisodeError.
template <class F>
std::string expect_episode_error(F f) {
  try {
    f();
  } catch (const geolam::EpisodeError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected an EpisodeError";
  return "";
}

#define REQUIRE_IMAGEIO_VIDEO(var, name)                                                            \
  const auto var##_found = video_test::imageio_video(name);                                         \
  if (!var##_found) GTEST_SKIP() << name << " not found: install python3-imageio to run this test"; \
  const std::string var = *var##_found

// ---------------------------------------------------------------- real clips

TEST(VideoReader, CockatooHeaderAgreesWithTheMp4Boxes) {
  REQUIRE_IMAGEIO_VIDEO(path, "cockatoo.mp4");
  const auto tracks = video_test::mp4_video_tracks(path);
  ASSERT_EQ(tracks.size(), 1u);
  VideoReader r(path, at_size(64, 64));
  EXPECT_EQ(r.codec_name(), "h264");
  EXPECT_EQ(r.width(), 1280);
  EXPECT_EQ(r.height(), 720);
  EXPECT_EQ(r.output_width(), 64);
  EXPECT_EQ(r.frame_count_estimate(), tracks[0].samples);
  EXPECT_NEAR(r.fps(), tracks[0].fps(), 1e-6);
  EXPECT_NEAR(r.duration(), static_cast<double>(tracks[0].duration) / tracks[0].timescale, 1e-3);
  EXPECT_GT(tracks[0].samples, 200);  // 280: a clip, not a still
}

TEST(VideoReader, RealshortDecodesEveryFrameTheHeaderLists) {
  REQUIRE_IMAGEIO_VIDEO(path, "realshort.mp4");
  const auto tracks = video_test::mp4_video_tracks(path);
  ASSERT_EQ(tracks.size(), 1u);
  VideoReader r(path, at_size(32, 32));
  EXPECT_NEAR(r.fps(), tracks[0].fps(), 1e-6);
  Tensor<uint8_t> rgb;
  double last_ts = -1;
  int64_t n = 0;
  while (r.next(rgb)) {
    ASSERT_EQ(rgb.shape(), Shape({32, 32, 3}));
    EXPECT_GT(r.timestamp(), last_ts) << "frame " << n << " is out of presentation order";
    last_ts = r.timestamp();
    ++n;
  }
  EXPECT_EQ(n, tracks[0].samples);
  EXPECT_EQ(r.frames_decoded(), n);
  EXPECT_EQ(r.errors(), 0);
  EXPECT_NEAR(last_ts, static_cast<double>(n - 1) / r.fps(), 0.5 / r.fps());
  EXPECT_FALSE(r.next(rgb));  // stays at the end
}

TEST(VideoReader, CockatooFramesHaveContentAndMoveSlowly) {
  // A handheld clip: consecutive frames at 20 fps differ by ~10 grey levels on
  // average (up to ~20 in the first frames), frames half a second apart by ~27.
  REQUIRE_IMAGEIO_VIDEO(path, "cockatoo.mp4");
  VideoReader r(path, at_size(64, 64));
  const Tensor<uint8_t> clip = r.read_all(12);
  ASSERT_EQ(clip.shape(), Shape({12, 64, 64, 3}));
  for (int64_t t = 0; t < 12; ++t) EXPECT_GT(stddev(clip.select(0, t)), 20.0) << "frame " << t << " is flat";
  double consecutive = 0;
  for (int64_t t = 0; t + 1 < 12; ++t) {
    const double d = mean_abs_diff(clip.select(0, t), clip.select(0, t + 1));
    EXPECT_GT(d, 0.5) << "frames " << t << " and " << t + 1 << " are the same";
    EXPECT_LT(d, 40.0) << "frames " << t << " and " << t + 1 << " are unrelated";
    consecutive += d / 11;
  }
  EXPECT_LT(consecutive, 0.6 * mean_abs_diff(clip.select(0, 0), clip.select(0, 11)));
}

TEST(VideoReader, DecodingIsBitwiseRepeatableWhateverTheThreadCount) {
  REQUIRE_IMAGEIO_VIDEO(path, "cockatoo.mp4");
  VideoReaderOptions one = at_size(64, 64), two = one;
  two.threads = 2;
  const Tensor<uint8_t> a = VideoReader(path, one).read_all(10);
  const Tensor<uint8_t> b = VideoReader(path, one).read_all(10);
  const Tensor<uint8_t> c = VideoReader(path, two).read_all(10);
  ASSERT_EQ(a.shape(), Shape({10, 64, 64, 3}));
  EXPECT_EQ(a.to_vector(), b.to_vector());
  EXPECT_EQ(a.to_vector(), c.to_vector());
}

TEST(VideoReader, FrameStepKeepsEveryNthFrame) {
  REQUIRE_IMAGEIO_VIDEO(path, "realshort.mp4");
  const Tensor<uint8_t> all = VideoReader(path, at_size(16, 16)).read_all();
  const Tensor<uint8_t> every3 = VideoReader(path, at_size(16, 16)).read_all(-1, 3);
  ASSERT_EQ(every3.size(0), (all.size(0) + 2) / 3);
  for (int64_t i = 0; i < every3.size(0); ++i)
    EXPECT_EQ(every3.select(0, i).contiguous().to_vector(), all.select(0, 3 * i).contiguous().to_vector()) << i;
  EXPECT_EQ(VideoReader(path, at_size(16, 16)).read_all(5, 3).size(0), 5);
  EXPECT_EQ(geolam::frame_step_for_fps(20.0, 10.0), 2);
  EXPECT_EQ(geolam::frame_step_for_fps(29.97, 10.0), 3);
  EXPECT_EQ(geolam::frame_step_for_fps(8.0, 10.0), 1);
  EXPECT_EQ(geolam::frame_step_for_fps(0.0, 10.0), 1);  // unknown rate: keep every frame
}

// ---------------------------------------------------------------- generated clips

TEST(VideoReader, LosslessVideoRoundTripsExactly) {
  TempDir dir;
  const auto frames = make_frames(7, 24, 40, [](int64_t t, int64_t y, int64_t x, int c) {
    return (37 * t + 11 * y + 5 * x + 83 * c + (x * y) % 7) % 256;
  });
  const std::string path = dir.file("ramp.avi");
  video_test::write_video(path, frames, {.fps = 12});
  VideoReader r(path);
  EXPECT_EQ(r.codec_name(), "ffv1");
  EXPECT_EQ(r.width(), 40);
  EXPECT_EQ(r.height(), 24);
  EXPECT_NEAR(r.fps(), 12.0, 1e-9);
  const Tensor<uint8_t> got = r.read_all();
  ASSERT_EQ(got.shape(), frames.shape());
  EXPECT_EQ(got.to_vector(), frames.to_vector());
}

TEST(VideoReader, CentreCropKeepsTheMiddleAndStretchingKeepsAll) {
  // 64x32: red quarter | green half | blue quarter.
  TempDir dir;
  const auto frames = make_frames(2, 32, 64, [](int64_t, int64_t, int64_t x, int c) {
    const int band = x < 16 ? 0 : (x < 48 ? 1 : 2);
    return c == band ? 220 : 30;
  });
  const std::string path = dir.file("bands.mkv");
  video_test::write_video(path, frames);
  Tensor<uint8_t> rgb;
  VideoReader cropped(path, at_size(16, 16));
  ASSERT_TRUE(cropped.next(rgb));
  ASSERT_EQ(rgb.shape(), Shape({16, 16, 3}));
  for (int64_t y : {0, 8, 15})
    for (int64_t x : {0, 8, 15}) expect_color(rgb, y, x, {30, 220, 30}, 1);

  VideoReaderOptions stretch = at_size(16, 16);
  stretch.center_crop = false;
  VideoReader stretched(path, stretch);
  ASSERT_TRUE(stretched.next(rgb));
  for (int64_t y : {0, 15}) {
    expect_color(rgb, y, 1, {220, 30, 30}, 1);
    expect_color(rgb, y, 8, {30, 220, 30}, 1);
    expect_color(rgb, y, 14, {30, 30, 220}, 1);
  }

  VideoReaderOptions bilinear = at_size(16, 16);
  bilinear.resize = geolam::Resize::bilinear;
  VideoReader smooth(path, bilinear);
  ASSERT_TRUE(smooth.next(rgb));
  expect_color(rgb, 8, 8, {30, 220, 30}, 1);
}

TEST(VideoReader, AppliesTheContainersRotation) {
  // Stored 32 wide x 16 high, red left half and blue right half, to be shown
  // turned 90 degrees clockwise: upright it is 16 x 32, red on top.
  TempDir dir;
  const auto frames = make_frames(3, 16, 32, [](int64_t, int64_t, int64_t x, int c) {
    return (x < 16 ? c == 0 : c == 2) ? 220 : 30;
  });
  const std::string path = dir.file("portrait.mov");
  video_test::write_video(path, frames,
                          {.codec = AV_CODEC_ID_MPEG4, .pix_fmt = AV_PIX_FMT_YUV420P, .fps = 30, .rotation = 90});
  VideoReader r(path);
  EXPECT_EQ(r.rotation(), 90);
  EXPECT_EQ(r.width(), 16);
  EXPECT_EQ(r.height(), 32);
  Tensor<uint8_t> rgb;
  ASSERT_TRUE(r.next(rgb));
  ASSERT_EQ(rgb.shape(), Shape({32, 16, 3}));
  expect_color(rgb, 4, 8, {220, 30, 30}, 12);
  expect_color(rgb, 27, 8, {30, 30, 220}, 12);

  VideoReaderOptions raw;
  raw.autorotate = false;
  VideoReader unrotated(path, raw);
  EXPECT_EQ(unrotated.rotation(), 0);
  ASSERT_TRUE(unrotated.next(rgb));
  ASSERT_EQ(rgb.shape(), Shape({16, 32, 3}));
  expect_color(rgb, 8, 4, {220, 30, 30}, 12);
  expect_color(rgb, 8, 27, {30, 30, 220}, 12);
}

// ---------------------------------------------------------------- errors

TEST(VideoReaderErrors, MissingFile) {
  const std::string msg = expect_video_error([] { VideoReader r("/nonexistent/clip.mp4"); });
  EXPECT_NE(msg.find("/nonexistent/clip.mp4"), std::string::npos) << msg;
  EXPECT_NE(msg.find("no such file"), std::string::npos) << msg;
  TempDir dir;
  EXPECT_NE(expect_video_error([&] { VideoReader r(dir.path().string()); }).find("not a regular file"),
            std::string::npos);
}

TEST(VideoReaderErrors, TextRenamedMp4IsNotAVideo) {
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  const std::string path = dir.file("notes.mp4");
  video_test::write_bytes(path, "These are my notes, not a video.\n");
  const std::string msg = expect_video_error([&] { VideoReader r(path); });
  EXPECT_NE(msg.find("is not a readable video file"), std::string::npos) << msg;
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  video_test::write_bytes(path, "");
  EXPECT_NE(expect_video_error([&] { VideoReader r(path); }).find(path), std::string::npos);
}

// FFmpeg's tty demuxer renders a text file as video frames; a text file is not a video.
TEST(VideoReaderErrors, ATextFileIsRefusedWhateverFFmpegMakesOfIt) {
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  const std::string path = dir.file("notes.txt");
  std::string notes;  // a few kilobytes: FFmpeg opens shorter text as nothing at all
  for (int i = 0; i < 100; ++i) notes += "Line " + std::to_string(i) + " of my notes, which are not a video.\n";
  video_test::write_bytes(path, notes);
  const std::string msg = expect_video_error([&] { VideoReader r(path); });
  EXPECT_NE(msg.find("is not in a video container this reader accepts"), std::string::npos) << msg;
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
}

// The real sample videos agree with their containers; a cut AVI, whose header
// still claims every frame, does not, and says by how much.
TEST(VideoReaderErrors, DecodedFramesAreComparedWithTheContainersClaims) {
  video_test::QuietFFmpeg quiet;
  for (const char* name : {"cockatoo.mp4", "realshort.mp4"}) {
    const auto found = video_test::imageio_video(name);
    if (!found) continue;  // python3-imageio not installed: the AVI half still runs
    VideoReader r(*found, at_size(32, 32));
    EXPECT_EQ(r.container_mismatch(), "") << "nothing to compare before the end";
    while (r.skip()) {
    }
    EXPECT_TRUE(r.at_end());
    EXPECT_EQ(r.container_mismatch(), "") << name;
    EXPECT_NEAR(r.measured_fps(), r.fps(), 0.01 * r.fps()) << name;
  }
  TempDir dir;
  const auto frames = noise_frames(40, 16, 16);
  const std::string full = dir.file("full.avi"), cut = dir.file("cut.avi");
  video_test::write_video(full, frames);
  {
    VideoReader r(full);
    r.read_all();
    EXPECT_EQ(r.container_mismatch(), "") << "a whole file agrees";
  }
  const std::string bytes = video_test::read_bytes(full);
  video_test::write_bytes(cut, bytes.substr(0, bytes.size() / 2));
  VideoReader r(cut);
  r.read_all();
  const std::string m = r.container_mismatch();
  EXPECT_NE(m.find("the container claims 40 frames"), std::string::npos) << m;
  // The same from a real clip: realshort.mp4's frames in an AVI, cut in half.
  if (const auto real = video_test::imageio_video("realshort.mp4")) {
    const Tensor<uint8_t> clip = VideoReader(*real, at_size(64, 64)).read_all();
    const std::string avi = dir.file("realshort.avi"), half = dir.file("realshort_half.avi");
    video_test::write_video(avi, clip);
    const std::string b = video_test::read_bytes(avi);
    video_test::write_bytes(half, b.substr(0, b.size() / 2));
    VideoReader h(half);
    h.read_all();
    EXPECT_NE(h.container_mismatch().find("the container claims " + std::to_string(clip.size(0)) + " frames"),
              std::string::npos)
        << h.container_mismatch();
  }
}

// Probing the rate decodes frames ahead; they are handed out after, as if never probed.
TEST(VideoReader, ProbingTheRateChangesNoFrame) {
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  const auto frames = noise_frames(30, 16, 16);
  const std::string path = dir.file("probe.mkv");
  video_test::write_video(path, frames);  // 12 fps
  VideoReader plain(path), probed(path);
  EXPECT_NEAR(probed.probe_fps(), 12.0, 0.05);  // Matroska stores milliseconds: 83 or 84 ms apart
  EXPECT_EQ(probed.frames_decoded(), 0) << "frames decoded ahead are not handed out yet";
  EXPECT_NEAR(probed.probe_fps(40), 12.0, 0.05) << "probing past the end keeps every frame";
  const Tensor<uint8_t> a = plain.read_all(-1, 2), b = probed.read_all(-1, 2);
  EXPECT_EQ(a.shape(), b.shape());
  EXPECT_EQ(a.to_vector(), b.to_vector());
  EXPECT_EQ(b.size(0), 15);
  EXPECT_TRUE(probed.at_end());
  EXPECT_NEAR(probed.measured_fps(), 12.0, 0.05);
  EXPECT_EQ(probed.container_mismatch(), "");
}

TEST(VideoReaderErrors, AudioOnlyFileHasNoVideoStream) {
  TempDir dir;
  const std::string path = dir.file("sound.mp4");  // a WAV, whatever its name says
  video_test::write_bytes(path, video_test::wav_bytes(800));
  const std::string msg = expect_video_error([&] { VideoReader r(path); });
  EXPECT_NE(msg.find("has no video stream (streams: audio)"), std::string::npos) << msg;
}

TEST(VideoReaderErrors, TruncatedCockatooErrorsClearly) {
  // cockatoo.mp4 keeps its index (moov box) at the end, after the frame data,
  // so any cut loses the index: the file cannot be opened.
  REQUIRE_IMAGEIO_VIDEO(path, "cockatoo.mp4");
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  const std::string bytes = video_test::read_bytes(path);
  for (double keep : {0.5, 0.995}) {
    const std::string cut = dir.file("cut.mp4");
    video_test::write_bytes(cut, bytes.substr(0, static_cast<std::size_t>(keep * static_cast<double>(bytes.size()))));
    const std::string msg = expect_video_error([&] { VideoReader(cut, at_size(64, 64)).read_all(8); });
    EXPECT_NE(msg.find(cut), std::string::npos) << msg;
  }
}

TEST(VideoReaderErrors, TruncatedAviDecodesWhatItCan) {
  // AVI keeps its header in front: a cut file still opens and yields the frames before the cut.
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  const auto frames = noise_frames(10, 48, 48);
  const std::string full = dir.file("full.avi");
  video_test::write_video(full, frames);
  const std::string bytes = video_test::read_bytes(full);
  const std::string cut = dir.file("cut.avi");
  video_test::write_bytes(cut, bytes.substr(0, bytes.size() * 6 / 10));
  VideoReader r(cut);
  const Tensor<uint8_t> got = r.read_all();
  ASSERT_GT(got.size(0), 0);
  ASSERT_LT(got.size(0), 10);
  EXPECT_GE(r.errors(), 1) << "the packet the cut went through must be dropped, not decoded half";
  for (int64_t t = 0; t < got.size(0); ++t)
    EXPECT_EQ(got.select(0, t).contiguous().to_vector(), frames.select(0, t).contiguous().to_vector()) << t;
}

TEST(VideoReaderErrors, CorruptedPacketsAreSkippedOrFailInStrictMode) {
  REQUIRE_IMAGEIO_VIDEO(path, "realshort.mp4");
  video_test::QuietFFmpeg quiet;
  TempDir dir;
  std::string bytes = video_test::read_bytes(path);
  // Scramble 12 kB of frame data (the mdat box spans bytes 24..95300).
  for (std::size_t i = 30000; i < 42000; ++i) bytes[i] = static_cast<char>((i * 2654435761u) >> 13);
  const std::string bad = dir.file("scrambled.mp4");
  video_test::write_bytes(bad, bytes);
  VideoReader lenient(bad, at_size(16, 16));
  const Tensor<uint8_t> got = lenient.read_all();  // must not crash or throw: concealed or skipped
  EXPECT_GT(got.size(0), 0);
  EXPECT_LE(got.size(0), 36);
  if (lenient.errors() > 0) {
    EXPECT_FALSE(lenient.last_error().empty());
    VideoReaderOptions strict = at_size(16, 16);
    strict.strict = true;
    EXPECT_NE(expect_video_error([&] { VideoReader(bad, strict).read_all(); }).find("is corrupt"), std::string::npos);
  }
}

TEST(VideoReaderErrors, BadOptions) {
  VideoReaderOptions o;
  o.width = 64;  // height missing
  EXPECT_NE(expect_video_error([&] { VideoReader r("/nonexistent.mp4", o); }).find("both positive"),
            std::string::npos);
  EXPECT_THROW(VideoReader().read_all(), VideoError);  // nothing open
}

TEST(VideoReaderErrors, TooShortForTheStrides) {
  TempDir dir;
  const std::string path = dir.file("blink.avi");
  video_test::write_video(path, make_frames(4, 8, 8, [](int64_t t, int64_t, int64_t, int) { return 60 * t; }));
  const Tensor<uint8_t> clip = VideoReader(path).read_all();
  ASSERT_EQ(clip.size(0), 4);
  try {
    geolam::sample_endpoint_pairs(clip.size(0), geolam::paper_strides(), 8, 1);
    ADD_FAILURE() << "expected an error";
  } catch (const strata::ValueError& e) {
    EXPECT_STREQ(e.what(), "sample_endpoint_pairs: too short: 4 frames, need at least 6 for stride 5");
  }
}

// ---------------------------------------------------------------- endpoint pairs

TEST(EndpointPairs, AllValidAndFromTheStrideSet) {
  const std::set<int64_t> strides{5, 10, 15, 20};
  for (int64_t n : {6, 11, 21, 40, 300}) {
    for (const auto& p : geolam::sample_endpoint_pairs(n, geolam::paper_strides(), 500, 7)) {
      EXPECT_GE(p.t, 0);
      EXPECT_LT(p.t + p.k, n);
      EXPECT_TRUE(strides.count(p.k)) << p.k;
    }
  }
  for (const auto& p : geolam::sample_endpoint_pairs(12, geolam::paper_strides(), 200, 3)) EXPECT_LE(p.k, 10);
}

TEST(EndpointPairs, SeededAndPrefixStable) {
  const auto a = geolam::sample_endpoint_pairs(100, geolam::paper_strides(), 64, 42);
  const auto b = geolam::sample_endpoint_pairs(100, geolam::paper_strides(), 64, 42);
  const auto c = geolam::sample_endpoint_pairs(100, geolam::paper_strides(), 64, 43);
  const auto longer = geolam::sample_endpoint_pairs(100, geolam::paper_strides(), 200, 42);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  EXPECT_TRUE(std::equal(a.begin(), a.end(), longer.begin()));
}

TEST(EndpointPairs, UniformOverEveryValidPair) {
  // 25 frames: 20 + 15 + 10 + 5 = 50 valid pairs, each expected 100 times in 5000 draws.
  const int64_t n = 25;
  ASSERT_EQ(geolam::count_endpoint_pairs(n), 50);
  std::map<std::pair<int64_t, int64_t>, int> seen;
  for (const auto& p : geolam::sample_endpoint_pairs(n, geolam::paper_strides(), 5000, 11)) ++seen[{p.t, p.k}];
  EXPECT_EQ(seen.size(), 50u);
  double chi2 = 0;
  for (const auto& [pair, count] : seen) chi2 += (count - 100.0) * (count - 100.0) / 100.0;
  EXPECT_LT(chi2, 90.0);  // 49 degrees of freedom: p < 0.001 beyond ~86
}

TEST(EndpointPairs, EnumerationAndErrors) {
  EXPECT_EQ(geolam::count_endpoint_pairs(12), 7 + 2);
  EXPECT_EQ(geolam::endpoint_pair_at(12, geolam::paper_strides(), 0), (geolam::EndpointPair{0, 5}));
  EXPECT_EQ(geolam::endpoint_pair_at(12, geolam::paper_strides(), 6), (geolam::EndpointPair{6, 5}));
  EXPECT_EQ(geolam::endpoint_pair_at(12, geolam::paper_strides(), 8), (geolam::EndpointPair{1, 10}));
  EXPECT_THROW(geolam::endpoint_pair_at(12, geolam::paper_strides(), 9), strata::ValueError);
  EXPECT_THROW(geolam::sample_endpoint_pairs(50, {}, 4, 0), strata::ValueError);
  EXPECT_THROW(geolam::sample_endpoint_pairs(50, {5, 0}, 4, 0), strata::ValueError);
  EXPECT_THROW(geolam::sample_endpoint_pairs(50, {5, 5}, 4, 0), strata::ValueError);
  EXPECT_THROW(geolam::sample_endpoint_pairs(50, geolam::paper_strides(), -1, 0), strata::ValueError);
  EXPECT_TRUE(geolam::sample_endpoint_pairs(6, geolam::paper_strides(), 0, 0).empty());
  try {
    geolam::sample_endpoint_pairs(3, {8, 4}, 1, 0);
    ADD_FAILURE() << "expected an error";
  } catch (const strata::ValueError& e) {
    EXPECT_STREQ(e.what(), "sample_endpoint_pairs: too short: 3 frames, need at least 5 for stride 4");
  }
  EXPECT_EQ(geolam::sample_endpoint_pairs(6, geolam::paper_strides(), 3, 0),
            (std::vector<geolam::EndpointPair>(3, {0, 5})));
}

// ---------------------------------------------------------------- import

TEST(VideoImport, FolderOfVideosBecomesEpisodes) {
  REQUIRE_IMAGEIO_VIDEO(cockatoo, "cockatoo.mp4");
  video_test::QuietFFmpeg quiet;
  TempDir src, out;
  std::filesystem::create_symlink(cockatoo, src.path() / "a_cockatoo.mp4");
  video_test::write_bytes(src.file("b_broken.mp4"), "not a video\n");
  video_test::write_video(src.file("c_blink.avi"), make_frames(4, 8, 8, [](int64_t t, int64_t, int64_t, int) {
                            return 50 * t;
                          }));
  video_test::write_bytes(src.file("notes.txt"), "ignored: not a video extension\n");
  std::filesystem::create_directory(src.path() / "sub");
  std::filesystem::create_symlink(cockatoo, src.path() / "sub" / "d.mp4");  // not searched
  EXPECT_EQ(geolam::find_videos(src.path().string()).size(), 3u);
  EXPECT_EQ(geolam::find_videos(src.path().string(), /*recursive=*/true).size(), 4u);

  geolam::VideoImportOptions opt;
  opt.width = opt.height = 32;
  opt.target_fps = 10;      // cockatoo is 20 fps: every 2nd frame
  opt.max_frames = 20;      // pieces of 8, 8 and 4; the 4 join the second episode
  opt.episode_frames = 8;
  opt.min_frames = 6;
  std::ostringstream log;
  opt.log = &log;
  const std::string dir = (out.path() / "dataset").string();
  const geolam::VideoImportReport r = geolam::import_videos(src.path().string(), dir, opt);

  EXPECT_EQ(r.videos, 3);
  EXPECT_EQ(r.imported, 1);
  EXPECT_EQ(r.frames, 20);
  ASSERT_EQ(r.unreadable.size(), 1u);
  EXPECT_EQ(r.unreadable[0].path, src.file("b_broken.mp4"));
  ASSERT_EQ(r.too_short.size(), 1u);
  EXPECT_EQ(r.too_short[0].path, src.file("c_blink.avi"));
  EXPECT_NE(log.str().find("1 unreadable, 1 too short"), std::string::npos) << log.str();
  EXPECT_NE(log.str().find("b_broken.mp4"), std::string::npos) << log.str();

  const geolam::Dataset data(dir);
  EXPECT_EQ(data.manifest(), r.manifest);
  ASSERT_EQ(data.size(), 2);
  const Tensor<uint8_t> expected = VideoReader(cockatoo, at_size(32, 32)).read_all(20, 2);
  int64_t first = 0;
  for (int64_t i = 0; i < 2; ++i) {
    const geolam::Episode e = data.load(i);
    const int64_t n = i == 0 ? 8 : 12;
    EXPECT_EQ(e.kind, geolam::EpisodeKind::Video);
    ASSERT_EQ(e.frames.shape(), Shape({n, 32, 32, 3}));
    EXPECT_EQ(e.frames.to_vector(), expected.narrow(0, first, n).contiguous().to_vector()) << "episode " << i;
    EXPECT_DOUBLE_EQ(e.fps, 10.0);
    EXPECT_EQ(e.source, std::filesystem::absolute(src.file("a_cockatoo.mp4")).lexically_normal().string());
    EXPECT_EQ(e.config.at("frame_step"), 2);
    EXPECT_EQ(e.config.at("first_frame"), 2 * first);
    EXPECT_DOUBLE_EQ(e.config.at("source_fps").get<double>(), 20.0);
    EXPECT_GT(geolam::count_endpoint_pairs(e.num_frames()), 0);  // stride 5 fits
    first += n;
  }
}

TEST(VideoImport, AVideoThatDisagreesWithItsContainerWarnsOrUnderStrictIsRefused) {
  video_test::QuietFFmpeg quiet;
  TempDir src, out;
  const auto frames = noise_frames(40, 16, 16);
  video_test::write_video(src.file("full.avi"), frames);
  const std::string bytes = video_test::read_bytes(src.file("full.avi"));
  std::filesystem::remove(src.file("full.avi"));
  video_test::write_bytes(src.file("cut.avi"), bytes.substr(0, bytes.size() / 2));
  geolam::VideoImportOptions opt;
  opt.width = opt.height = 16;
  opt.target_fps = 0;
  opt.min_frames = 2;
  std::ostringstream log;
  opt.log = &log;
  const auto r = geolam::import_videos(src.path().string(), out.file("warned"), opt);
  ASSERT_EQ(r.mismatched.size(), 1u);
  EXPECT_NE(r.mismatched[0].reason.find("the container claims 40 frames"), std::string::npos) << r.mismatched[0].reason;
  EXPECT_NE(log.str().find("warning: " + src.file("cut.avi")), std::string::npos) << log.str();
  EXPECT_EQ(r.manifest.episodes.size(), 1u) << "imported with the frames it has";
  opt.strict = true;  // the cut packet refuses it first (strict decoding); either way it names the file
  EXPECT_NE(expect_video_error([&] { geolam::import_videos(src.path().string(), out.file("refused"), opt); })
                .find(src.file("cut.avi")),
            std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(out.file("refused")));
}

TEST(VideoImport, ErrorsAndStrictMode) {
  video_test::QuietFFmpeg quiet;
  TempDir src, out;
  std::ostringstream log;
  geolam::VideoImportOptions opt;
  opt.log = &log;
  EXPECT_NE(expect_video_error([&] { geolam::import_videos(src.path().string(), out.file("d"), opt); })
                .find("no video files"),
            std::string::npos);
  EXPECT_NE(expect_video_error([&] { geolam::import_videos(src.file("missing"), out.file("d"), opt); })
                .find("no such file or folder"),
            std::string::npos);
  video_test::write_bytes(src.file("broken.mov"), "not a video\n");
  video_test::write_bytes(out.file("keep.txt"), "the user's file\n");
  EXPECT_NE(expect_episode_error([&] { geolam::import_videos(src.path().string(), out.path().string(), opt); })
                .find("is not empty"),
            std::string::npos);
  opt.force = true;  // force replaces a dataset, never a folder of other things
  EXPECT_NE(expect_episode_error([&] { geolam::import_videos(src.path().string(), out.path().string(), opt); })
                .find("holds no dataset"),
            std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(out.file("keep.txt")));
  const std::string data = out.file("data");
  opt.strict = true;
  EXPECT_NE(expect_video_error([&] { geolam::import_videos(src.path().string(), data, opt); }).find("broken.mov"),
            std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(data)) << "a failed import leaves no folder";
  opt.strict = false;
  const auto r = geolam::import_videos(src.path().string(), data, opt);
  EXPECT_TRUE(r.manifest.episodes.empty());
  EXPECT_EQ(r.unreadable.size(), 1u);
  EXPECT_TRUE(geolam::read_manifest(data).episodes.empty());
  geolam::import_videos(src.path().string(), data, opt);  // force: the previous dataset is replaced
  std::set<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(out.path())) names.insert(e.path().filename().string());
  EXPECT_EQ(names, (std::set<std::string>{"data", "keep.txt"})) << "nothing staged or set aside is left";
  opt.episode_frames = 5;  // shorter than min_frames
  EXPECT_THROW(geolam::import_videos(src.path().string(), data, opt), strata::ValueError);
}

}  // namespace
