"""Results files of `qshape experiment` as pandas DataFrames (docs/python.md).

Pure Python: h5py and pandas, imported when read_results is called. The
file layout is docs/results_layout.md.
"""

import os

_METHODS = ("scratch", "direct", "shaping", "direct+shaping")
_POTENTIALS = ("z", "constant", "shuffled", "random-embedding", "source-value")
_TERMINALS = ("zero", "keep")

# The first columns of the runs table, in this order; the run's other
# attributes follow in alphabetical order.
_RUN_COLUMNS = ["run", "run_id", "cell", "role", "algo", "source_task", "target_task", "method", "base_method",
                "potential", "terminal_potential", "seed", "task", "status", "message", "episodes"]
_CURVE_COLUMNS = ["run_id", "cell", "algo", "source_task", "target_task", "method", "potential", "seed", "episode",
                  "end_step", "return", "length"]


def parse_method(label):
    """(base method, potential, terminal potential) of a method label.

    "shaping:shuffled:keep" -> ("shaping", "shuffled", "keep"); shaping
    methods default to ("z", "zero"); the others, and a source run's
    "source", have ("", ""), as results files store them.
    """
    base, *options = label.split(":")
    if base == "source" and not options:
        return "source", "", ""
    if base not in _METHODS:
        raise ValueError(f"unknown method '{base}' in '{label}'; known methods: {', '.join(_METHODS)}")
    shaping = base in ("shaping", "direct+shaping")
    potential, terminal = ("z", "zero") if shaping else ("", "")
    for option in options:
        if shaping and option in _POTENTIALS:
            potential = option
        elif shaping and option in _TERMINALS:
            terminal = option
        else:
            raise ValueError(f"method '{label}': unknown option '{option}' for {base}")
    return base, potential, terminal


def _text(value):
    return value.decode() if isinstance(value, bytes) else value


def _plain(value):
    """An attribute value as a plain Python value (str, int, float)."""
    value = _text(value)
    return value.item() if hasattr(value, "item") and getattr(value, "shape", None) == () else value


def _cells(f):
    """cell name -> (algo, source_task, target_task)."""
    cells = {}
    if "summary" in f:
        for name, group in f["summary"].items():
            attrs = group.attrs
            if all(k in attrs for k in ("algo", "source_task", "target_task")):
                cells[name] = tuple(_text(attrs[k]) for k in ("algo", "source_task", "target_task"))
    try:
        import tomllib
        grid = tomllib.loads(_text(f.attrs["grid_config"]))
    except (ImportError, KeyError, ValueError):
        grid = {}
    for cell in grid.get("cell", []):
        try:
            parts = (cell["algo"], cell["source_task"], cell["target_task"])
        except KeyError:
            continue
        cells.setdefault(cell.get("name", f"{parts[0]}:{parts[1]}->{parts[2]}"), parts)
    return cells


def _cells_from_runs(runs, cells):
    """Adds the cells neither /summary nor the grid describes, from their runs' attributes: algo and
    source_task, and target_task the task of the cell's first target run ("" if it has none)."""
    found = {}
    for i in range(len(runs)):
        attrs = runs[str(i)].attrs
        cell = _text(attrs.get("cell"))
        if cell in cells or not all(k in attrs for k in ("algo", "source_task", "task")):
            continue
        entry = found.setdefault(cell, [_text(attrs["algo"]), _text(attrs["source_task"]), ""])
        if not entry[2] and _text(attrs.get("role")) == "target":
            entry[2] = _text(attrs["task"])
    cells.update({cell: tuple(entry) for cell, entry in found.items()})


def read_results(path):
    """The runs and learning curves of a results file, as two DataFrames.

    runs: one row per run (in /runs order), every attribute of /runs/<i> its
    own column, with the cell split into algo, source_task and target_task
    (from /summary, else the grid, else the cell's runs),
    the method label into base_method, potential, terminal_potential and
    direct_optimizer (the run's attributes, or from parse_method for runs
    without them: "" where a method has none), `run` the index i and `episodes` the training
    episodes.
    curves: long format, one row per training episode of every run: run_id,
    cell, algo, source_task, target_task, method, potential, seed, episode
    (1, 2, ... within the run), end_step, return (raw), length.

    Raises FileNotFoundError for a missing file and ValueError for a file
    that is not a qshape results file of version 1.
    """
    import h5py
    import numpy as np
    import pandas as pd

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"results file '{path}' is not a file")
    try:
        f = h5py.File(path, "r")
    except OSError as error:
        raise ValueError(f"{path}: not an HDF5 file ({error})") from None
    with f:
        fmt = _plain(f.attrs.get("qshape_format"))
        version = _plain(f.attrs.get("qshape_format_version"))
        if fmt != "qshape-results" or version != 1:
            raise ValueError(f"{path}: not a qshape results file of version 1 "
                             f"(qshape_format = {fmt!r}, qshape_format_version = {version!r})")
        cells = _cells(f)
        rows, curves = [], []
        groups = f["runs"] if "runs" in f else {}
        _cells_from_runs(groups, cells)
        for i in range(len(groups)):
            group = groups[str(i)]
            row = {key: _plain(value) for key, value in group.attrs.items()}
            row["run"] = i
            cell = row.get("cell")
            if cell not in cells:
                raise ValueError(f"{path}: run {i} ({row.get('run_id')}) belongs to cell {cell!r}, "
                                 "which neither /summary, the grid nor its runs describe")
            row["algo"], row["source_task"], row["target_task"] = cells[cell]
            parts = parse_method(row["method"])
            for key, value in zip(("base_method", "potential", "terminal_potential"), parts):
                row.setdefault(key, value)  # target runs carry them; sources and older files do not
            row.setdefault("direct_optimizer", "fresh" if parts[0] in ("direct", "direct+shaping") else "")
            train = group.get("curves/train")
            returns = train["episode_return"][:] if train is not None else np.zeros(0)
            row["episodes"] = len(returns)
            rows.append(row)
            if len(returns):
                curve = pd.DataFrame({
                    "episode": np.arange(1, len(returns) + 1, dtype=np.int64),
                    "end_step": train["end_step"][:].astype(np.int64),
                    "return": returns.astype(np.float64),
                    "length": train["episode_length"][:].astype(np.int64),
                })
                for key in ("run_id", "cell", "algo", "source_task", "target_task", "method", "potential", "seed"):
                    curve[key] = row[key]
                curves.append(curve)
    runs = pd.DataFrame(rows)
    if runs.empty:
        runs = pd.DataFrame(columns=_RUN_COLUMNS)
    runs = runs[[c for c in _RUN_COLUMNS if c in runs] + sorted(c for c in runs if c not in _RUN_COLUMNS)]
    if curves:
        curves = pd.concat(curves, ignore_index=True)[_CURVE_COLUMNS]
        curves["seed"] = curves["seed"].astype(np.int64)
    else:
        curves = pd.DataFrame(columns=_CURVE_COLUMNS)
    return runs, curves
