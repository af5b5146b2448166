#pragma once
// The training loop: data, start, optimiser steps, validation and checkpoints of one run.
#include "train_options.hpp"

namespace featurebooster::train {

// Trains (or, with --validate_only, validates) as `o` asks; resumes from WORK when asked.
void train(const TrainOptions& o);

}  // namespace featurebooster::train
