"""qshape.read_results on a tiny grid run by `qshape experiment` (seconds)."""

import re

import h5py
import numpy as np
import pandas as pd
import pytest

import qshape
from helpers import run_cli

GRID = """
[grid]
name = "tiny"
seeds = 2

[evaluation]
eval_freq = 0
eval_episodes = 2

[z]
episodes = 2

[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 1200
target_steps = 1000
methods = ["scratch", "shaping", "shaping:shuffled:keep"]
[cell.overrides]
net_arch = [16, 16]
learning_starts = 200

[[cell]]
name = "tiny-pendulum"
algo = "td3"
source_task = "pendulum"
target_task = "pendulum-restricted"
preset = "rltools"
source_steps = 600
target_steps = 400
methods = ["direct", "direct+shaping:constant"]
[cell.overrides]
net_arch_actor = [16, 16]
net_arch_critic = [16, 16]
"""

DQN_CELL = "dqn:acrobot->acrobot-restricted"


@pytest.fixture(scope="module")
def results(cli, tmp_path_factory):
    d = tmp_path_factory.mktemp("grid")
    (d / "tiny.toml").write_text(GRID)
    run_cli(cli, "experiment", "tiny.toml", "--out", "results.h5", "--jobs", "1", "--quiet", cwd=d)
    return d / "results.h5"


def test_runs_hold_every_attribute_and_the_split_cell(results):
    runs, _ = qshape.read_results(results)
    with h5py.File(results, "r") as f:
        attrs = [dict(f["runs"][str(i)].attrs) for i in range(len(f["runs"]))]
        episodes = [len(f["runs"][str(i)]["curves/train/episode_return"]) for i in range(len(f["runs"]))]
    assert len(runs) == len(attrs) == 2 * (1 + 3) + 2 * (1 + 2)
    assert runs["run"].tolist() == list(range(len(attrs)))
    for i, a in enumerate(attrs):
        for key, value in a.items():
            assert runs.at[i, key] == value, (i, key)
    assert runs["episodes"].tolist() == episodes and min(episodes) > 0
    assert runs.columns[:11].tolist() == ["run", "run_id", "cell", "role", "algo", "source_task", "target_task",
                                          "method", "base_method", "potential", "terminal_potential"]
    dqn, td3 = runs[runs["cell"] == DQN_CELL], runs[runs["cell"] == "tiny-pendulum"]
    assert (len(dqn), len(td3)) == (8, 6)
    assert set(map(tuple, dqn[["algo", "source_task", "target_task"]].values)) == {
        ("dqn", "acrobot", "acrobot-restricted")}
    assert set(map(tuple, td3[["algo", "source_task", "target_task"]].values)) == {
        ("td3", "pendulum", "pendulum-restricted")}
    assert (runs["role"] == "source").sum() == 4
    assert (runs["status"] == "complete").all()
    parts = {method: tuple(values) for method, values in
             zip(runs["method"], runs[["base_method", "potential", "terminal_potential"]].values)}
    assert parts["shaping:shuffled:keep"] == ("shaping", "shuffled", "keep")
    assert parts["shaping"] == ("shaping", "z", "zero")
    assert parts["direct+shaping:constant"] == ("direct+shaping", "constant", "zero")
    assert parts["scratch"] == ("scratch", "", "")
    assert parts["source"] == ("source", "", "")


def test_curves_are_every_training_episode_in_long_format(results):
    runs, curves = qshape.read_results(results)
    assert curves.columns.tolist() == ["run_id", "cell", "algo", "source_task", "target_task", "method", "potential",
                                       "seed", "episode", "end_step", "return", "length"]
    assert len(curves) == runs["episodes"].sum()
    for column, dtype in [("seed", np.int64), ("episode", np.int64), ("end_step", np.int64), ("length", np.int64),
                          ("return", np.float64)]:
        assert curves[column].dtype == dtype, column
    with h5py.File(results, "r") as f:
        for i, run in runs.iterrows():
            train = f["runs"][str(run["run"])]["curves/train"]
            mine = curves[curves["run_id"] == run["run_id"]]
            assert mine["episode"].tolist() == list(range(1, len(mine) + 1))
            assert np.array_equal(mine["return"].to_numpy(), train["episode_return"][()])
            assert np.array_equal(mine["end_step"].to_numpy(), train["end_step"][()])
            assert np.array_equal(mine["length"].to_numpy(), train["episode_length"][()])
            assert (mine["seed"] == run["seed"]).all() and (mine["method"] == run["method"]).all()
            assert (mine["target_task"] == run["target_task"]).all()
    shaping = curves[curves["method"] == "shaping:shuffled:keep"]
    assert len(shaping) > 0 and (shaping["potential"] == "shuffled").all()
    assert (curves[curves["method"] == "scratch"]["potential"] == "").all()
    per_cell = curves.groupby(["cell", "method"]).size()
    assert set(per_cell.index.get_level_values("cell")) == {DQN_CELL, "tiny-pendulum"}
    assert isinstance(curves, pd.DataFrame)


def test_report_csv_writes_the_same_tables(cli, results):
    runs, curves = qshape.read_results(results)
    out = results.parent / "csv"
    run_cli(cli, "report", str(results), "--csv", str(out), "--resamples", "100", cwd=results.parent)
    # keep_default_na: empty fields are "" (as read_results has them), not NaN; round_trip: exact reals.
    read = {name: pd.read_csv(out / f"{name}.csv", keep_default_na=False, float_precision="round_trip")
            for name in ("runs", "curves")}
    pd.testing.assert_frame_equal(read["runs"], runs)
    pd.testing.assert_frame_equal(read["curves"], curves)
    assert len(read["curves"]) == runs["episodes"].sum() > 0
    assert "\n" in runs.at[0, "config"]  # multi-line attributes survive the quoting


def test_results_file_records_the_build(results):
    with h5py.File(results, "r") as f:
        assert {key: f.attrs[key] for key in qshape.build_info} == qshape.build_info
        assert re.match(r"\w*: ", f.attrs["qshape_compile_flags"])  # the build type, then the flags


def test_read_results_refuses_other_files(results, tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.h5"):
        qshape.read_results(tmp_path / "missing.h5")
    text = tmp_path / "grid.toml"
    text.write_text(GRID)
    with pytest.raises(ValueError, match="not an HDF5 file"):
        qshape.read_results(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["qshape_format"] = "qshape-run"
        f.attrs["qshape_format_version"] = 1
    with pytest.raises(ValueError, match="not a qshape results file.*qshape-run"):
        qshape.read_results(other)


def test_parse_method():
    assert qshape.parse_method("direct+shaping:keep") == ("direct+shaping", "z", "keep")
    assert qshape.parse_method("direct") == ("direct", "", "")
    with pytest.raises(ValueError, match="unknown method 'shapping'"):
        qshape.parse_method("shapping")
    with pytest.raises(ValueError, match="unknown option 'shuffled' for direct"):
        qshape.parse_method("direct:shuffled")
