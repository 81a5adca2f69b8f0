#!/usr/bin/env python3
"""Draw the paper's figure 2 from a qshape results file (docs/results_layout.md).

One panel per cell, one line per method with its band: the mean across runs
of each run's moving-averaged training returns (--curves train, default) or
of its greedy evaluation returns (--curves eval), and mean +- sample std
(default, as the paper) or the bootstrap confidence interval (--band ci).
A method keeps its colour in every panel; one legend, outside the panels.

x axis (--x): environment steps or episodes; "auto" (default) draws steps for
Acrobot targets (their episodes shorten as the agents improve, so episode k
of two methods is not the same amount of experience) and episodes otherwise.
Evaluation curves are always on steps. Episode ticks are integers.

--stats DIR (the directory written by `qshape report --csv DIR`) adds two
panels after the cells: the IQM across cells of each method's normalised
score with its stratified bootstrap CI, and the performance profiles
(docs/statistics.md), for --metric auc (default) or final_return.

Output by the extension of --out: .png (raster, --dpi, default 200), .pdf or
.svg (vector; text kept as text). The grid name and the file read go into
the image's metadata, not onto the figure.

Only the target methods are drawn (the "source" group trained on another
task, with another budget); --with-source adds it. Unless --all-points, only
points where all runs that have any value contribute are drawn: on the
episodes axis the curve stops where the first run runs out of episodes, on
the steps axis it starts once every run has finished an episode.

    tools/plot_results.py results.h5 --out figure.pdf [--x steps|episodes] [--curves eval]
        [--band ci] [--stats CSV_DIR] [--size 12x4] [--font-size 9] [--with-source]
"""
import argparse
import csv
import math
import os
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from figure_common import check_out, parse_size, positive_int, save, text_attr  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

FORMAT = "qshape-results"
VERSIONS = (1,)
METHOD_ORDER = ["source", "scratch", "direct", "shaping", "direct+shaping"]




def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", help="results.h5 written by qshape experiment")
    p.add_argument("--out", default="figure.png", help="image to write: .png, .pdf or .svg (default figure.png)")
    p.add_argument("--x", choices=["auto", "episodes", "steps"], default="auto",
                   help="x axis (default auto: steps on Acrobot targets, episodes otherwise)")
    p.add_argument("--curves", choices=["train", "eval"], default="train",
                   help="training returns (moving average, default) or greedy evaluation returns")
    p.add_argument("--band", choices=["std", "ci"], default="std",
                   help="band: mean +- sample std (default) or the bootstrap CI of the mean")
    p.add_argument("--stats", metavar="DIR", help="add the aggregate panels from `qshape report --csv DIR`")
    p.add_argument("--metric", choices=["auc", "final_return"], default="auc",
                   help="score of the aggregate panels (default auc)")
    p.add_argument("--all-points", action="store_true",
                   help="also plot points where only some runs have a value (default: cut them)")
    p.add_argument("--with-source", action="store_true",
                   help="also plot the source runs (method 'source', on the source task)")
    p.add_argument("--columns", type=positive_int, help="panels per row (default: up to 4)")
    p.add_argument("--size", type=parse_size, help="figure size WxH in inches (default 3.5 x 2.75 per panel)")
    p.add_argument("--font-size", type=float, default=9, help="base font size in points (default 9)")
    p.add_argument("--dpi", type=positive_int, default=200, help="PNG resolution (default 200)")
    args = p.parse_args(argv)
    check_out(p, args.out)
    if args.stats is not None and not os.path.isdir(args.stats):
        p.error(f"--stats {args.stats}: no such directory (write it with qshape report --csv DIR)")
    return args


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
    """Paper methods first in the paper's order; a variant "M:opts" right after M."""
    base = name.split(":", 1)[0]
    rank = METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER)
    return (rank, base, name != base, name)



def cell_title(name, group):
    a = group.attrs
    if "algo" in a and "source_task" in a and "target_task" in a:
        return f"{text_attr(a, 'algo').upper()}: {text_attr(a, 'source_task')} \u2192 {text_attr(a, 'target_task')}"
    return name


def read_csv(folder, name):
    path = os.path.join(folder, name)
    if not os.path.exists(path):
        raise SystemExit(f"--stats {folder}: no {name} (write it with qshape report --csv {folder})")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(text):
    return float(text) if text != "" else math.nan


def target_task(cell, group):
    """The cell's target task: the attribute, else the part of the name after "->"."""
    return text_attr(group.attrs, "target_task") or cell.split("->", 1)[-1]


def x_axis(args, cell, group):
    if args.curves == "eval":
        return "eval"
    if args.x != "auto":
        return args.x
    return "steps" if target_task(cell, group).startswith("acrobot") else "episodes"


def draw_cell(ax, args, group, axis, colours, window):
    """Draws one cell's methods; returns {method: line} and the runs per method."""
    lines, runs = {}, []
    for method in sorted(group.keys(), key=method_key):
        if method == "source" and not args.with_source:
            continue
        m = group[method]
        s = m[axis]
        x, mean, n = s["x"][()], s["mean"][()], s["n_runs"][()]
        if args.band == "std":
            std = np.nan_to_num(s["std"][()])  # one run: no band
            low, high = mean - std, mean + std
        else:
            low, high = s["ci_low"][()], s["ci_high"][()]
        keep = n > 0
        if not args.all_points and len(n):
            if axis == "episodes":
                short = np.nonzero(n < n.max())[0]  # cut where the first run ends
                if len(short):
                    keep[short[0]:] = False
            else:
                keep &= n == n.max()  # start where every run has a value
        if not keep.any():
            continue
        runs.append(int(m.attrs.get("runs", n.max() if len(n) else 0)))
        (line,) = ax.plot(x[keep], mean[keep], color=colours[method], linewidth=1.3, label=method)
        ax.fill_between(x[keep], low[keep], high[keep], color=colours[method], alpha=0.18, linewidth=0)
        lines[method] = line
    if axis == "episodes":
        ax.set_xlabel("episode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    else:
        ax.set_xlabel("environment steps")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4), useMathText=True)
    ax.set_ylabel("evaluation return" if axis == "eval" else f"return (moving average, W = {window})")
    ax.grid(alpha=0.3)
    return lines, runs


def draw_iqm(ax, rows, methods, colours, metric):
    shown = [m for m in methods if m in rows]
    for k, method in enumerate(shown):
        r = rows[method]
        iqm, low, high = number(r["iqm"]), number(r["ci_low"]), number(r["ci_high"])
        ax.errorbar([iqm], [k], xerr=[[iqm - low], [high - iqm]], fmt="o", color=colours[method], capsize=3,
                    markersize=4, linewidth=1.3)
    ax.set_yticks(range(len(shown)))
    ax.set_yticklabels(shown)
    ax.set_ylim(len(shown) - 0.5, -0.5)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel(f"IQM of normalised {'AUC' if metric == 'auc' else 'final return'}")
    ax.set_title("across cells: IQM, 95% CI")
    ax.grid(axis="x", alpha=0.3)


def draw_profiles(ax, profiles, methods, colours, metric):
    for method in methods:
        rows = profiles.get(method)
        if not rows:
            continue
        tau = np.array([number(r["tau"]) for r in rows])
        frac = np.array([number(r["fraction"]) for r in rows])
        low = np.array([number(r["fraction_low"]) for r in rows])
        high = np.array([number(r["fraction_high"]) for r in rows])
        ax.plot(tau, frac, color=colours[method], linewidth=1.3, drawstyle="steps-post", label=method)
        ax.fill_between(tau, low, high, color=colours[method], alpha=0.08, linewidth=0, step="post")
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(f"normalised {'AUC' if metric == 'auc' else 'final return'} \u03c4")
    ax.set_ylabel("fraction of runs with score > \u03c4")
    ax.set_title("across cells: performance profile")
    ax.grid(alpha=0.3)


def main(argv):
    args = parse_args(argv)
    plt.rcParams.update({"font.size": args.font_size, "axes.titlesize": args.font_size,
                         "axes.labelsize": args.font_size, "legend.fontsize": args.font_size,
                         "xtick.labelsize": args.font_size - 1, "ytick.labelsize": args.font_size - 1,
                         "svg.fonttype": "none", "pdf.fonttype": 42})
    aggregates, profiles = {}, {}
    if args.stats is not None:
        for r in read_csv(args.stats, "aggregates.csv"):
            if r["metric"] == args.metric:
                aggregates[r["method"]] = r
        for r in read_csv(args.stats, "profiles.csv"):
            if r["metric"] == args.metric:
                profiles.setdefault(r["method"], []).append(r)
    with h5py.File(args.results, "r") as f:
        check_format(f)
        summary = f["summary"]
        cells = list(summary.keys())
        if not cells:
            raise SystemExit(f"{args.results}: /summary has no cells")
        window = int(summary.attrs.get("window", 7))
        # One colour per method across every panel.
        methods = sorted({m for c in cells for m in summary[c].keys()} | set(aggregates), key=method_key)
        if not args.with_source:
            methods = [m for m in methods if m != "source"]
        palette = plt.get_cmap("tab10" if len(methods) <= 10 else "tab20").colors
        colours = {m: palette[i % len(palette)] for i, m in enumerate(methods)}
        extra = 2 if args.stats is not None else 0
        panels = len(cells) + extra
        columns = min(args.columns or 4, panels)
        rows = math.ceil(panels / columns)
        size = args.size or (3.5 * columns, 2.75 * rows + 0.75)
        fig, axes = plt.subplots(rows, columns, figsize=size, squeeze=False, layout="constrained")
        flat = [ax for row in axes for ax in row]
        drawn = {}
        for index, cell in enumerate(cells):
            group = summary[cell]
            lines, runs = draw_cell(flat[index], args, group, x_axis(args, cell, group), colours, window)
            drawn.update(lines)
            if not runs:
                n = "no runs"
            else:
                n = f"{min(runs)}" if min(runs) == max(runs) else f"{min(runs)}-{max(runs)}"
                n = f"n = {n} run{'' if n == '1' else 's'} per method"
            flat[index].set_title(f"{cell_title(cell, group)}\n{n}")
        if args.stats is not None:
            draw_iqm(flat[len(cells)], aggregates, methods, colours, args.metric)
            draw_profiles(flat[len(cells) + 1], profiles, methods, colours, args.metric)
            for method in methods:
                if method in aggregates and method not in drawn:
                    drawn[method] = plt.Line2D([], [], color=colours[method], label=method)
        for ax in flat[panels:]:
            ax.axis("off")
        if args.curves == "eval":
            band = "mean \u00b1 std of greedy evaluations" if args.band == "std" else "mean of greedy evaluations, 95% bootstrap CI"
        else:
            band = "mean \u00b1 std over runs" if args.band == "std" else "mean over runs, 95% bootstrap CI"
        order = [m for m in methods if m in drawn]
        legend = fig.legend([drawn[m] for m in order], order, loc="lower center", bbox_to_anchor=(0.5, 0),
                            ncol=max(1, min(len(order), 6)), title=band, frameon=False)
        # Lay the panels out above the legend, so that it covers no data.
        height = min(legend.get_window_extent(fig.canvas.get_renderer()).height / fig.bbox.height + 0.02, 0.6)
        fig.get_layout_engine().set(rect=(0, height, 1, 1 - height))
        grid_name = text_attr(f.attrs, "grid_name")
        description = f"qshape grid '{grid_name}' from {os.path.abspath(args.results)}; {band}"
        save(fig, args.out, args.dpi, f"qshape results: {grid_name}", description, "tools/plot_results.py")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(sys.argv[1:])
