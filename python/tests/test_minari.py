"""`qshape export-minari` read back as Minari 0.5 documents its datasets, and the
provenance every file qshape writes records (tiny sources, seconds)."""

import json
import re

import h5py
import numpy as np
import pytest

import qshape
from helpers import run_cli

DQN = ["train", "--task", "acrobot", "--algo", "dqn", "--steps", "1500", "--set", "learning_starts=500",
       "--set", "eval_episodes=2", "--set", "net_arch=[16,16]", "--quiet"]
TD3 = ["train", "--task", "pendulum", "--algo", "td3", "--steps", "600", "--set", "learning_starts=200",
       "--set", "eval_episodes=2", "--set", "net_arch_actor=[16,16]", "--set", "net_arch_critic=[16,16]", "--quiet"]
PROVENANCE = ["qshape_version", "qshape_git_commit", "qshape_compiler", "qshape_compile_flags",
              "qshape_kernel_target", "qshape_isa_features"]


@pytest.fixture(scope="module")
def files(cli, tmp_path_factory):
    """Sources, their Z (3 episodes each), a potential grid and both Minari datasets under minari/."""
    d = tmp_path_factory.mktemp("minari")
    run_cli(cli, *DQN, "--seed", "3", "--out", "dqn.h5", cwd=d)
    run_cli(cli, *TD3, "--seed", "3", "--out", "td3.h5", cwd=d)
    for name in ("dqn", "td3"):
        run_cli(cli, "sample-z", "--model", f"{name}.h5", "--out", f"{name}.z.h5", "--episodes", "3",
                "--policy", "epsilon:0.2" if name == "dqn" else "gaussian:0.3", cwd=d)
    run_cli(cli, "potential", "--model", "dqn.h5", "--z", "dqn.z.h5", "--task", "acrobot-restricted",
            "--out", "dqn.phi.h5", "--grid", "5", cwd=d)
    run_cli(cli, "export-minari", "dqn.z.h5", "--root", "minari", "--author", "A. Researcher", cwd=d)
    run_cli(cli, "export-minari", "td3.z.h5", "--root", "minari", "--dataset-id", "pendulum/td3-noisy-v1", cwd=d)
    return d


def read_dataset(root, dataset_id):
    """A dataset read as Minari's documentation describes it: data/metadata.json and data/main_data.hdf5 with one
    group episode_<k> per episode (observations, actions, rewards, terminations, truncations)."""
    data = root / dataset_id / "data"
    metadata = json.loads((data / "metadata.json").read_text())
    episodes = []
    with h5py.File(data / "main_data.hdf5", "r") as f:
        assert sorted(f.keys(), key=lambda k: int(k.split("_")[1])) == [
            f"episode_{k}" for k in range(metadata["total_episodes"])]
        for k in range(metadata["total_episodes"]):
            g = f[f"episode_{k}"]
            episodes.append({"attrs": dict(g.attrs), **{name: g[name][()] for name in (
                "observations", "actions", "rewards", "terminations", "truncations")}})
    return metadata, episodes


def test_every_episode_reads_back_and_the_counts_match(files):
    for dataset_id, z_name in (("qshape/acrobot-dqn-z-v0", "dqn.z.h5"), ("pendulum/td3-noisy-v1", "td3.z.h5")):
        metadata, episodes = read_dataset(files / "minari", dataset_id)
        assert metadata["dataset_id"] == dataset_id and metadata["data_format"] == "hdf5"
        assert metadata["minari_version"].startswith("~=0.5")
        assert metadata["total_episodes"] == len(episodes) == 3
        assert metadata["total_steps"] == sum(len(e["rewards"]) for e in episodes)
        with h5py.File(files / z_name, "r") as z:
            for k, e in enumerate(episodes):
                steps = len(e["actions"])
                assert len(e["observations"]) == steps + 1
                assert len(e["rewards"]) == len(e["terminations"]) == len(e["truncations"]) == steps > 0
                assert e["terminations"].dtype == e["truncations"].dtype == np.bool_
                assert e["terminations"][-1] or e["truncations"][-1]
                assert not (e["terminations"][:-1].any() or e["truncations"][:-1].any())
                assert e["attrs"]["id"] == k and e["attrs"]["total_steps"] == steps
                assert "seed" not in e["attrs"]  # a qshape batch seed is not a Gymnasium reset seed
                for name in ("observations", "actions", "rewards"):
                    assert np.array_equal(e[name], z[f"episode_{k}/{name}"][()]), (dataset_id, k, name)


def test_spaces_and_env_spec_are_gymnasiums(files):
    dqn, dqn_episodes = read_dataset(files / "minari", "qshape/acrobot-dqn-z-v0")
    obs = json.loads(dqn["observation_space"])
    assert obs["type"] == "Box" and obs["dtype"] == "float32" and obs["shape"] == [6]
    high = np.array([1, 1, 1, 1, 4 * np.pi, 9 * np.pi], dtype=np.float32)
    assert np.array_equal(np.array(obs["high"], dtype=np.float32), high)
    assert np.array_equal(np.array(obs["low"], dtype=np.float32), -high)
    assert json.loads(dqn["action_space"]) == {"type": "Discrete", "dtype": "int64", "start": 0, "n": 3}
    for e in dqn_episodes:
        assert e["actions"].dtype == np.int64 and set(e["actions"]) <= {0, 1, 2}
        assert (np.abs(e["observations"]) <= high).all()
    spec = json.loads(dqn["env_spec"])
    assert (spec["id"], spec["max_episode_steps"], spec["reward_threshold"]) == ("Acrobot-v1", 500, -100.0)
    assert dqn["author"] == ["A. Researcher"] and dqn["code_permalink"] == ""

    td3, td3_episodes = read_dataset(files / "minari", "pendulum/td3-noisy-v1")
    assert json.loads(td3["action_space"]) == {"type": "Box", "dtype": "float32", "shape": [1], "low": [-2.0],
                                               "high": [2.0]}
    assert json.loads(td3["observation_space"])["high"] == [1.0, 1.0, 8.0]
    assert json.loads(td3["env_spec"])["id"] == "Pendulum-v1" and td3["author"] == []
    for e in td3_episodes:
        assert e["actions"].shape == (len(e["rewards"]), 1) and (np.abs(e["actions"]) <= 2).all()


def test_an_appended_episode_gets_the_next_id(files, tmp_path):
    # Minari's update_episodes numbers a new episode len(file.keys()): the root must hold episodes only.
    metadata, _ = read_dataset(files / "minari", "qshape/acrobot-dqn-z-v0")
    with h5py.File(files / "minari/qshape/acrobot-dqn-z-v0/data/main_data.hdf5", "r") as f:
        assert len(f.keys()) == metadata["total_episodes"]


def test_existing_datasets_and_bad_ids_are_refused(files, cli):
    import subprocess
    again = subprocess.run([str(cli), "export-minari", "dqn.z.h5", "--root", "minari"], cwd=files,
                           capture_output=True, text=True)
    assert again.returncode == 1 and "exists; pass --force to replace it" in again.stderr
    run_cli(cli, "export-minari", "dqn.z.h5", "--root", "minari", "--force", cwd=files)
    bad = subprocess.run([str(cli), "export-minari", "dqn.z.h5", "--root", "minari", "--dataset-id", "../x-v0"],
                         cwd=files, capture_output=True, text=True)
    assert bad.returncode == 1 and "is not a Minari id" in bad.stderr
    assert not (files / "x-v0").exists()


def test_every_file_records_the_build(files):
    build = qshape.build_info
    assert list(build) == PROVENANCE
    assert build["qshape_version"] == qshape.__version__
    assert re.fullmatch(r"[0-9a-f]{12}(-dirty)?|unknown", build["qshape_git_commit"]), build
    assert re.match(r"(avx512|avx2|avx|sse4\.2|sse2|x86-64|aarch64|generic); ", build["qshape_kernel_target"])
    for name in ("dqn.h5", "td3.h5", "dqn.z.h5", "dqn.phi.h5", "minari/qshape/acrobot-dqn-z-v0/data/main_data.hdf5"):
        with h5py.File(files / name, "r") as f:
            assert {key: f.attrs[key] for key in PROVENANCE} == build, name
    metadata, _ = read_dataset(files / "minari", "qshape/acrobot-dqn-z-v0")
    assert {key: metadata[key] for key in PROVENANCE} == build
