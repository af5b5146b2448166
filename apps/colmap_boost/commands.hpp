#pragma once

#include <CLI/CLI.hpp>

// Each verb registers its options and its callback on the top-level app.
void add_convert_command(CLI::App& app);
void add_models_command(CLI::App& app);
void add_boost_image_command(CLI::App& app);
void add_bench_command(CLI::App& app);
