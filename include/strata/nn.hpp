#pragma once
/// @file
/// Umbrella header of the nn layer: modules, layers, transformer and DiT blocks.
#include "nn/module.hpp"
#include "nn/init.hpp"
#include "nn/linear.hpp"
#include "nn/embedding.hpp"
#include "nn/norm.hpp"
#include "nn/mlp.hpp"
#include "nn/attention.hpp"
#include "nn/transformer.hpp"
#include "nn/dit.hpp"
#include "nn/pooling.hpp"
#include "nn/posembed.hpp"
