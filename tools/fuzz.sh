#!/usr/bin/env bash
# Builds the libFuzzer targets (tests/fuzz/fuzz_<kind>.cpp) with Debian's
# clang, ASan and UBSan in BUILD_DIR, then runs each for SECONDS, seeded from
# small valid files (tests/fuzz/corpus/, data/) and from what the fuzzers
# found before (tests/fuzz/findings/<kind>/). New inputs go to
# BUILD_DIR/corpus/<kind>/, crashing ones to BUILD_DIR/findings/. Exits 1 if
# any target found one.
#   tools/fuzz.sh [BUILD_DIR] [SECONDS] [KIND...]     (defaults: build-fuzz, 15, every kind)
# QSHAPE_FUZZ_SEED fixes libFuzzer's random seed (default 0: a new one each run).
set -euo pipefail
cd "$(dirname "$0")/.."
build_dir=${1:-build-fuzz}
seconds=${2:-15}
shift 2 || shift $#
kinds=("$@")
if [ ${#kinds[@]} -eq 0 ]; then
  for source in tests/fuzz/fuzz_*.cpp; do
    name=$(basename "$source" .cpp)
    kinds+=("${name#fuzz_}")
  done
fi

# Debug: assertions on (toml++'s and Eigen's among them); -O1 -g1 for speed and file:line traces.
CC=clang-14 CXX=clang++-14 tools/setup.sh "$build_dir" -DQSHAPE_FUZZ=ON -DCMAKE_BUILD_TYPE=Debug \
  "-DCMAKE_CXX_FLAGS_DEBUG=-O1 -g1" -DQSHAPE_TESTS=OFF -DQSHAPE_BENCH=OFF -DQSHAPE_PYTHON=OFF -DQSHAPE_MPI=OFF

# The first frame of a report's stack that is neither the sanitizers', libFuzzer's nor libc's.
first_frame() {
  grep -E '^ +#[0-9]+ 0x' "$1" | grep -vE 'sanitizer|fuzzer::|libc\.so|__interceptor|in (malloc|calloc|realloc|raise|abort)|__assert' |
    head -1
}

mkdir -p "$build_dir/findings"
failed=()
for kind in "${kinds[@]}"; do
  corpus="$build_dir/corpus/$kind"
  mkdir -p "$corpus"
  case $kind in
    grid) seeds=(data/experiments) ;;
    task) seeds=(data/tasks) ;;
    settings) seeds=(data/presets) ;;
    replay_file) seeds=(tests/fuzz/corpus/run_file) ;;  # run files saved with --save-replay
    *) seeds=(tests/fuzz/corpus/"$kind") ;;
  esac
  [ -d tests/fuzz/findings/"$kind" ] && seeds+=(tests/fuzz/findings/"$kind")
  log="$build_dir/fuzz_$kind.log"
  # Our readers refuse sizes claimed above 1 GB (fuzz_input.hpp); HDF5's own
  # allocations, which a damaged file can make huge, get room up to 16 GB
  # of address space, while the resident memory stays below 2 GB.
  if ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 LSAN_OPTIONS=suppressions=tests/fuzz/lsan.supp \
     "$build_dir/tests/fuzz/fuzz_$kind" -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=16384 \
       -timeout=10 -seed="${QSHAPE_FUZZ_SEED:-0}" -print_final_stats=1 -artifact_prefix="$build_dir/findings/$kind-" "$corpus" "${seeds[@]}" >"$log" 2>&1; then
    status=clean
  elif first_frame "$log" | grep -q libhdf5; then
    status="found a fault inside HDF5 (not instrumented; tests/fuzz/hdf5/; log: $log)"
  else
    status="FOUND $(ls "$build_dir/findings" | grep -c "^$kind-" || true) (log: $log)"
    failed+=("$kind")
  fi
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  echo "fuzz $kind: ${seconds} s, ${runs:-?} inputs, corpus $(ls "$corpus" | wc -l) entries: $status"
done
[ ${#failed[@]} -eq 0 ] || { echo "fuzz: findings in ${failed[*]}; see $build_dir/findings/"; exit 1; }
