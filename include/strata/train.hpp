#pragma once
/// @file
/// Training-run utilities: the one training loop (train/loop.hpp), data loader, progress bar, metrics logs, plots and
/// image grids, resumable run state and graceful stop on SIGINT/SIGTERM. Not
/// in strata.hpp (threads, files, signals); includes io.hpp.
#include "io.hpp"
#include "train/image.hpp"
#include "train/loader.hpp"
#include "train/loop.hpp"
#include "train/parallel.hpp"
#include "train/metrics.hpp"
#include "train/plot.hpp"
#include "train/progress.hpp"
#include "train/resume.hpp"
#include "train/signals.hpp"
