// strata's PNG writer (stored deflate blocks, no libpng) decoded by libpng:
// the pixels must come back exactly.
#include <gtest/gtest.h>
#include <png.h>

#include <strata/strata.hpp>
#include <strata/train.hpp>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;

struct Read {
  uint32_t width = 0, height = 0, format = 0;
  std::vector<uint8_t> pixels;
};

// Decodes `path` with libpng's simplified API into `format` (no conversion
// happens when it is the file's own format).
Read read_with_libpng(const std::string& path, uint32_t format) {
  png_image image{};
  image.version = PNG_IMAGE_VERSION;
  EXPECT_NE(png_image_begin_read_from_file(&image, path.c_str()), 0) << image.message;
  Read r;
  r.width = image.width;
  r.height = image.height;
  r.format = image.format;
  image.format = format;
  r.pixels.resize(PNG_IMAGE_SIZE(image));
  EXPECT_NE(png_image_finish_read(&image, nullptr, r.pixels.data(), 0, nullptr), 0) << image.message;
  png_image_free(&image);
  return r;
}

fs::path temp_file(const std::string& name) {
  return fs::temp_directory_path() / ("strata_png_" + std::to_string(::getpid()) + "_" + name);
}

std::vector<uint8_t> pattern(std::size_t n, uint32_t salt) {
  std::vector<uint8_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = static_cast<uint8_t>((i * 2654435761u + salt) >> 13);
  return v;
}

TEST(PngLibpng, RgbRoundTrip) {
  auto v = pattern(17 * 23 * 3, 1);
  auto img = strata::from_vector(v, {17, 23, 3});
  auto path = temp_file("rgb.png");
  strata::train::write_png(path.string(), img);
  auto r = read_with_libpng(path.string(), PNG_FORMAT_RGB);
  EXPECT_EQ(r.width, 23u);
  EXPECT_EQ(r.height, 17u);
  EXPECT_EQ(r.format, static_cast<uint32_t>(PNG_FORMAT_RGB));
  EXPECT_EQ(r.pixels, v);
  fs::remove(path);
}

TEST(PngLibpng, GrayAndRgbaRoundTrip) {
  auto g = pattern(5 * 9, 2);
  auto path = temp_file("gray.png");
  strata::train::write_png(path.string(), strata::from_vector(g, {5, 9}));
  auto r = read_with_libpng(path.string(), PNG_FORMAT_GRAY);
  EXPECT_EQ(r.format, static_cast<uint32_t>(PNG_FORMAT_GRAY));
  EXPECT_EQ(r.pixels, g);

  auto a = pattern(4 * 6 * 4, 3);
  strata::train::write_png(path.string(), strata::from_vector(a, {4, 6, 4}));
  auto ra = read_with_libpng(path.string(), PNG_FORMAT_RGBA);
  EXPECT_EQ(ra.format, static_cast<uint32_t>(PNG_FORMAT_RGBA));
  EXPECT_EQ(ra.pixels, a);
  fs::remove(path);
}

TEST(PngLibpng, LargeImageManyStoredBlocksAndIdatChunks) {
  // 1.26 MB of pixels: 20 stored blocks and two IDAT chunks.
  const int64_t h = 700, w = 600;
  auto v = pattern(static_cast<std::size_t>(h * w * 3), 4);
  auto path = temp_file("large.png");
  strata::train::write_png(path.string(), strata::from_vector(v, {h, w, 3}));
  auto r = read_with_libpng(path.string(), PNG_FORMAT_RGB);
  EXPECT_EQ(r.width, 600u);
  EXPECT_EQ(r.height, 700u);
  EXPECT_EQ(r.pixels, v);
  fs::remove(path);
}

TEST(PngLibpng, ImageGridOfFloatBatch) {
  strata::Generator gen(3);
  auto batch = strata::rand<float>({6, 8, 5, 3}, gen);  // [N,H,W,C] in [0,1)
  auto grid = strata::train::image_grid(batch, {.nrow = 4, .padding = 2, .pad_value = 17});
  ASSERT_EQ(grid.shape(), (strata::Shape{2 * 10 + 2, 4 * 7 + 2, 3}));
  auto path = temp_file("grid.png");
  strata::train::save_image_grid(path.string(), batch, {.nrow = 4, .padding = 2, .pad_value = 17});
  auto r = read_with_libpng(path.string(), PNG_FORMAT_RGB);
  EXPECT_EQ(r.width, 30u);
  EXPECT_EQ(r.height, 22u);
  EXPECT_EQ(r.pixels, grid.to_vector());
  // Spot checks against the batch: image 5 is row 1, column 1.
  const std::size_t gw = 30;
  auto px = [&](std::size_t y, std::size_t x, std::size_t c) { return r.pixels[(y * gw + x) * 3 + c]; };
  EXPECT_EQ(px(0, 0, 0), 17);
  EXPECT_EQ(px(12 + 3, 9 + 4, 2), static_cast<uint8_t>(std::lround(batch(5, 3, 4, 2) * 255.0)));
  fs::remove(path);
}

}  // namespace
