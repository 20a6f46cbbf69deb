#pragma once
/// @file
/// File I/O: safetensors and .npy (read with zero-copy memory maps, write),
/// CRC32C checksums, and crash-safe checkpoints. Not in strata.hpp: it brings nlohmann/json and
/// the file system headers, which the modeling API does not need.
#include "io/checkpoint.hpp"
#include "io/crc32c.hpp"
#include "io/file.hpp"
#include "io/file_dtype.hpp"
#include "io/json_file.hpp"
#include "io/npy.hpp"
#include "io/safetensors.hpp"
#include "io/staged_folder.hpp"
#include "io/temp_file.hpp"
