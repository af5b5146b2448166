#!/usr/bin/env bash
# Installs every Debian package the build, the tests and CI need (Debian 12). Run as root.
set -euo pipefail
packages=(
  cmake g++ make pkg-config
  libeigen3-dev libopencv-dev nlohmann-json3-dev libcli11-dev zlib1g-dev
  libsqlite3-dev libgtest-dev
  libhdf5-dev
  colmap
  # What ../shared/colmap-4.1.1/bin/colmap (COLMAP 4.1.1, tested beside Debian's 3.8) runs on.
  libopenimageio2.4 libcholmod3 libspqr2 libcxsparse3 libmetis5 libgoogle-glog0v6
  libboost-program-options1.74.0 libsqlite3-0 libgmp10 libgomp1
  libtorch-dev libopenblas0-pthread
  # A one-machine Slurm cluster for the test of scripts/slurm (tests/slurm, docs/slurm.md).
  slurm-wlm munge
  clang-format clang-tidy
  python3 python3-dev pybind11-dev python3-numpy python3-pytest python3-opencv python3-h5py
)
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${packages[@]}"
