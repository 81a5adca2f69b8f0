#!/usr/bin/env python3
"""Draw the paper's figure 2 from a qshape results file (docs/results_layout.md).

One panel per cell, one line per method with its band: the mean across runs
of each run's moving-averaged training returns, and mean +- sample std
(default, as the paper) or the bootstrap confidence interval (--band ci).
x = episodes (default, as the paper) or environment steps (--x steps).
Reads only the HDF5 file (h5py, numpy, matplotlib with the Agg backend).

Only the target methods are drawn (the "source" group trained on another
task, with another budget); --with-source adds it.

Unless --all-points, only points where all runs that have any value
contribute are drawn: on the episodes axis the curve stops where the first
run runs out of episodes (beyond it the mean is of the survivors only), on
the steps axis it starts once every run has finished an episode.

    tools/plot_results.py results.h5 --out figure.png [--x steps] [--band ci] [--with-source]
"""
import argparse
import math
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FORMAT = "qshape-results"
VERSIONS = (1,)
METHOD_ORDER = ["source", "scratch", "direct", "shaping", "direct+shaping"]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", help="results.h5 written by qshape experiment")
    p.add_argument("--out", default="figure.png", help="PNG to write (default figure.png)")
    p.add_argument("--x", choices=["episodes", "steps"], default="episodes", help="x axis (default episodes)")
    p.add_argument("--band", choices=["std", "ci"], default="std",
                   help="band: mean +- sample std (default) or the bootstrap CI of the mean")
    p.add_argument("--all-points", action="store_true",
                   help="also plot points where only some runs have a value (default: cut them)")
    p.add_argument("--with-source", action="store_true",
                   help="also plot the source runs (method 'source', on the source task)")
    p.add_argument("--dpi", type=int, default=120)
    return p.parse_args(argv)


def check_format(f):
    fmt = f.attrs.get("qshape_format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise SystemExit(f"{f.filename}: not a qshape results file (qshape_format = {fmt!r})")
    version = int(f.attrs.get("qshape_format_version", -1))
    if version not in VERSIONS:
        raise SystemExit(f"{f.filename}: results format version {version}, this script reads {VERSIONS}")
    if "summary" not in f:
        raise SystemExit(f"{f.filename}: no /summary group")


def method_key(name):
    return (METHOD_ORDER.index(name) if name in METHOD_ORDER else len(METHOD_ORDER), name)


def cell_title(name, group):
    a = group.attrs
    if "algo" in a and "source_task" in a and "target_task" in a:
        return f"{str(a['algo']).upper()}: {a['source_task']} \u2192 {a['target_task']}"
    return name


def main(argv):
    args = parse_args(argv)
    with h5py.File(args.results, "r") as f:
        check_format(f)
        summary = f["summary"]
        cells = list(summary.keys())
        if not cells:
            raise SystemExit(f"{args.results}: /summary has no cells")
        window = int(summary.attrs.get("window", 7))
        columns = min(3, len(cells))
        rows = math.ceil(len(cells) / columns)
        fig, axes = plt.subplots(rows, columns, figsize=(5.2 * columns, 3.8 * rows), squeeze=False)
        for index, cell in enumerate(cells):
            ax = axes[index // columns][index % columns]
            group = summary[cell]
            for method in sorted(group.keys(), key=method_key):
                if method == "source" and not args.with_source:
                    continue
                m = group[method]
                s = m[args.x]
                x = s["x"][()]
                mean = s["mean"][()]
                n = s["n_runs"][()]
                if args.band == "std":
                    std = np.nan_to_num(s["std"][()])  # one run: no band
                    low, high = mean - std, mean + std
                else:
                    low, high = s["ci_low"][()], s["ci_high"][()]
                keep = n > 0
                if not args.all_points and len(n):
                    if args.x == "episodes":
                        # Cut where the first run ends (runs with no episode at all do not count).
                        short = np.nonzero(n < n.max())[0]
                        if len(short):
                            keep[short[0]:] = False
                    elif args.x == "steps":
                        # Start where every run has finished an episode.
                        keep &= n == n.max()
                if not keep.any():
                    continue
                runs = int(m.attrs.get("runs", n.max() if len(n) else 0))
                (line,) = ax.plot(x[keep], mean[keep], label=f"{method} ({runs} runs)", linewidth=1.4)
                ax.fill_between(x[keep], low[keep], high[keep], color=line.get_color(), alpha=0.2, linewidth=0)
            ax.set_title(cell_title(cell, group), fontsize=10)
            ax.set_xlabel("episode" if args.x == "episodes" else "environment steps")
            ax.set_ylabel(f"return (moving average, W = {window})")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        for index in range(len(cells), rows * columns):
            axes[index // columns][index % columns].axis("off")
        band = "mean \u00b1 std" if args.band == "std" else f"mean, {float(summary.attrs.get('confidence', 0.95)):.0%} bootstrap CI"
        name = f.attrs.get("grid_name", "")
        fig.suptitle(f"{name}: training returns across runs ({band})", fontsize=11)
        fig.tight_layout()
        fig.savefig(args.out, dpi=args.dpi)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(sys.argv[1:])
