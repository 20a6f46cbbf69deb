#pragma once
/// @file
/// PNG writing without libpng, and image grids of a batch (reconstructions,
/// samples). The encoder stores the pixels uncompressed: a zlib stream of
/// "stored" deflate blocks. The files are larger than libpng's, but the code is
/// a page, needs no library, and any PNG reader decodes it.
///
/// @code
///   strata::train::save_image_grid("recon.png", batch /* [N,H,W,C], float in [0,1] */, {.nrow = 8});
/// @endcode
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <string>
#include <type_traits>
#include <vector>

#include "../core/error.hpp"
#include "../ops/tensor_ops.hpp"

namespace strata::train {

/// CRC-32 (ISO 3309, as PNG uses it); pass the previous value to continue.
inline uint32_t crc32(const uint8_t* data, std::size_t n, uint32_t crc = 0) {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  crc = ~crc;
  for (std::size_t i = 0; i < n; ++i) crc = table[(crc ^ data[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

/// Adler-32 (RFC 1950); pass the previous value to continue.
inline uint32_t adler32(const uint8_t* data, std::size_t n, uint32_t adler = 1) {
  constexpr uint32_t kMod = 65521;
  uint32_t a = adler & 0xFFFF, b = adler >> 16;
  while (n > 0) {
    // 5552 bytes is the most that cannot overflow 32 bits before the modulo.
    std::size_t run = std::min<std::size_t>(n, 5552);
    for (std::size_t i = 0; i < run; ++i) {
      a += data[i];
      b += a;
    }
    a %= kMod;
    b %= kMod;
    data += run;
    n -= run;
  }
  return (b << 16) | a;
}

namespace detail {
inline void put_be32(std::vector<uint8_t>& out, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<uint8_t>(v >> s));
}
inline void png_chunk(std::vector<uint8_t>& out, const char type[4], const uint8_t* data, std::size_t n) {
  put_be32(out, static_cast<uint32_t>(n));
  std::size_t start = out.size();
  out.insert(out.end(), type, type + 4);
  out.insert(out.end(), data, data + n);
  put_be32(out, crc32(out.data() + start, n + 4));
}
// zlib stream of stored deflate blocks (RFC 1950/1951).
inline std::vector<uint8_t> zlib_stored(const std::vector<uint8_t>& raw) {
  std::vector<uint8_t> z;
  z.reserve(raw.size() + raw.size() / 65535 * 5 + 16);
  z.push_back(0x78);  // CMF: deflate, 32K window
  z.push_back(0x01);  // FLG: no dictionary; 0x7801 is a multiple of 31 as the check requires
  std::size_t pos = 0;
  do {
    const std::size_t len = std::min<std::size_t>(raw.size() - pos, 65535);
    const bool last = pos + len == raw.size();
    z.push_back(last ? 1 : 0);  // BFINAL, BTYPE = 00 (stored)
    z.push_back(static_cast<uint8_t>(len));
    z.push_back(static_cast<uint8_t>(len >> 8));
    z.push_back(static_cast<uint8_t>(~len));
    z.push_back(static_cast<uint8_t>(~len >> 8));
    z.insert(z.end(), raw.begin() + static_cast<std::ptrdiff_t>(pos),
             raw.begin() + static_cast<std::ptrdiff_t>(pos + len));
    pos += len;
  } while (pos < raw.size());
  put_be32(z, adler32(raw.data(), raw.size()));
  return z;
}
}  // namespace detail

/// PNG bytes of 8-bit pixels, row-major height x width x channels
/// (1 gray, 2 gray+alpha, 3 RGB, 4 RGBA).
inline std::vector<uint8_t> encode_png(const uint8_t* pixels, int64_t height, int64_t width, int channels) {
  check<ShapeError>(height > 0 && width > 0, "encode_png: image must be non-empty, got ", height, "x", width);
  check<ShapeError>(channels >= 1 && channels <= 4, "encode_png: expected 1 to 4 channels, got ", channels);
  const int64_t row = width * channels;
  // PNG limits each dimension to 2^31-1; the raw size bound keeps allocations sane.
  check<ShapeError>(height < (int64_t{1} << 31) && width < (int64_t{1} << 31) && (row + 1) * height < (int64_t{1} << 40),
                    "encode_png: image of ", height, "x", width, "x", channels, " is too large for PNG");
  static constexpr uint8_t color_type[5] = {0, 0, 4, 2, 6};
  std::vector<uint8_t> out = {137, 'P', 'N', 'G', '\r', '\n', 26, '\n'};
  std::vector<uint8_t> ihdr;
  detail::put_be32(ihdr, static_cast<uint32_t>(width));
  detail::put_be32(ihdr, static_cast<uint32_t>(height));
  ihdr.insert(ihdr.end(), {8, color_type[channels], 0, 0, 0});  // depth, color, deflate, filter set 0, no interlace
  detail::png_chunk(out, "IHDR", ihdr.data(), ihdr.size());

  std::vector<uint8_t> raw;
  raw.reserve(static_cast<std::size_t>((row + 1) * height));
  for (int64_t y = 0; y < height; ++y) {
    raw.push_back(0);  // filter type None
    const uint8_t* p = pixels + y * row;
    raw.insert(raw.end(), p, p + row);
  }
  std::vector<uint8_t> z = detail::zlib_stored(raw);
  // Several IDAT chunks are one stream to the decoder; this keeps each chunk small.
  constexpr std::size_t kChunk = std::size_t{1} << 20;
  for (std::size_t pos = 0; pos < z.size(); pos += kChunk)
    detail::png_chunk(out, "IDAT", z.data() + pos, std::min(kChunk, z.size() - pos));
  detail::png_chunk(out, "IEND", nullptr, 0);
  return out;
}

/// image: [H, W] or [H, W, C] with C in 1..4.
inline std::vector<uint8_t> encode_png(const Tensor<uint8_t>& image) {
  check<ShapeError>(image.ndim() == 2 || image.ndim() == 3, "encode_png: expected an image [H,W] or [H,W,C], got ",
                    image.shape());
  const int channels = image.ndim() == 3 ? static_cast<int>(image.size(2)) : 1;
  check<ShapeError>(channels >= 1 && channels <= 4, "encode_png: expected 1 to 4 channels, got shape ",
                    image.shape());
  Tensor<uint8_t> c = image.contiguous();
  return encode_png(c.data(), c.size(0), c.size(1), channels);
}

inline void write_png(const std::string& path, const Tensor<uint8_t>& image) {
  std::vector<uint8_t> bytes = encode_png(image);
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  check<IoError>(f.is_open(), "write_png: cannot open '", path, "' for writing");
  f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  f.flush();
  check<IoError>(f.good(), "write_png: writing '", path, "' failed");
}

/// uint8 pixels from a float image in [0, 1] (clamped, rounded); uint8 passes through.
template <class T>
Tensor<uint8_t> to_uint8_image(const Tensor<T>& x) {
  if constexpr (std::is_same_v<T, uint8_t>) {
    return x.contiguous();
  } else {
    static_assert(std::is_floating_point_v<T>, "to_uint8_image: expected a uint8 or floating-point tensor");
    Tensor<T> c = x.contiguous();
    Tensor<uint8_t> out(c.shape());
    const T* src = c.data();
    uint8_t* dst = out.data();
    for (int64_t i = 0; i < c.numel(); ++i) {
      double v = static_cast<double>(src[i]);
      v = std::isnan(v) ? 0.0 : std::clamp(v, 0.0, 1.0);
      dst[i] = static_cast<uint8_t>(std::lround(v * 255.0));
    }
    return out;
  }
}

struct GridOptions {
  int64_t nrow = 8;       // images per grid row (as torchvision's make_grid)
  int64_t padding = 2;    // pixels between images and around the grid
  uint8_t pad_value = 0;  // padding colour (every channel)
};

/// batch: [N, H, W, C] (C in 1..4) or [N, H, W]; uint8, or float in [0, 1]
/// -> [rows*(H+p)+p, cols*(W+p)+p, C] uint8 with cols = min(nrow, N).
template <class T>
Tensor<uint8_t> image_grid(const Tensor<T>& batch, const GridOptions& o = {}) {
  check<ShapeError>(batch.ndim() == 3 || batch.ndim() == 4,
                    "image_grid: expected a batch [N,H,W,C] or [N,H,W], got ", batch.shape());
  check<ValueError>(o.nrow > 0 && o.padding >= 0, "image_grid: nrow must be positive and padding >= 0, got nrow=",
                    o.nrow, ", padding=", o.padding);
  const int64_t n = batch.size(0), h = batch.size(1), w = batch.size(2);
  const int64_t c = batch.ndim() == 4 ? batch.size(3) : 1;
  check<ShapeError>(n > 0 && h > 0 && w > 0 && c >= 1 && c <= 4,
                    "image_grid: expected a non-empty batch with 1 to 4 channels, got ", batch.shape());
  Tensor<uint8_t> px = to_uint8_image(batch);
  const int64_t cols = std::min(o.nrow, n), rows = (n + cols - 1) / cols, p = o.padding;
  const int64_t gh = rows * (h + p) + p, gw = cols * (w + p) + p;
  Tensor<uint8_t> grid(Shape{gh, gw, c});
  uint8_t* g = grid.data();
  std::fill(g, g + grid.numel(), o.pad_value);
  const uint8_t* src = px.data();
  for (int64_t i = 0; i < n; ++i) {
    const int64_t top = (i / cols) * (h + p) + p, left = (i % cols) * (w + p) + p;
    for (int64_t y = 0; y < h; ++y)
      std::copy(src + (i * h + y) * w * c, src + (i * h + y + 1) * w * c, g + ((top + y) * gw + left) * c);
  }
  return grid;
}

template <class T>
void save_image_grid(const std::string& path, const Tensor<T>& batch, const GridOptions& o = {}) {
  write_png(path, image_grid(batch, o));
}

}  // namespace strata::train
