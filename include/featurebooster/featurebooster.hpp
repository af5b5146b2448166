#pragma once

// Every public header, by module. A module's headers need its CMake target and those before it.
//
// featurebooster::core (Eigen, OpenCV core): boosting features in your own program.
//   core/booster.hpp   Booster: load a model, boost keypoints + descriptors (OpenCV or Eigen)
//   core/config.hpp    ModelConfig and the registry of published models
//   core/recipes.hpp   input recipes: keypoint geometry, SIFT / RootSIFT / bits to network input
//   core/matcher.hpp   nearest-neighbour matching (float L2, Hamming) with ratio / distance tests
//   core/weights.hpp   weights IO: safetensors, the authors' .pth, the model search path
//   core/types.hpp     the row-major Eigen matrices used throughout
//   core/error.hpp     featurebooster::Error, thrown for every bad input
//
// featurebooster::colmap (adds SQLite): COLMAP databases and the ETH benchmark's files.
//   colmap/database.hpp            ColmapDatabase: typed, transactional access to COLMAP 3.8-4.1
//   colmap/steps.hpp               boost, restore and match a whole database (or a shard)
//   colmap/match_shards.hpp        sharded matching: dealing pairs, the shard files
//   colmap/eth_features.hpp        export / import the ETH local-feature benchmark's features
//   colmap/eth_feature_matrix.hpp  that benchmark's matrix files
//   colmap/hloc_files.hpp          export / import hloc's HDF5 features and matches
//
// featurebooster::eval (adds OpenCV calib3d): the evaluation protocols.
//   eval/evaluation.hpp      HPatches MMA, relative-pose AUC, homography and pose estimation
//   eval/multiview.hpp       real correspondences of views with known cameras
//   eval/sfm_evaluation.hpp  reconstructions against ground-truth cameras
//   eval/plots.hpp           PNG plots of the results

#include "featurebooster/colmap/database.hpp"
#include "featurebooster/colmap/eth_feature_matrix.hpp"
#include "featurebooster/colmap/eth_features.hpp"
#include "featurebooster/colmap/hloc_files.hpp"
#include "featurebooster/colmap/match_shards.hpp"
#include "featurebooster/colmap/steps.hpp"
#include "featurebooster/core/booster.hpp"
#include "featurebooster/core/config.hpp"
#include "featurebooster/core/error.hpp"
#include "featurebooster/core/matcher.hpp"
#include "featurebooster/core/recipes.hpp"
#include "featurebooster/core/types.hpp"
#include "featurebooster/core/weights.hpp"
#include "featurebooster/eval/evaluation.hpp"
#include "featurebooster/eval/multiview.hpp"
#include "featurebooster/eval/plots.hpp"
#include "featurebooster/eval/sfm_evaluation.hpp"
