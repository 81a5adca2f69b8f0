#!/usr/bin/env python3
"""Draws a potential file written by `qshape potential` as heatmaps.

    /usr/bin/python3 tools/plot_potential.py PHI.h5 --out phi.pdf [--panels K] [--columns C]
        [--size WxH] [--font-size PT] [--dpi DPI]

Layout of PHI.h5: docs/hdf5_layout.md, "Potential file". The x axis is
axis_0 (Pendulum: angle theta; Acrobot: theta1), the y axis is axis_1
(Pendulum: angular velocity; Acrobot: theta2), the colour is Phi.

- DQN sources (Phi does not depend on the action): one panel, Phi(s).
- Actor-critic sources (phi has shape (N, N, M)): K panels (default 4) at
  torques picked evenly from the M torques of the file (first and last
  included), then one panel of max over all M torques of Phi(s, a). All
  panels share one colour scale, so they can be compared.

Panels are laid out in a grid (default: about square, at most 3 per row)
with one colour bar. Output by the extension of --out: .png (--dpi, default
200), .pdf or .svg (vector, text kept as text). The source's model hash, the
files read and the observation formula go into the image's metadata, not
the title (which says which states the grid covers).

Needs h5py, numpy and matplotlib (Debian: python3-h5py, python3-matplotlib);
uses the non-interactive Agg backend, so it runs without a display.
"""
import argparse
import math
import os
import textwrap
import sys

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from figure_common import check_out, parse_size, positive_int, save, text_attr  # noqa: E402






def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("potential", help="potential file written by qshape potential")
    parser.add_argument("--out", required=True, help="image to write (.png, .pdf, .svg)")
    parser.add_argument("--panels", type=positive_int, default=4, help="torque panels for actor-critic sources")
    parser.add_argument("--columns", type=positive_int, help="panels per row (default: about square, at most 3)")
    parser.add_argument("--size", type=parse_size, help="figure size WxH in inches (default 3.25 x 3 per panel)")
    parser.add_argument("--font-size", type=float, default=9, help="base font size in points (default 9)")
    parser.add_argument("--dpi", type=positive_int, default=200, help="PNG resolution (default 200)")
    args = parser.parse_args()
    check_out(parser, args.out)

    with h5py.File(args.potential, "r") as f:
        if text_attr(f.attrs, "qshape_format") != "qshape-potential":
            sys.exit(f"plot_potential: {args.potential} is not a qshape potential file")
        x, y = f["axis_0"][()], f["axis_1"][()]
        xlabel, ylabel = text_attr(f["axis_0"].attrs, "label"), text_attr(f["axis_1"].attrs, "label")
        phi = f["phi"][()]
        torques = f["torques"][()] if "torques" in f else None
        a = f.attrs
        title = (f"\u03a6 of the {text_attr(a, 'algo').upper()} source ({text_attr(a, 'source_task')}) "
                 f"on {text_attr(a, 'task')}, |Z| = {text_attr(a, 'z_size')}")
        # Which states the grid covers, without the observation formula (that goes to the metadata).
        slice_text = text_attr(a, "slice").split(", obs =")[0]
        description = (f"model_hash {text_attr(a, 'model_hash')}; source_model {text_attr(a, 'source_model')}; "
                       f"z_file {text_attr(a, 'z_file')}; slice: {text_attr(a, 'slice')}; "
                       f"file {os.path.abspath(args.potential)}")

    panels = []  # (title, (N, N) array indexed [axis_0, axis_1])
    if phi.ndim == 2:
        panels.append(("\u03a6(s)", phi))
    else:
        m = phi.shape[2]
        picks = sorted(set(np.linspace(0, m - 1, min(args.panels, m)).round().astype(int)))
        for k in picks:
            panels.append((f"\u03a6(s, a = {torques[k]:.3g} N\u00b7m)", phi[:, :, k]))
        panels.append((f"max over {m} torques", phi.max(axis=2)))

    plt.rcParams.update({"font.size": args.font_size, "axes.titlesize": args.font_size,
                         "axes.labelsize": args.font_size, "xtick.labelsize": args.font_size - 1,
                         "ytick.labelsize": args.font_size - 1, "svg.fonttype": "none", "pdf.fonttype": 42})
    columns = min(args.columns or min(3, math.ceil(math.sqrt(len(panels)))), len(panels))
    rows = math.ceil(len(panels) / columns)
    size = args.size or (max(3.25 * columns + 1.25, 6.0), 3.0 * rows + 0.75)
    fig, axes = plt.subplots(rows, columns, figsize=size, squeeze=False, constrained_layout=True)
    low = min(p.min() for _, p in panels)
    high = max(p.max() for _, p in panels)
    flat = [ax for row in axes for ax in row]
    mesh = None
    for index, (ax, (name, values)) in enumerate(zip(flat, panels)):
        # values[i, j] is at (x[i], y[j]): transpose so rows follow y.
        mesh = ax.pcolormesh(x, y, values.T, shading="nearest", vmin=low, vmax=high, cmap="viridis",
                             rasterized=not args.out.lower().endswith(".png"))
        ax.set_title(name)
        # Axis labels on the outer panels only: the panels share their axes.
        if index // columns == rows - 1 or index + columns >= len(panels):
            ax.set_xlabel(xlabel)
        if index % columns == 0:
            ax.set_ylabel(ylabel)
    for ax in flat[len(panels):]:
        ax.axis("off")
    fig.colorbar(mesh, ax=axes, label="\u03a6 (source Q units)", fraction=0.04, pad=0.02)
    # Wrap the title to the figure's width (about 0.55 em per character).
    width = max(30, int(size[0] * 72 / (0.55 * (args.font_size + 1))))
    fig.suptitle(textwrap.fill(title, width) + "\n" + textwrap.fill(slice_text, int(width * 1.2)),
                 fontsize=args.font_size + 1)
    save(fig, args.out, args.dpi, title, description, "tools/plot_potential.py")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
