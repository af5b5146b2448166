#!/usr/bin/env bash
# Installs every Debian package the build, the tests and CI need (Debian 12). Run as root.
set -euo pipefail
packages=(
  cmake g++ make pkg-config
  libeigen3-dev libopencv-dev nlohmann-json3-dev libcli11-dev zlib1g-dev
  libsqlite3-dev libgtest-dev
  colmap
  libtorch-dev libopenblas0-pthread
  clang-format clang-tidy
  python3
)
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${packages[@]}"
