#pragma once
/// @file
/// CRC32C (Castagnoli, reflected polynomial 0x82F63B78), the checksum of the
/// files strata writes (safetensors.hpp). With SSE4.2 it runs on the CPU's
/// `crc32` instruction, 8 bytes at a time in three interleaved streams;
/// without it, on slicing-by-8 tables.
/// Both give the same value (tested), which is the one iSCSI, ext4 and
/// Snappy's framing use: crc32c("123456789") == 0xE3069283.
#include <array>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <string_view>

#if defined(__SSE4_2__) && !defined(STRATA_PORTABLE)
#include <nmmintrin.h>
#define STRATA_CRC32C_HARDWARE 1
#endif

namespace strata::io {

namespace detail {

// t[k][b]: the CRC of byte b followed by k zero bytes (the slicing-by-8 tables).
inline const std::array<std::array<uint32_t, 256>, 8>& crc32c_tables() {
  static const auto tables = [] {
    std::array<std::array<uint32_t, 256>, 8> t{};
    for (uint32_t b = 0; b < 256; ++b) {
      uint32_t c = b;
      for (int i = 0; i < 8; ++i) c = (c >> 1) ^ (0x82F63B78u & (0u - (c & 1u)));
      t[0][b] = c;
    }
    for (uint32_t b = 0; b < 256; ++b)
      for (std::size_t k = 1; k < 8; ++k) t[k][b] = (t[k - 1][b] >> 8) ^ t[0][t[k - 1][b] & 0xFFu];
    return t;
  }();
  return tables;
}

// The running register (already inverted) over n bytes, in software.
inline uint32_t crc32c_software(uint32_t crc, const unsigned char* p, std::size_t n) {
  const auto& t = crc32c_tables();
  for (; n >= 8; p += 8, n -= 8) {
    uint32_t lo, hi;
    std::memcpy(&lo, p, 4);  // little-endian, as every machine strata runs on
    std::memcpy(&hi, p + 4, 4);
    lo ^= crc;
    crc = t[7][lo & 0xFF] ^ t[6][(lo >> 8) & 0xFF] ^ t[5][(lo >> 16) & 0xFF] ^ t[4][lo >> 24] ^ t[3][hi & 0xFF] ^
          t[2][(hi >> 8) & 0xFF] ^ t[1][(hi >> 16) & 0xFF] ^ t[0][hi >> 24];
  }
  for (; n > 0; ++p, --n) crc = (crc >> 8) ^ t[0][(crc ^ *p) & 0xFFu];
  return crc;
}

// a(x)·b(x) mod P, both in the register's bit order (bit 31 holds x^0): a
// register times a(x) is the register after a(x)'s worth of zero bytes.
inline uint32_t crc32c_multiply(uint32_t a, uint32_t b) {
  uint32_t product = 0;
  for (uint32_t m = 1u << 31; m != 0; m >>= 1) {
    if (a & m) product ^= b;
    b = (b >> 1) ^ (0x82F63B78u & (0u - (b & 1u)));  // b·x
  }
  return product;
}

// x^(8n) mod P: what n zero bytes do to a register (multiply by it).
inline uint32_t crc32c_zeros(std::size_t n) {
  const auto& t = crc32c_tables();
  uint32_t c = 1u << 31;  // x^0
  for (std::size_t i = 0; i < n; ++i) c = (c >> 8) ^ t[0][c & 0xFFu];
  return c;
}

#ifdef STRATA_CRC32C_HARDWARE
// The crc32 instruction has a latency of 3 cycles and a throughput of 1, so
// one dependency chain runs at a third of its speed. Three streams over
// three adjacent blocks run at full speed; the registers are joined because
// a CRC is linear: R(r, B) = R(0, B) ^ r·x^(8|B|) mod P.
inline uint32_t crc32c_hardware(uint32_t crc, const unsigned char* p, std::size_t n) {
  constexpr std::size_t kBlock = 8192;  // bytes per stream: the two joins cost under 2 % of a block
  static const uint32_t block_zeros = crc32c_zeros(kBlock);
  uint64_t c = crc;
  for (; n >= 3 * kBlock; p += 3 * kBlock, n -= 3 * kBlock) {
    uint64_t c1 = 0, c2 = 0;
    for (std::size_t i = 0; i < kBlock; i += 8) {
      uint64_t v0, v1, v2;
      std::memcpy(&v0, p + i, 8);
      std::memcpy(&v1, p + kBlock + i, 8);
      std::memcpy(&v2, p + 2 * kBlock + i, 8);
      c = _mm_crc32_u64(c, v0);
      c1 = _mm_crc32_u64(c1, v1);
      c2 = _mm_crc32_u64(c2, v2);
    }
    const uint32_t ab = crc32c_multiply(block_zeros, static_cast<uint32_t>(c)) ^ static_cast<uint32_t>(c1);
    c = crc32c_multiply(block_zeros, ab) ^ static_cast<uint32_t>(c2);
  }
  for (; n >= 8; p += 8, n -= 8) {
    uint64_t v;
    std::memcpy(&v, p, 8);
    c = _mm_crc32_u64(c, v);
  }
  auto c32 = static_cast<uint32_t>(c);
  for (; n > 0; ++p, --n) c32 = _mm_crc32_u8(c32, *p);
  return c32;
}
#endif

}  // namespace detail

/// Continues a CRC32C: crc32c(b, crc32c(a)) == crc32c(a + b). Start from 0.
inline uint32_t crc32c(std::span<const std::byte> bytes, uint32_t crc = 0) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
#ifdef STRATA_CRC32C_HARDWARE
  return ~detail::crc32c_hardware(~crc, p, bytes.size());
#else
  return ~detail::crc32c_software(~crc, p, bytes.size());
#endif
}
/// The same over characters.
inline uint32_t crc32c(std::string_view s, uint32_t crc = 0) {
  return crc32c(std::span<const std::byte>(reinterpret_cast<const std::byte*>(s.data()), s.size()), crc);
}

/// The table-driven path whatever the CPU (the tests compare the two).
inline uint32_t crc32c_portable(std::span<const std::byte> bytes, uint32_t crc = 0) {
  return ~detail::crc32c_software(~crc, reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size());
}

/// 8 lowercase hex digits, as the files store a digest.
inline std::string crc32c_hex(uint32_t crc) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string s(8, '0');
  for (int i = 7; i >= 0; --i, crc >>= 4) s[static_cast<std::size_t>(i)] = kDigits[crc & 0xFu];
  return s;
}

}  // namespace strata::io
