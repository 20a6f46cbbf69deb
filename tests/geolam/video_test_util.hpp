#pragma once
// Helpers for the video tests: the real clips python3-imageio ships, an
// independent reading of an MP4 header (to check what the reader reports
// against), small videos written with FFmpeg's encoders (exact content for
// lossless ones), temporary folders and a quiet FFmpeg log.
extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/display.h>
#include <libavutil/log.h>
#include <libswscale/swscale.h>
}

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <strata/ops/tensor_ops.hpp>

namespace video_test {

namespace fs = std::filesystem;

// A clip from python3-imageio's resources (cockatoo.mp4: 280 frames 1280x720
// h264 at 20 fps, a cockatoo dancing; realshort.mp4: 36 frames 320x240 h264 at
// ~30 fps, a handheld pan over an office plant), or nullopt when the package is absent.
inline std::optional<std::string> imageio_video(const std::string& name) {
  const char* dirs[] = {
      "/usr/lib/python3/dist-packages/imageio/resources/images",        // Debian, Ubuntu
      "/usr/local/lib/python3/dist-packages/imageio/resources/images",  // pip on Debian
      "/usr/share/python3-imageio/resources/images",
  };
  for (const char* d : dirs) {
    fs::path p = fs::path(d) / name;
    if (fs::is_regular_file(p)) return p.string();
  }
  return std::nullopt;
}

// A fresh folder under the system temp dir, removed with everything in it.
class TempDir {
 public:
  TempDir() {
    static std::atomic<int> counter{0};
    path_ = fs::temp_directory_path() /
            ("geolam_video_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

inline void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!f) throw std::runtime_error("cannot write " + path);
}
inline std::string read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

// FFmpeg logs corrupt input on stderr; tests that feed it on purpose silence it.
class QuietFFmpeg {
 public:
  QuietFFmpeg() : previous_(av_log_get_level()) { av_log_set_level(AV_LOG_QUIET); }
  ~QuietFFmpeg() { av_log_set_level(previous_); }
  QuietFFmpeg(const QuietFFmpeg&) = delete;
  QuietFFmpeg& operator=(const QuietFFmpeg&) = delete;

 private:
  int previous_;
};

// ---- what an MP4 header says about its video track, read without FFmpeg
struct Mp4Track {
  int64_t samples = 0;     // stsz sample count = frames
  int64_t timescale = 0;   // mdhd
  int64_t duration = 0;    // mdhd, in timescale units
  double fps() const { return duration > 0 ? static_cast<double>(samples) * timescale / duration : 0.0; }
};

namespace detail {
inline uint64_t be(const std::string& s, std::size_t at, int bytes) {
  if (at + bytes > s.size()) throw std::runtime_error("mp4: box runs past the end of the file");
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v = v << 8 | static_cast<uint8_t>(s[at + i]);
  return v;
}
// Walks the boxes in [begin, end); containers on the path moov/trak/mdia/minf/stbl are entered.
inline void walk(const std::string& s, std::size_t begin, std::size_t end, Mp4Track& cur, std::string& handler,
                 std::vector<Mp4Track>& video) {
  for (std::size_t at = begin; at + 8 <= end;) {
    uint64_t size = be(s, at, 4);
    const std::string type = s.substr(at + 4, 4);
    std::size_t body = at + 8;
    if (size == 1) size = be(s, at + 8, 8), body = at + 16;
    if (size == 0) size = end - at;
    if (size < body - at || at + size > end) throw std::runtime_error("mp4: bad box size for " + type);
    const std::size_t stop = at + size;
    if (type == "trak") {
      Mp4Track track;
      std::string h;
      walk(s, body, stop, track, h, video);
      if (h == "vide") video.push_back(track);
    } else if (type == "moov" || type == "mdia" || type == "minf" || type == "stbl") {
      walk(s, body, stop, cur, handler, video);
    } else if (type == "hdlr") {
      handler = s.substr(body + 8, 4);  // version/flags, pre_defined, then handler_type
    } else if (type == "mdhd") {
      const bool v1 = be(s, body, 1) == 1;
      cur.timescale = static_cast<int64_t>(be(s, body + (v1 ? 20 : 12), 4));
      cur.duration = static_cast<int64_t>(be(s, body + (v1 ? 24 : 16), v1 ? 8 : 4));
    } else if (type == "stsz") {
      cur.samples = static_cast<int64_t>(be(s, body + 8, 4));  // version/flags, sample_size, sample_count
    }
    at = stop;
  }
}
}  // namespace detail

// The video tracks of an MP4/MOV file, from its boxes.
inline std::vector<Mp4Track> mp4_video_tracks(const std::string& path) {
  const std::string s = read_bytes(path);
  std::vector<Mp4Track> video;
  Mp4Track top;
  std::string handler;
  detail::walk(s, 0, s.size(), top, handler, video);
  return video;
}

// ---- writing small videos with FFmpeg's encoders
struct VideoSpec {
  AVCodecID codec = AV_CODEC_ID_FFV1;  // ffv1 + bgr0 is lossless RGB
  AVPixelFormat pix_fmt = AV_PIX_FMT_BGR0;
  int fps = 12;
  int rotation = 0;  // clockwise degrees a player must turn the frames (display matrix)
};

// frames: [T, H, W, 3] u8 -> a video file at `path` (container from the extension).
inline void write_video(const std::string& path, const strata::Tensor<uint8_t>& frames, const VideoSpec& spec = {}) {
  auto need = [&](bool ok, const char* what) {
    if (!ok) throw std::runtime_error(std::string("write_video: ") + what + " for " + path);
  };
  const int t_count = static_cast<int>(frames.size(0)), h = static_cast<int>(frames.size(1)),
            w = static_cast<int>(frames.size(2));
  const strata::Tensor<uint8_t> src = frames.contiguous();
  AVFormatContext* oc = nullptr;
  need(avformat_alloc_output_context2(&oc, nullptr, nullptr, path.c_str()) >= 0, "no container");
  const AVCodec* codec = avcodec_find_encoder(spec.codec);
  need(codec != nullptr, "no encoder");
  AVStream* st = avformat_new_stream(oc, nullptr);
  AVCodecContext* ctx = avcodec_alloc_context3(codec);
  ctx->width = w;
  ctx->height = h;
  ctx->pix_fmt = spec.pix_fmt;
  ctx->time_base = AVRational{1, spec.fps};
  ctx->framerate = AVRational{spec.fps, 1};
  ctx->gop_size = 4;
  if (spec.codec != AV_CODEC_ID_FFV1) {  // near-lossless, so colours can be checked
    ctx->flags |= AV_CODEC_FLAG_QSCALE;
    ctx->global_quality = FF_QP2LAMBDA * 2;
  }
  if (oc->oformat->flags & AVFMT_GLOBALHEADER) ctx->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  need(avcodec_open2(ctx, codec, nullptr) >= 0, "cannot open the encoder");
  need(avcodec_parameters_from_context(st->codecpar, ctx) >= 0, "bad parameters");
  st->time_base = ctx->time_base;
  if (spec.rotation != 0) {
    // av_display_rotation_get reads the counterclockwise angle that displays the
    // frame; FFmpeg's docs have disagreed over the sign _set takes, so check.
    int32_t matrix[9];
    av_display_rotation_set(matrix, spec.rotation);
    if (std::lround(av_display_rotation_get(matrix)) != -spec.rotation) av_display_rotation_set(matrix, -spec.rotation);
#if LIBAVCODEC_VERSION_INT >= AV_VERSION_INT(60, 31, 100)
    AVPacketSideData* sd = av_packet_side_data_new(&st->codecpar->coded_side_data, &st->codecpar->nb_coded_side_data,
                                                   AV_PKT_DATA_DISPLAYMATRIX, sizeof matrix, 0);
    need(sd != nullptr, "no side data");
    std::memcpy(sd->data, matrix, sizeof matrix);
#else
    uint8_t* sd = av_stream_new_side_data(st, AV_PKT_DATA_DISPLAYMATRIX, sizeof matrix);
    need(sd != nullptr, "no side data");
    std::memcpy(sd, matrix, sizeof matrix);
#endif
  }
  need(avio_open(&oc->pb, path.c_str(), AVIO_FLAG_WRITE) >= 0, "cannot create the file");
  need(avformat_write_header(oc, nullptr) >= 0, "cannot write the header");

  SwsContext* sws = sws_getContext(w, h, AV_PIX_FMT_RGB24, w, h, spec.pix_fmt, SWS_POINT, nullptr, nullptr, nullptr);
  AVFrame* frame = av_frame_alloc();
  frame->format = spec.pix_fmt;
  frame->width = w;
  frame->height = h;
  need(av_frame_get_buffer(frame, 0) >= 0, "no frame buffer");
  AVPacket* pkt = av_packet_alloc();
  auto drain = [&] {
    while (avcodec_receive_packet(ctx, pkt) == 0) {
      av_packet_rescale_ts(pkt, ctx->time_base, st->time_base);
      pkt->stream_index = st->index;
      need(av_interleaved_write_frame(oc, pkt) >= 0, "cannot write a packet");
    }
  };
  for (int t = 0; t < t_count; ++t) {
    need(av_frame_make_writable(frame) >= 0, "frame not writable");
    const uint8_t* in[1] = {src.data() + static_cast<std::ptrdiff_t>(t) * h * w * 3};
    const int in_stride[1] = {w * 3};
    sws_scale(sws, in, in_stride, 0, h, frame->data, frame->linesize);
    frame->pts = t;
    need(avcodec_send_frame(ctx, frame) >= 0, "cannot encode a frame");
    drain();
  }
  avcodec_send_frame(ctx, nullptr);
  drain();
  need(av_write_trailer(oc) >= 0, "cannot write the trailer");
  av_packet_free(&pkt);
  av_frame_free(&frame);
  sws_freeContext(sws);
  avcodec_free_context(&ctx);
  avio_closep(&oc->pb);
  avformat_free_context(oc);
}

// A RIFF/WAVE file of `samples` 16-bit mono samples: audio, no video stream.
inline std::string wav_bytes(int samples) {
  auto le = [](uint32_t v, int n) {
    std::string s;
    for (int i = 0; i < n; ++i) s += static_cast<char>(v >> (8 * i) & 0xFF);
    return s;
  };
  const uint32_t data = static_cast<uint32_t>(samples) * 2;
  std::string s = "RIFF" + le(36 + data, 4) + "WAVEfmt " + le(16, 4) + le(1, 2) + le(1, 2) + le(8000, 4) +
                  le(16000, 4) + le(2, 2) + le(16, 2) + "data" + le(data, 4);
  for (int i = 0; i < samples; ++i) s += le(static_cast<uint32_t>((i * 997) & 0xFFFF), 2);
  return s;
}

}  // namespace video_test
