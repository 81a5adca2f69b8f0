#!/usr/bin/env bash
# The quick grid's --jobs 2 speed-up over --jobs 1, next to what this machine
# gives two copies of one run at once (the same code, nothing shared: the most
# any scheduler of ours could reach here), the time the host took from the
# CPUs (steal) in each, and how busy the jobs-2 grid's runs kept its workers.
# Rounds alternate the order of the two.
#
#   bench/jobs_scaling.sh [ROUNDS] [QSHAPE]    (default 3 rounds, build/qshape)
#
# Takes about 5 minutes a round on the 2-core machine; run it with nothing
# else running. How to read it: bench/README.md, "Jobs scaling"; recorded
# results: bench/results/.
set -euo pipefail
rounds=${1:-3}
qshape=$(realpath "${2:-build/qshape}")
grid_file=$(realpath "$(dirname "$0")/../data/experiments/quick.toml")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
export OMP_NUM_THREADS=1

now() { date +%s.%N; }
steal() { awk '/^cpu /{print $9}' /proc/stat; }  # ticks (USER_HZ) summed over the CPUs
ticks=$(getconf CLK_TCK)
cpus=$(nproc)
# Runs a command; prints its wall seconds and the share of the CPUs' time
# the host took meanwhile.
timed() {
  local s0 t0 t1
  s0=$(steal); t0=$(now)
  "$@"
  t1=$(now)
  python3 -c "d = $t1 - $t0; print(f'{d:.2f} {($(steal) - $s0) / $ticks / ($cpus * d):.3f}')"
}

grid() {  # jobs
  "$qshape" experiment "$grid_file" --out "q$1.h5" --jobs "$1" --quiet > /dev/null
}

busy() {  # jobs: the share of the workers' time the grid's runs took
  "$qshape" report "q$1.h5" --compute | sed -n 's/.*workers busy with runs \([0-9.]*%\).*/\1/p'
}

one_run() {  # output file
  "$qshape" train --task pendulum --algo td3 --preset rltools --steps 80000 --seed 0 --out "$1" --quiet > /dev/null
}

copies() {  # how many at once
  local k
  for ((k = 1; k < $1; ++k)); do one_run "copy$k.h5" & done
  one_run copy0.h5
  wait
}

printf '%-6s %-28s %-28s %-9s %-12s %-30s %-30s %-9s %s\n' round "grid jobs 1 (s, steal)" "grid jobs 2 (s, steal)" \
  speed-up "jobs 2 busy" "one TD3 run alone (s, steal)" "two copies at once (s, steal)" scaling "grid / scaling"
results=()
for ((r = 1; r <= rounds; ++r)); do
  if ((r % 2)); then
    g1=$(timed grid 1); g2=$(timed grid 2); c1=$(timed copies 1); c2=$(timed copies 2)
  else
    c2=$(timed copies 2); c1=$(timed copies 1); g2=$(timed grid 2); g1=$(timed grid 1)
  fi
  read -r speedup scaling < <(python3 -c "
g1, g2, c1, c2 = ${g1%% *}, ${g2%% *}, ${c1%% *}, ${c2%% *}
print(f'{g1 / g2:.3f} {2 * c1 / c2:.3f}')")
  ratio=$(python3 -c "print(f'{$speedup / $scaling:.3f}')")
  results+=("$speedup $scaling $ratio")
  printf '%-6s %-28s %-28s %-9s %-12s %-30s %-30s %-9s %s\n' "$r" "$g1" "$g2" "${speedup}x" "$(busy 2)" "$c1" "$c2" \
    "${scaling}x" "$ratio"
done
python3 - "${results[@]}" <<'PY'
import statistics, sys
rows = [tuple(map(float, r.split())) for r in sys.argv[1:]]
med = [statistics.median(col) for col in zip(*rows)]
print(f"median over {len(rows)} rounds: grid speed-up {med[0]:.2f}x, two copies of one run {med[1]:.2f}x, "
      f"grid / copies {med[2]:.2f}")
PY
