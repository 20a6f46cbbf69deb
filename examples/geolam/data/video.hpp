#pragma once
// Video files (mp4, avi, mov, mkv, webm, ...) decoded with FFmpeg's libraries
// into RGB frames at the model's resolution.
//
//   geolam::VideoReader video("clip.mp4", {.width = 64, .height = 64});
//   strata::Tensor<uint8_t> rgb;                        // [H, W, 3]
//   while (video.next(rgb)) { ... }
//   // or: every 2nd frame, at most 300 kept -> [T, H, W, 3]
//   strata::Tensor<uint8_t> clip = video.read_all(300, 2);
//
// Decoding is strictly sequential, never seeking: real files may have a
// keyframe only every few seconds (imageio's cockatoo.mp4 has 3 in 280 frames),
// so a seek would decode from the previous keyframe anyway, and a single pass
// hands out every frame exactly once, in order. At the end of the file the
// decoder is drained (a NULL packet), so the frames it holds back for B-frame
// reordering or frame threading are not lost.
//
// Geometry, by default: the displayed frame (the container's rotation applied,
// as players do for phone videos) is centre-cropped to the output aspect ratio
// (square for a square model input) and then resized with area averaging. A
// geometry model must not see anisotropically stretched images (the synthetic
// world's camera has square pixels); set center_crop = false to stretch.
// Anamorphic pixels (a sample aspect ratio other than 1) are not corrected.
//
// Colour: YUV is converted to full-range RGB24 with the matrix and range the
// stream declares; an unspecified matrix is taken as BT.709 for HD (height >=
// 720) and BT.601 below, as players do.
//
// Containers: only MP4/MOV (and their 3GP/M4A kin), Matroska/WebM and AVI
// (kAcceptedDemuxers). FFmpeg finds a demuxer for almost any file, text
// included (its tty demuxer renders text as frames); those are refused. The
// container's claims (frame count, duration, rate) are claims: after the
// last frame, container_mismatch() compares them with what was decoded.
//
// Errors are VideoError (an IoError) with a sentence naming the file: missing,
// not a video container, no video stream, no decoder, corrupt. A corrupt packet
// in the middle of a file is skipped and counted (errors()), unless strict; a
// file that yields no frame at all, or 1000 errors in a row, is an error.
//
// Needs FFmpeg (libavformat, libavcodec, libswscale, libavutil): link geolam::video.
#if !defined(GEOLAM_HAVE_VIDEO)
#error "geolam/data/video.hpp needs FFmpeg: link the geolam::video target (GEOLAM_HAVE_VIDEO=1)"
#endif

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/display.h>
#include <libavutil/pixdesc.h>
#include <libswscale/swscale.h>
}

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <deque>
#include <filesystem>
#include <memory>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <strata/ops/tensor_ops.hpp>

namespace geolam {

class VideoError : public strata::IoError {
 public:
  using strata::IoError::IoError;
};

enum class Resize { area, bilinear };

struct VideoReaderOptions {
  int width = 0, height = 0;  // output size; both 0 = the displayed size (no crop, no resize)
  bool center_crop = true;    // crop to the output aspect ratio before resizing (no stretching)
  Resize resize = Resize::area;
  bool autorotate = true;     // apply the container's display rotation (multiples of 90 degrees)
  // Decoder threads. 1 by default: a data loader runs beside a trainer that
  // already uses every core. 0 = FFmpeg's choice (one per core).
  int threads = 1;
  bool strict = false;        // throw at the first corrupt packet instead of skipping it
};

namespace detail {

inline std::string av_error_string(int err) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {};
  if (av_strerror(err, buf, sizeof buf) < 0) return "FFmpeg error " + std::to_string(err);
  return buf;
}

struct FormatCloser {
  void operator()(AVFormatContext* p) const { avformat_close_input(&p); }
};
struct CodecFreer {
  void operator()(AVCodecContext* p) const { avcodec_free_context(&p); }
};
struct SwsFreer {
  void operator()(SwsContext* p) const { sws_freeContext(p); }
};
struct FrameFreer {
  void operator()(AVFrame* p) const { av_frame_free(&p); }
};
struct PacketFreer {
  void operator()(AVPacket* p) const { av_packet_free(&p); }
};

// The clockwise rotation, in {0, 90, 180, 270}, that displays the stream upright
// (the display matrix stores the counterclockwise angle).
inline int display_rotation(const AVStream* stream) {
  const uint8_t* matrix = nullptr;
#if LIBAVCODEC_VERSION_INT >= AV_VERSION_INT(60, 31, 100)
  const AVPacketSideData* sd = av_packet_side_data_get(stream->codecpar->coded_side_data,
                                                       stream->codecpar->nb_coded_side_data, AV_PKT_DATA_DISPLAYMATRIX);
  if (sd != nullptr && sd->size >= 9 * static_cast<int>(sizeof(int32_t))) matrix = sd->data;
#else
  size_t size = 0;
  const uint8_t* sd = av_stream_get_side_data(stream, AV_PKT_DATA_DISPLAYMATRIX, &size);
  if (sd != nullptr && size >= 9 * sizeof(int32_t)) matrix = sd;
#endif
  if (matrix == nullptr) return 0;
  int32_t m[9];
  std::memcpy(m, matrix, sizeof m);  // side data need not be aligned for int32_t
  const double ccw = av_display_rotation_get(m);
  if (!std::isfinite(ccw)) return 0;
  const long quarter = std::lround(-ccw / 90.0);
  return static_cast<int>(((quarter % 4) + 4) % 4) * 90;
}

// The full-range twin of a deprecated "J" pixel format (swscale warns on them).
inline AVPixelFormat unjpeg(AVPixelFormat f, bool* full_range) {
  switch (f) {
    case AV_PIX_FMT_YUVJ420P: *full_range = true; return AV_PIX_FMT_YUV420P;
    case AV_PIX_FMT_YUVJ422P: *full_range = true; return AV_PIX_FMT_YUV422P;
    case AV_PIX_FMT_YUVJ444P: *full_range = true; return AV_PIX_FMT_YUV444P;
    case AV_PIX_FMT_YUVJ440P: *full_range = true; return AV_PIX_FMT_YUV440P;
    case AV_PIX_FMT_YUVJ411P: *full_range = true; return AV_PIX_FMT_YUV411P;
    default: return f;
  }
}

inline int sws_colorspace(AVColorSpace cs, int height) {
  switch (cs) {
    case AVCOL_SPC_BT709: return SWS_CS_ITU709;
    case AVCOL_SPC_FCC: return SWS_CS_FCC;
    case AVCOL_SPC_SMPTE240M: return SWS_CS_SMPTE240M;
    case AVCOL_SPC_BT470BG:
    case AVCOL_SPC_SMPTE170M: return SWS_CS_ITU601;
    case AVCOL_SPC_BT2020_NCL:
    case AVCOL_SPC_BT2020_CL: return SWS_CS_BT2020;
    default: return height >= 720 ? SWS_CS_ITU709 : SWS_CS_ITU601;
  }
}

// src: [h, w, 3] -> dst: rotated clockwise by `degrees` (90: [w, h, 3]).
inline void rotate_rgb(const uint8_t* src, int h, int w, int degrees, uint8_t* dst) {
  const int dw = degrees == 180 ? w : h;  // width of the rotated image
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int ty = 0, tx = 0;  // where src(y, x) lands
      if (degrees == 90) {
        ty = x, tx = h - 1 - y;
      } else if (degrees == 180) {
        ty = h - 1 - y, tx = w - 1 - x;
      } else {
        ty = w - 1 - x, tx = y;
      }
      std::memcpy(dst + (static_cast<std::ptrdiff_t>(ty) * dw + tx) * 3,
                  src + (static_cast<std::ptrdiff_t>(y) * w + x) * 3, 3);
    }
}

}  // namespace detail

// FFmpeg's names of the demuxers VideoReader accepts.
inline constexpr const char* kAcceptedDemuxers[] = {"mov,mp4,m4a,3gp,3g2,mj2", "matroska,webm", "avi"};

// How far decoded frames may stray from the container's claims before
// container_mismatch() reports it: 5 %, and at least 2 frames.
inline constexpr double kContainerTolerance = 0.05;

// max(1, round(source / target)): keep every n-th frame to come near target_fps.
// target_fps <= 0 or an unknown source rate (0) keep every frame.
inline int64_t frame_step_for_fps(double source_fps, double target_fps) {
  if (!(source_fps > 0) || !(target_fps > 0)) return 1;
  return std::max<int64_t>(1, std::llround(source_fps / target_fps));
}

class VideoReader {
 public:
  VideoReader() = default;
  explicit VideoReader(const std::string& path, const VideoReaderOptions& options = {}) { open(path, options); }

  // Opens `path` (closing any open file) and reads its header. Throws VideoError.
  void open(const std::string& path, const VideoReaderOptions& options = {}) {
    close();
    check_options(options);
    std::error_code ec;
    const auto status = std::filesystem::status(path, ec);
    if (!std::filesystem::exists(status)) fail("video: cannot open '", path, "': no such file");
    if (!std::filesystem::is_regular_file(status)) fail("video: cannot open '", path, "': not a regular file");

    AVFormatContext* raw = nullptr;
    int r = avformat_open_input(&raw, path.c_str(), nullptr, nullptr);
    if (r < 0)
      fail("video: '", path, "' is not a readable video file (FFmpeg: ", detail::av_error_string(r), ")");
    format_.reset(raw);
    r = avformat_find_stream_info(format_.get(), nullptr);
    if (r < 0) fail("video: '", path, "' is corrupt: cannot read its stream headers (FFmpeg: ",
                    detail::av_error_string(r), ")");

    r = av_find_best_stream(format_.get(), AVMEDIA_TYPE_VIDEO, -1, -1, nullptr, 0);
    if (r < 0) fail("video: '", path, "' has no video stream (", stream_summary(), ")");
    stream_index_ = r;
    const char* demuxer = format_->iformat != nullptr ? format_->iformat->name : "unknown";
    bool accepted = false;
    for (const char* name : kAcceptedDemuxers) accepted = accepted || std::strcmp(demuxer, name) == 0;
    if (!accepted)
      fail("video: '", path, "' is not in a video container this reader accepts (FFmpeg reads it as '", demuxer,
           "'; accepted: MP4/MOV, Matroska/WebM, AVI)");
    for (unsigned i = 0; i < format_->nb_streams; ++i)  // the demuxer may then skip the others' data
      if (static_cast<int>(i) != stream_index_) format_->streams[i]->discard = AVDISCARD_ALL;
    AVStream* stream = format_->streams[stream_index_];
    const AVCodecParameters* par = stream->codecpar;
    const AVCodec* codec = avcodec_find_decoder(par->codec_id);
    if (codec == nullptr)
      fail("video: no decoder for codec '", avcodec_get_name(par->codec_id), "' of '", path,
           "' in this FFmpeg build");
    if (par->width <= 0 || par->height <= 0)
      fail("video: '", path, "' is corrupt: its video stream has no frame size");
    codec_.reset(avcodec_alloc_context3(codec));
    if (!codec_) fail("video: out of memory allocating a decoder for '", path, "'");
    r = avcodec_parameters_to_context(codec_.get(), par);
    if (r < 0) fail("video: '", path, "': bad codec parameters (FFmpeg: ", detail::av_error_string(r), ")");
    codec_->pkt_timebase = stream->time_base;  // decoders and best_effort_timestamp read it
    codec_->thread_count = options.threads;     // frame and slice threads, as the codec supports
    r = avcodec_open2(codec_.get(), codec, nullptr);
    if (r < 0) fail("video: cannot open the ", codec->name, " decoder for '", path, "' (FFmpeg: ",
                    detail::av_error_string(r), ")");

    frame_.reset(av_frame_alloc());
    packet_.reset(av_packet_alloc());
    if (!frame_ || !packet_) fail("video: out of memory opening '", path, "'");

    path_ = path;
    options_ = options;
    rotation_ = options.autorotate ? detail::display_rotation(stream) : 0;
    const bool sideways = rotation_ == 90 || rotation_ == 270;
    width_ = sideways ? par->height : par->width;
    height_ = sideways ? par->width : par->height;
    out_width_ = options.width > 0 ? options.width : width_;
    out_height_ = options.height > 0 ? options.height : height_;
    time_base_ = av_q2d(stream->time_base);
    fps_ = rate(stream->avg_frame_rate) > 0 ? rate(stream->avg_frame_rate) : rate(stream->r_frame_rate);
    if (stream->duration != AV_NOPTS_VALUE && stream->duration > 0)
      duration_ = static_cast<double>(stream->duration) * time_base_;
    else if (format_->duration != AV_NOPTS_VALUE && format_->duration > 0)
      duration_ = static_cast<double>(format_->duration) / AV_TIME_BASE;
    if (stream->nb_frames > 0)
      frame_count_ = stream->nb_frames;
    else if (duration_ > 0 && fps_ > 0)
      frame_count_ = std::llround(duration_ * fps_);
    open_ = true;  // only now: a failed open leaves a closed reader
  }

  void close() { *this = VideoReader(); }
  bool is_open() const { return open_; }

  // ---- what the header says
  const std::string& path() const { return path_; }
  int width() const { return width_; }    // displayed size (rotation applied), before crop and resize
  int height() const { return height_; }
  int output_width() const { return out_width_; }
  int output_height() const { return out_height_; }
  int rotation() const { return rotation_; }  // clockwise degrees applied to display the stream upright
  double fps() const { return fps_; }          // avg_frame_rate, else r_frame_rate; 0 = unknown
  double duration() const { return duration_; }  // seconds; 0 = unknown
  // The container's frame count, else duration x fps; 0 = unknown. An estimate:
  // the decoded count may differ (edit lists, dropped or corrupt frames).
  int64_t frame_count_estimate() const { return frame_count_; }
  std::string codec_name() const { return open_ ? avcodec_get_name(codec_->codec_id) : ""; }

  // ---- decoding, in order
  // The next frame as RGB24 at the output size, rgb: [H, W, 3] (a fresh tensor,
  // so frames kept by the caller are never overwritten). false at the end.
  bool next(strata::Tensor<uint8_t>& rgb) {
    if (!decode()) return false;
    strata::Tensor<uint8_t> out(strata::Shape{out_height_, out_width_, 3});
    convert(out.data());
    rgb = out;
    return true;
  }
  // Decodes the next frame without converting it (cheaper). false at the end.
  bool skip() { return decode(); }

  // Frames 0, step, 2 step, ... of what is left, at most max_frames of them
  // (<= 0: all). -> [T, H, W, 3], T = 0 for an exhausted file.
  strata::Tensor<uint8_t> read_all(int64_t max_frames = -1, int64_t frame_step = 1) {
    if (!open_) fail("video: read_all: no file is open");
    if (frame_step < 1) fail("video: read_all: frame_step must be >= 1, got ", frame_step);
    const int64_t frame_bytes = int64_t{out_width_} * out_height_ * 3;
    // The header's count sizes the first buffer, but never beyond 64 MiB: it is
    // a claim of the file, not a fact (the buffer doubles when it runs out).
    const int64_t most = std::max<int64_t>(1, (int64_t{64} << 20) / frame_bytes);
    int64_t capacity = std::clamp<int64_t>(frame_count_ > 0 ? frame_count_ / frame_step + 1 : 64, 1, most);
    if (max_frames > 0) capacity = std::min(capacity, max_frames);
    strata::Tensor<uint8_t> buf(strata::Shape{capacity, out_height_, out_width_, 3});
    int64_t kept = 0;
    while (max_frames <= 0 || kept < max_frames) {
      if (!decode()) break;
      if (kept == capacity) {  // the header's estimate was low: grow by doubling
        strata::Tensor<uint8_t> bigger(strata::Shape{2 * capacity, out_height_, out_width_, 3});
        std::memcpy(bigger.data(), buf.data(), static_cast<std::size_t>(capacity * frame_bytes));
        buf = bigger;
        capacity *= 2;
      }
      convert(buf.data() + kept * frame_bytes);
      ++kept;
      for (int64_t s = 1; s < frame_step; ++s)
        if (!decode()) break;
    }
    if (kept == capacity) return buf;
    strata::Tensor<uint8_t> out(strata::Shape{kept, out_height_, out_width_, 3});
    if (kept > 0) std::memcpy(out.data(), buf.data(), static_cast<std::size_t>(kept * frame_bytes));
    return out;
  }

  int64_t frames_decoded() const { return decoded_; }
  // Whether every frame of the stream has been handed out.
  bool at_end() const { return finished_ && ahead_.empty(); }
  // Decodes up to `frames` frames ahead (kept, and handed out in order by
  // the next calls as if never probed) and returns the rate their timestamps
  // give, 0 when fewer than two carry one: a container's claimed rate can be
  // wrong, and a frame step chosen from it then keeps the wrong frames.
  double probe_fps(int frames = 16) {
    if (!open_) fail("video: probe_fps: no file is open");
    while (static_cast<int>(ahead_.size()) < frames && decode_raw()) {
      ahead_.emplace_back(av_frame_clone(frame_.get()));
      if (!ahead_.back()) fail("video: out of memory probing '", path_, "'");
    }
    double first = -1, last = -1;  // the first and last timestamps ahead, and the frames between them
    int64_t first_index = -1, last_index = -1, index = 0;
    for (const auto& f : ahead_) {
      const double t = seconds_of(f.get());
      if (t >= 0) {
        if (first_index < 0) first = t, first_index = index;
        last = t, last_index = index;
      }
      ++index;
    }
    return last_index > first_index && last > first
               ? static_cast<double>(last_index - first_index) / (last - first)
               : 0.0;
  }
  // The frame rate the decoded frames' timestamps give ((n - 1) / span), 0
  // before two frames with timestamps.
  double measured_fps() const {
    const double span = timestamp_ - first_timestamp_;
    return decoded_ >= 2 && first_timestamp_ >= 0 && span > 0 ? static_cast<double>(decoded_ - 1) / span : 0.0;
  }
  // After the last frame (at_end()): "" when the decoded frames agree with
  // the container's frame count, duration and rate within
  // kContainerTolerance, else a sentence saying what differs.
  std::string container_mismatch() const {
    if (!at_end() || decoded_ == 0) return "";
    auto off = [](double got, double claimed, double floor) {
      return claimed > 0 && std::abs(got - claimed) > std::max(floor, kContainerTolerance * claimed);
    };
    std::string out;
    auto add = [&](const std::string& s) { out += (out.empty() ? "" : "; ") + s; };
    const double n = static_cast<double>(decoded_), rate = measured_fps();
    if (off(n, static_cast<double>(frame_count_), 2.0))
      add(strata::str("the container claims ", frame_count_, " frames, ", decoded_, " were decoded"));
    if (rate > 0) {
      const double seconds = n / rate;  // n frames of 1 / rate each
      if (off(seconds, duration_, 2.0 / rate))
        add(strata::str("the container claims ", duration_, " s, the frames' timestamps span ", seconds, " s"));
      if (off(rate, fps_, 0.0))
        add(strata::str("the container claims ", fps_, " fps, the frames' timestamps give ", rate, " fps"));
    }
    return out;
  }
  // Presentation time of the last decoded frame, seconds (-1 before the first or when unknown).
  double timestamp() const { return timestamp_; }
  // Corrupt packets skipped so far, and FFmpeg's word for the last one.
  int64_t errors() const { return errors_; }
  const std::string& last_error() const { return last_error_; }

 private:
  template <class... Args>
  [[noreturn]] static void fail(Args&&... args) {
    throw VideoError(strata::str(std::forward<Args>(args)...));
  }
  static double rate(AVRational r) { return r.num > 0 && r.den > 0 ? av_q2d(r) : 0.0; }

  static void check_options(const VideoReaderOptions& o) {
    if ((o.width == 0) != (o.height == 0) || o.width < 0 || o.height < 0)
      fail("video: output size must be both positive or both 0 (displayed size), got ", o.width, "x", o.height);
    if (o.threads < 0) fail("video: threads must be >= 0 (0 = FFmpeg's choice), got ", o.threads);
  }

  std::string stream_summary() const {
    if (format_->nb_streams == 0) return "no streams at all";
    std::string s = "streams:";
    for (unsigned i = 0; i < format_->nb_streams; ++i) {
      const char* type = av_get_media_type_string(format_->streams[i]->codecpar->codec_type);
      s += ' ';
      s += type != nullptr ? type : "unknown";
    }
    return s;
  }

  void corrupt(int err, const char* where) {
    ++errors_;
    ++errors_in_a_row_;
    last_error_ = std::string(where) + ": " + detail::av_error_string(err);
    if (options_.strict)
      fail("video: '", path_, "' is corrupt after ", raw_decoded_, " frames (", last_error_, ")");
    // A decoder that keeps failing (or a file of garbage) must end, not spin.
    if (errors_in_a_row_ > kMaxErrorsInARow)
      fail("video: '", path_, "' is corrupt: ", errors_in_a_row_, " errors in a row after ", raw_decoded_,
           " frames (last: ", last_error_, ")");
  }

  // The next frame into frame_: one decoded ahead by probe_fps, else a new
  // one. false at the end of the stream.
  bool decode() {
    if (!open_) fail("video: no file is open");
    if (!ahead_.empty()) {
      av_frame_unref(frame_.get());
      av_frame_move_ref(frame_.get(), ahead_.front().get());
      ahead_.pop_front();
    } else if (!decode_raw()) {
      return false;
    }
    ++decoded_;
    timestamp_ = seconds_of(frame_.get());
    if (decoded_ == 1) first_timestamp_ = timestamp_;
    return true;
  }

  double seconds_of(const AVFrame* f) const {
    const int64_t pts = f->best_effort_timestamp;
    return pts == AV_NOPTS_VALUE ? -1.0 : static_cast<double>(pts) * time_base_;
  }

  // Decodes the next frame of the stream into frame_. false at its end.
  bool decode_raw() {
    while (!finished_) {
      int r = avcodec_receive_frame(codec_.get(), frame_.get());
      if (r == 0) {
        ++raw_decoded_;
        errors_in_a_row_ = 0;
        return true;
      }
      if (r == AVERROR_EOF) {
        finished_ = true;
        break;
      }
      if (r != AVERROR(EAGAIN)) {  // a frame that failed to decode: skip it
        corrupt(r, "decoding");
        if (draining_) {  // a drained decoder that errors has nothing more to give
          finished_ = true;
          break;
        }
        continue;
      }
      if (draining_) {  // EAGAIN after the NULL packet breaks FFmpeg's contract; stop rather than spin
        finished_ = true;
        break;
      }
      r = av_read_frame(format_.get(), packet_.get());
      if (r < 0) {
        if (r != AVERROR_EOF) corrupt(r, "reading");  // a truncated file ends here
        avcodec_send_packet(codec_.get(), nullptr);    // drain the frames the decoder holds back
        draining_ = true;
        continue;
      }
      if (packet_->stream_index == stream_index_ && (packet_->flags & AV_PKT_FLAG_CORRUPT) != 0) {
        corrupt(AVERROR_INVALIDDATA, "reading a damaged or cut packet");  // a half frame is not a frame
      } else if (packet_->stream_index == stream_index_) {
        r = avcodec_send_packet(codec_.get(), packet_.get());
        if (r < 0 && r != AVERROR(EAGAIN)) corrupt(r, "decoding");
      }
      av_packet_unref(packet_.get());
    }
    if (raw_decoded_ == 0 && errors_ > 0)
      fail("video: '", path_, "' is corrupt: no frame could be decoded (", errors_, " errors, last: ",
           last_error_, ")");
    return false;
  }

  // frame_ -> dst [out_height, out_width, 3].
  void convert(uint8_t* dst) {
    AVFrame* f = frame_.get();
    const bool sideways = rotation_ == 90 || rotation_ == 270;
    const int tw = sideways ? out_height_ : out_width_;  // target size before rotation
    const int th = sideways ? out_width_ : out_height_;
    if (options_.center_crop && options_.width > 0) crop_to_aspect(f, tw, th);

    bool full_range = f->color_range == AVCOL_RANGE_JPEG;
    const AVPixelFormat fmt = detail::unjpeg(static_cast<AVPixelFormat>(f->format), &full_range);
    // Set up swscale only when the frame's geometry or colour changes: a fresh
    // context (and its colour tables) per frame would cost more than the scaling.
    const SwsKey key{f->width, f->height, fmt, f->colorspace, full_range};
    if (!sws_ || !(key == sws_key_)) {
      // Exact rounding costs nothing measurable when scaling, but disables the
      // fast unscaled YUV->RGB paths (4-5x slower for yuv420p at the native size).
      const bool scaled = f->width != tw || f->height != th;
      const int flags = (options_.resize == Resize::area ? SWS_AREA : SWS_BILINEAR) | (scaled ? SWS_ACCURATE_RND : 0);
      sws_.reset(sws_getContext(f->width, f->height, fmt, tw, th, AV_PIX_FMT_RGB24, flags, nullptr, nullptr, nullptr));
      if (!sws_)
        fail("video: '", path_, "': cannot convert ", f->width, "x", f->height, " ",
             av_get_pix_fmt_name(fmt) != nullptr ? av_get_pix_fmt_name(fmt) : "unknown", " frames to RGB");
      const AVPixFmtDescriptor* desc = av_pix_fmt_desc_get(fmt);
      if (desc != nullptr && (desc->flags & AV_PIX_FMT_FLAG_RGB) == 0) {
        const int* coefficients = sws_getCoefficients(detail::sws_colorspace(f->colorspace, codec_->height));
        sws_setColorspaceDetails(sws_.get(), coefficients, full_range ? 1 : 0, sws_getCoefficients(SWS_CS_DEFAULT),
                                 1, 0, 1 << 16, 1 << 16);
      }
      sws_key_ = key;
    }

    uint8_t* target = dst;
    if (rotation_ != 0) {
      rotated_.resize(static_cast<std::size_t>(tw) * th * 3);
      target = rotated_.data();
    }
    uint8_t* planes[4] = {target, nullptr, nullptr, nullptr};
    int strides[4] = {tw * 3, 0, 0, 0};
    sws_scale(sws_.get(), f->data, f->linesize, 0, f->height, planes, strides);
    if (rotation_ != 0) detail::rotate_rgb(target, th, tw, rotation_, dst);
  }

  // Centre crop of the (coded) frame to the aspect tw:th, on even offsets so
  // subsampled chroma stays aligned with luma.
  void crop_to_aspect(AVFrame* f, int tw, int th) {
    const int64_t w = f->width, h = f->height;
    int64_t cw = w, ch = h;
    if (w * th > h * tw)
      cw = std::max<int64_t>(1, (h * tw + th / 2) / th);
    else
      ch = std::max<int64_t>(1, (w * th + tw / 2) / tw);
    const int64_t left = (w - cw) / 2 & ~int64_t{1}, top = (h - ch) / 2 & ~int64_t{1};
    if (left == 0 && top == 0 && cw == w && ch == h) return;
    f->crop_left = static_cast<size_t>(left);
    f->crop_right = static_cast<size_t>(w - cw - left);
    f->crop_top = static_cast<size_t>(top);
    f->crop_bottom = static_cast<size_t>(h - ch - top);
    const int r = av_frame_apply_cropping(f, AV_FRAME_CROP_UNALIGNED);
    if (r < 0) fail("video: '", path_, "': cannot crop a frame (FFmpeg: ", detail::av_error_string(r), ")");
  }

  std::unique_ptr<AVFormatContext, detail::FormatCloser> format_;
  std::unique_ptr<AVCodecContext, detail::CodecFreer> codec_;
  struct SwsKey {
    int width = 0, height = 0;
    AVPixelFormat format = AV_PIX_FMT_NONE;
    AVColorSpace colorspace = AVCOL_SPC_UNSPECIFIED;
    bool full_range = false;
    bool operator==(const SwsKey&) const = default;
  };
  std::unique_ptr<SwsContext, detail::SwsFreer> sws_;
  SwsKey sws_key_{};
  std::unique_ptr<AVFrame, detail::FrameFreer> frame_;
  std::unique_ptr<AVPacket, detail::PacketFreer> packet_;
  std::vector<uint8_t> rotated_;  // scratch for a rotated stream

  std::string path_;
  VideoReaderOptions options_{};
  int stream_index_ = -1;
  int width_ = 0, height_ = 0, out_width_ = 0, out_height_ = 0, rotation_ = 0;
  double fps_ = 0, duration_ = 0, time_base_ = 0, timestamp_ = -1, first_timestamp_ = -1;
  static constexpr int64_t kMaxErrorsInARow = 1000;
  int64_t frame_count_ = 0, decoded_ = 0, raw_decoded_ = 0, errors_ = 0, errors_in_a_row_ = 0;
  std::deque<std::unique_ptr<AVFrame, detail::FrameFreer>> ahead_;  // decoded by probe_fps, not yet handed out
  std::string last_error_;
  bool open_ = false, draining_ = false, finished_ = false;
};

}  // namespace geolam
