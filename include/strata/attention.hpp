#pragma once
/// @file
/// Attention: scaled_dot_product_attention (reference and flash
/// implementations, masks, GQA) and the KV cache.
#include "attention/options.hpp"
#include "attention/sdpa.hpp"
#include "attention/kv_cache.hpp"
