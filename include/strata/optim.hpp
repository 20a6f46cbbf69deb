#pragma once
/// @file
/// Optimizers, gradient clipping, schedules and EMA (strata::optim).
#include "optim/optimizer.hpp"
#include "optim/sgd.hpp"
#include "optim/adam.hpp"
#include "optim/clip.hpp"
#include "optim/schedule.hpp"
#include "optim/ema.hpp"
