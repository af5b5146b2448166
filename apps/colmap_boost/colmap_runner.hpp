#pragma once

#include <string>
#include <vector>

// The thin layer that runs the real `colmap` executable (headless), logging its output.
struct ColmapRun {
  std::string executable = "colmap";  // or $COLMAP_EXE
  std::string log_path;               // output of every run is appended here
};

// Runs `colmap verb args...`; throws featurebooster::Error with the log's tail on failure.
// Returns the run's combined output.
std::string run_colmap(const ColmapRun& run, const std::string& verb,
                       const std::vector<std::string>& args);

// Splits "--A.b 1 --C.d x" on whitespace, for options passed through to colmap.
std::vector<std::string> split_args(const std::string& text);

// Geometric verification of the matches already in the database: COLMAP's matches_importer
// with --match_type pairs skips matching for pairs that have matches and verifies them,
// writing two_view_geometries exactly as COLMAP does.
void verify_matches_with_colmap(const ColmapRun& run, const std::string& database_path,
                                const std::vector<std::pair<std::string, std::string>>& pairs,
                                int num_threads, const std::vector<std::string>& extra_args);

// The folder's default log and the colmap executable ($COLMAP_EXE or "colmap").
ColmapRun colmap_run_logging_to(const std::string& log_path);
