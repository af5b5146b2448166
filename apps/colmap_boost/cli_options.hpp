#pragma once

#include <CLI/CLI.hpp>
#include <string>

// Options several verbs share, each declared once with its check.

// --num_threads: 0 means one per core; negative values are refused and counts above this
// machine's cores are capped there (more threads only slow the run down), with a note.
CLI::Option* add_num_threads_option(CLI::App* cmd, int& num_threads,
                                    const std::string& description = "Threads (0: one per core)");

// A 0/1 switch: accepts 0, 1, true and false; anything else (2, 5, yes) is refused.
CLI::Option* add_boolean_option(CLI::App* cmd, const std::string& name, bool& value,
                                const std::string& description);

// --colmap_path: the COLMAP binary for the verbs that run it (default: $COLMAP_EXE, else colmap
// on PATH); its version is asked at run time and the options it is given are spelled for it.
CLI::Option* add_colmap_path_option(CLI::App* cmd, std::string& colmap_path);
