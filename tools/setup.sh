#!/usr/bin/env bash
# Installs what qshape needs from Debian's archive (only what is missing, so it
# is safe to run twice), then configures and builds into BUILD_DIR.
#   tools/setup.sh [BUILD_DIR] [extra cmake arguments...]
# QSHAPE_BUILD_TARGETS (space-separated) builds only those targets.
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${1:-build}
shift || true

packages=(g++ cmake make pkg-config libeigen3-dev libhdf5-dev libcli11-dev libtomlplusplus-dev
          libgtest-dev libgmock-dev libbenchmark-dev libhwy-dev libmpich-dev mpich ccache
          python3 python3-h5py python3-numpy python3-matplotlib
          python3-dev pybind11-dev python3-pybind11 python3-pytest python3-pandas)
# A fuzzing build (-DQSHAPE_FUZZ=ON, tools/fuzz.sh) needs clang, libFuzzer's runtime and clang's OpenMP.
[[ " $* " == *" -DQSHAPE_FUZZ=ON "* ]] && packages+=(clang-14 libclang-rt-14-dev libomp-14-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  "${sudo_cmd[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

cmake -S . -B "$build_dir" "$@" >/dev/null
targets=()
for target in ${QSHAPE_BUILD_TARGETS:-}; do targets+=(--target "$target"); done
cmake --build "$build_dir" -j "$(nproc)" "${targets[@]}"
