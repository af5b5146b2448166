#pragma once

#include <chrono>
#include <iomanip>
#include <iostream>
#include <string>
#include <vector>

// The evaluation commands' console table: a method column, then right-aligned numbers.
struct TableColumn {
  std::string title;
  int width = 8;
  int precision = 3;
};

inline void print_table_header(const std::vector<TableColumn>& columns) {
  std::cout << std::left << std::setw(28) << "method" << std::right;
  for (const auto& c : columns) std::cout << std::setw(c.width) << c.title;
  std::cout << '\n';
}

inline void print_table_row(const std::string& method, const std::vector<TableColumn>& columns,
                            const std::vector<double>& values) {
  std::cout << std::left << std::setw(28) << method << std::right << std::fixed;
  for (std::size_t i = 0; i < columns.size() && i < values.size(); ++i) {
    std::cout << std::setprecision(columns[i].precision) << std::setw(columns[i].width)
              << values[i];
  }
  std::cout << '\n';
}

inline void print_results_written(const std::string& path,
                                  std::chrono::steady_clock::time_point start) {
  std::cout << "results: " << path << " ("
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()
            << " s)\n";
}
