#pragma once
// --precision fp32|bf16, the same option in every GeoLAM trainer: the
// precision of the model's matrix products (strata/ops/autocast.hpp). fp32 by
// default, so a result does not depend on the session's CPU having
// AVX512-BF16 (without it bf16 still runs, through the rounding fallback).
#include <CLI/CLI.hpp>

#include <string>

#include <strata/ops/autocast.hpp>

namespace geolam::cli {

inline CLI::Option* add_precision_option(CLI::App* app, strata::Precision& precision) {
  return app
      ->add_option_function<std::string>(
          "--precision", [&precision](const std::string& s) { precision = strata::parse_precision(s); },
          "Matrix products in fp32, or in bf16 with fp32 accumulation (mixed precision: weights, optimizer state, "
          "norms, softmax and losses stay fp32); recorded in the checkpoints, which resume only in their precision")
      ->check(CLI::IsMember({"fp32", "bf16"}))
      ->default_str("fp32");
}

}  // namespace geolam::cli
