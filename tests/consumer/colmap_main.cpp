#include <featurebooster/colmap/hloc_files.hpp>
#include <featurebooster/core/error.hpp>
#include <iostream>

// A COLMAP tool: featurebooster::colmap brings SQLite and HDF5 along without finding them itself.
int main() {
  try {
    featurebooster::export_hloc_features("/nonexistent/database.db", "/nonexistent/features.h5");
  } catch (const featurebooster::Error& e) {
    std::cout << "refused as expected: " << e.what() << '\n';
    return 0;
  }
  return 1;
}
