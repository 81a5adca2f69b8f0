#!/usr/bin/env python3
"""Draws a potential file written by `qshape potential` as heatmaps.

    /usr/bin/python3 tools/plot_potential.py PHI.h5 --out phi.png [--panels K]

Layout of PHI.h5: docs/hdf5_layout.md, "Potential file". The x axis is
axis_0 (Pendulum: angle theta; Acrobot: theta1), the y axis is axis_1
(Pendulum: angular velocity; Acrobot: theta2), the colour is Phi.

- DQN sources (Phi does not depend on the action): one panel, Phi(s).
- Actor-critic sources (phi has shape (N, N, M)): K panels (default 4) at
  torques picked evenly from the M torques of the file (first and last
  included), then one panel of max over all M torques of Phi(s, a). All
  panels share one colour scale, so they can be compared.

Needs h5py, numpy and matplotlib (Debian: python3-h5py, python3-matplotlib);
uses the non-interactive Agg backend, so it runs without a display.
"""
import argparse
import sys
import textwrap

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("potential", help="potential file written by qshape potential")
    parser.add_argument("--out", required=True, help="image to write (.png, .pdf, .svg)")
    parser.add_argument("--panels", type=int, default=4, help="torque panels for actor-critic sources")
    args = parser.parse_args()

    with h5py.File(args.potential, "r") as f:
        if f.attrs.get("qshape_format") != "qshape-potential":
            sys.exit(f"plot_potential: {args.potential} is not a qshape potential file")
        x, y = f["axis_0"][()], f["axis_1"][()]
        xlabel, ylabel = f["axis_0"].attrs["label"], f["axis_1"].attrs["label"]
        phi = f["phi"][()]
        torques = f["torques"][()] if "torques" in f else None
        title = (f"Phi of the {f.attrs['algo']} source {f.attrs['model_hash']} ({f.attrs['source_task']})\n"
                 f"on {f.attrs['task']}, |Z| = {f.attrs['z_size']}")
        slice_text = f.attrs["slice"]

    panels = []  # (title, (N, N) array indexed [axis_0, axis_1])
    if phi.ndim == 2:
        panels.append(("Phi(s)", phi))
    else:
        m = phi.shape[2]
        picks = sorted(set(np.linspace(0, m - 1, min(max(args.panels, 1), m)).round().astype(int)))
        for k in picks:
            panels.append((f"Phi(s, a = {torques[k]:.3g} N m)", phi[:, :, k]))
        panels.append((f"max over {m} torques", phi.max(axis=2)))

    low = min(p.min() for _, p in panels)
    high = max(p.max() for _, p in panels)
    fig, axes = plt.subplots(1, len(panels), figsize=(max(4.2 * len(panels) + 1.2, 7.0), 4.6), squeeze=False,
                             constrained_layout=True)
    mesh = None
    for ax, (name, values) in zip(axes[0], panels):
        # values[i, j] is at (x[i], y[j]): transpose so rows follow y.
        mesh = ax.pcolormesh(x, y, values.T, shading="nearest", vmin=low, vmax=high, cmap="viridis")
        ax.set_title(name)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    fig.colorbar(mesh, ax=axes[0].tolist(), label="Phi (source Q units)")
    fig.suptitle(f"{title}\n{textwrap.fill(slice_text, 90)}", fontsize=9)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
