#pragma once
/// @file
/// The umbrella header: tensors, autograd, ops, attention, nn modules and
/// optimizers. File I/O and checkpoints (strata/io.hpp), training-run
/// utilities (strata/train.hpp) and the NLopt bridge (strata/optim/nlopt.hpp,
/// component strata::nlopt) are included on their own, so that this header
/// stays cheap to compile.
#include "core/allocator.hpp"
#include "core/dtype.hpp"
#include "core/error.hpp"
#include "core/factories.hpp"
#include "core/generator.hpp"
#include "core/isa.hpp"
#include "core/parallel.hpp"
#include "core/profiler.hpp"
#include "core/shape.hpp"
#include "core/kernels.hpp"
#include "core/tensor.hpp"
#include "autograd/engine.hpp"
#include "autograd/function.hpp"
#include "autograd/grad_mode.hpp"
#include "autograd/print.hpp"
#include "ops/activation.hpp"
#include "ops/autocast.hpp"
#include "ops/dropout.hpp"
#include "ops/elementwise.hpp"
#include "ops/index.hpp"
#include "ops/join.hpp"
#include "ops/linalg.hpp"
#include "ops/loss.hpp"
#include "ops/norm.hpp"
#include "ops/reduce.hpp"
#include "ops/softmax.hpp"
#include "ops/tensor_ops.hpp"
#include "testing/gradcheck.hpp"
#include "attention.hpp"
#include "nn.hpp"
#include "optim.hpp"

// Linking strata::precompiled (STRATA_PRECOMPILED=1): the float and double
// instantiations come compiled from the library.
#if defined(STRATA_PRECOMPILED) && STRATA_PRECOMPILED
#include "precompiled/extern.hpp"
#endif
