#pragma once

// The whole public API: configurations, input recipes, weights IO and the Booster.
#include "featurebooster/booster.hpp"
#include "featurebooster/config.hpp"
#include "featurebooster/error.hpp"
#include "featurebooster/feature_files.hpp"
#include "featurebooster/geometry.hpp"
#include "featurebooster/types.hpp"
#include "featurebooster/weights.hpp"
