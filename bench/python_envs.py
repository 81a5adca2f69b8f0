#!/usr/bin/env python3
"""Env-steps/s of qshape.make_vec next to the C++ figure of `qshape bench envs`, measured in the same run.

    PYTHONPATH=build/python /usr/bin/python3 bench/python_envs.py [--cli build/qshape] [--json FILE]

Python: VecEnv.step(actions) of float batches on one thread (threads=1),
the actions drawn beforehand (a cycle of 16 arrays), the final_obs info
included, once with copy=True (new obs, reward and flag arrays at every
step) and once with copy=False (views of the batch's columns). Each
repetition times as many steps as last at least --seconds; the median of
--repetitions is reported.
C++: `qshape bench envs --json` (the batch's step with its uniform random
policy fill, float, 1 thread), run first in the same invocation.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np

import qshape

BATCHES = [1, 16, 4096, 65536]
ENVS = ["acrobot", "pendulum"]
COPIES = [True, False]


def python_rate(task, n, copy, seconds, repetitions):
    env = qshape.make_vec(task, n, seed=0, precision="float", threads=1, copy=copy)
    env.reset()
    rng = np.random.default_rng(0)
    if env.single_action_space["type"] == "Discrete":
        actions = [rng.integers(0, env.single_action_space["n"], n) for _ in range(16)]
    else:
        actions = [rng.uniform(-2, 2, n).astype(np.float32) for _ in range(16)]

    def timed(steps):
        start = time.perf_counter()
        for t in range(steps):
            env.step(actions[t % 16])
        return time.perf_counter() - start

    steps = 1
    while timed(steps) < seconds:
        steps *= 2
    return statistics.median(n * steps / timed(steps) for _ in range(repetitions))


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main():
    default_cli = pathlib.Path(qshape.__file__).resolve().parents[2] / "qshape"
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cli", default=str(default_cli), help=f"the qshape program (default {default_cli})")
    parser.add_argument("--seconds", type=float, default=0.05, help="least time of a repetition (default 0.05)")
    parser.add_argument("--repetitions", type=int, default=5, help="timed repetitions, median reported (default 5)")
    parser.add_argument("--json", help="also write the table as JSON")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "envs.json")
        subprocess.run([args.cli, "bench", "envs", "--json", out, "--repetitions", str(args.repetitions)],
                       check=True, stdout=subprocess.DEVNULL)
        with open(out) as f:
            cxx = {(r["env"], r["batch"]): r["median_steps_per_second"] for r in json.load(f)["results"]
                   if r["precision"] == "float" and r["threads"] == 1}
    rows = []
    for task in ENVS:
        for n in BATCHES:
            for copy in COPIES:
                rows.append({"env": task, "batch": n, "copy": copy,
                             "python_steps_per_second": python_rate(task, n, copy, args.seconds, args.repetitions),
                             "cxx_steps_per_second": cxx[(task, n)]})
    print(f"{cpu_model()}; float, 1 thread; env-steps/s (median of {args.repetitions})")
    print(f"{'env':<9} {'batch':>6} {'copy':>5} {'python':>12} {'C++':>12} {'python/C++':>11}")
    for r in rows:
        r["ratio"] = r["python_steps_per_second"] / r["cxx_steps_per_second"]
        print(f"{r['env']:<9} {r['batch']:>6} {str(r['copy']):>5} {r['python_steps_per_second']:>12.4g} "
              f"{r['cxx_steps_per_second']:>12.4g} {r['ratio']:>11.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cpu": cpu_model(), "results": rows}, f, indent=2)


if __name__ == "__main__":
    main()
