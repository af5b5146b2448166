#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <string>

// Parses the command line, then runs `run` (when given): CLI11's errors give its message and exit
// code, any other exception one line "error: ..." on stderr and exit status 1.
int run_command_line(CLI::App& app, int argc, char** argv, const std::function<void()>& run = {});

// Options several verbs share, each declared once with its check.

// --num_threads: 0 means one per core; negative values are refused and counts above this
// machine's cores are capped there (more threads only slow the run down), with a note.
CLI::Option* add_num_threads_option(CLI::App* cmd, int& num_threads,
                                    const std::string& description = "Threads (0: one per core)");

// A 0/1 switch: accepts 0, 1, true and false; anything else (2, 5, yes) is refused.
CLI::Option* add_boolean_option(CLI::App* cmd, const std::string& name, bool& value,
                                const std::string& description);

// A switch: --NAME alone turns it on; --NAME=0, =1, =true and =false also work, anything else
// (=7, =yes) is refused.
CLI::Option* add_switch(CLI::App* cmd, const std::string& name, bool& value,
                        const std::string& description);

// --model (required) and --model_config: a registry name, .safetensors, an authors' .pth or a JSON
// configuration; `what_else` names further choices a verb accepts (e.g. "sift, rootsift, ").
void add_model_options(CLI::App* cmd, std::string& model, std::string& model_config,
                       const std::string& what_else = "");

// --backend: the engine (fast, bf16, int8 or reference).
CLI::Option* add_backend_option(CLI::App* cmd, std::string& backend);

// --NAME, and OLD_NAME, its spelling in 0.1.0, which still works in 0.2 with a note on stderr and
// is hidden from --help. `required`: one of the two must be given (checked once parsing is
// complete; a command has at most one such required option).
CLI::Option* add_renamed_option(CLI::App* cmd, const std::string& name, const std::string& old_name,
                                std::string& value, const std::string& description, bool required);

// --colmap_path: the COLMAP binary for the verbs that run it (default: $COLMAP_EXE, else colmap
// on PATH); its version is asked at run time and the options it is given are spelled for it.
CLI::Option* add_colmap_path_option(CLI::App* cmd, std::string& colmap_path);

// --random_seed: seeds the COLMAP stages a verb runs (see ColmapDialect::random_seed_args);
// -1, the default, leaves COLMAP's own seeding.
CLI::Option* add_random_seed_option(CLI::App* cmd, int& random_seed);

// --max_ratio: Lowe's ratio test over the method's own; it must be above 0 (1 or more: no test).
CLI::Option* add_max_ratio_option(CLI::App* cmd, double& max_ratio, const std::string& description);
