#!/usr/bin/env bash
# ctest's install tests (tests/CMakeLists.txt), on a built tree:
#   test_install.sh setup BUILD_DIR WORK      cmake --install into WORK/staging, then move it to WORK/moved
#   test_install.sh train WORK                the moved program trains with a preset only the moved data has
#   test_install.sh consumer WORK SOURCE      a find_package(qshape) project built and run against WORK/moved
set -euo pipefail
step=$1
fail() { echo "test_install: $*" >&2; exit 1; }

case "$step" in
  setup)
    build=$2 work=$3
    rm -rf "$work" && mkdir -p "$work"
    cmake --install "$build" --prefix "$work/staging" >"$work/install.log" || fail "cmake --install failed: $(cat "$work/install.log")"
    mv "$work/staging" "$work/moved"
    ;;
  train)
    work=$2 prefix=$2/moved
    unset QSHAPE_DATA_DIR
    [ -x "$prefix/bin/qshape" ] || fail "no $prefix/bin/qshape"
    [ -f "$prefix/share/qshape/tools/plot_results.py" ] || fail "no plotting tools in $prefix/share/qshape/tools"
    # A preset the source tree does not have: found only if the program reads the moved prefix's data.
    cp "$prefix/share/qshape/presets/dqn/zoo.toml" "$prefix/share/qshape/presets/dqn/moved-only.toml"
    cd "$work"
    rm -f moved.h5
    "$prefix/bin/qshape" train --task acrobot --algo dqn --preset moved-only --steps 600 --set learning_starts=200 \
      --set eval_episodes=1 --set 'net_arch=[8]' --out moved.h5 --quiet >train.log 2>&1 || fail "train: $(cat train.log)"
    [ -f moved.h5 ] || fail "train wrote no moved.h5"
    if QSHAPE_DATA_DIR=/nonexistent "$prefix/bin/qshape" train --task acrobot --algo dqn --steps 100 \
        --out never.h5 >missing.log 2>&1; then
      fail "train with QSHAPE_DATA_DIR=/nonexistent succeeded"
    fi
    grep -q "QSHAPE_DATA_DIR '/nonexistent' is not a directory" missing.log || fail "unclear error: $(cat missing.log)"
    site=$(find "$prefix/lib" -path '*-packages/qshape' -type d | head -n 1)
    if [ -n "$site" ]; then
      PYTHONPATH=$(dirname "$site") /usr/bin/python3 -c \
        'import qshape; e = qshape.make_vec("acrobot", 4); assert e.reset().shape == (4, 6)' \
        || fail "the installed Python package does not import from $site"
    fi
    ;;
  consumer)
    work=$2 source=$3
    rm -rf "$work/consumer"
    cmake -S "$source" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$work/moved" -DCMAKE_BUILD_TYPE=Release \
      >"$work/consumer.log" 2>&1 || fail "configure: $(cat "$work/consumer.log")"
    cmake --build "$work/consumer" >>"$work/consumer.log" 2>&1 || fail "build: $(cat "$work/consumer.log")"
    out=$(QSHAPE_DATA_DIR="$work/moved/share/qshape" "$work/consumer/consumer") || fail "consumer failed: $out"
    echo "$out"
    [[ $out == "qshape 0."*": 8 acrobots stepped, obs[0] = "*", zoo preset net_arch[0] = "* ]] || fail "unexpected: $out"
    ;;
  *) fail "unknown step '$step'" ;;
esac
