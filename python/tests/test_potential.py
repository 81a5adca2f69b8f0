"""qshape.Potential against the C++ potential (`qshape potential`) and numpy, on tiny trained sources."""

import h5py
import numpy as np
import pytest

import qshape
from helpers import assert_bits_equal, run_cli

DQN = ["train", "--task", "acrobot", "--algo", "dqn", "--steps", "2000", "--set", "learning_starts=500",
       "--set", "eval_episodes=2", "--set", "net_arch=[16,16]", "--quiet"]
TD3 = ["train", "--task", "pendulum", "--algo", "td3", "--steps", "1000", "--set", "learning_starts=200",
       "--set", "eval_episodes=2", "--set", "net_arch_actor=[16,16]", "--set", "net_arch_critic=[16,16]", "--quiet"]


@pytest.fixture(scope="module")
def files(cli, tmp_path_factory):
    """A DQN source on acrobot and a TD3 source on pendulum (seconds each), their Z and Phi grids."""
    d = tmp_path_factory.mktemp("sources")
    run_cli(cli, *DQN, "--seed", "7", "--out", "dqn.h5", cwd=d)
    run_cli(cli, *TD3, "--seed", "7", "--out", "td3.h5", cwd=d)
    for name in ("dqn", "td3"):
        run_cli(cli, "sample-z", "--model", f"{name}.h5", "--out", f"{name}.z.h5", "--episodes", "2", cwd=d)
    run_cli(cli, "potential", "--model", "dqn.h5", "--z", "dqn.z.h5", "--task", "acrobot-restricted",
            "--out", "dqn.phi.h5", "--grid", "9", cwd=d)
    run_cli(cli, "potential", "--model", "td3.h5", "--z", "td3.z.h5", "--task", "pendulum-restricted",
            "--out", "td3.phi.h5", "--grid", "7", "--actions", "5", cwd=d)
    return d


def read(path, *names):
    with h5py.File(path, "r") as f:
        return [f[name][()] for name in names], dict(f.attrs)


def mlp(group, x, layers=None):
    """The network of a run file's /model/<name> in float64 (x: (B, n_0)); up to `layers` Linear layers."""
    total = len(group.attrs["layer_sizes"]) - 1
    for k in range(total if layers is None else layers):
        x = x @ group[f"layer_{k}/weight"][()].astype(np.float64).T + group[f"layer_{k}/bias"][()]
        if k < total - 1:
            x = np.maximum(x, 0)
    return x


def numpy_phi(embedding, e, q):
    """(1/|Z|) sum_i cos(z, e_i) q_i for each row z of embedding."""
    unit_e = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
    norm = np.linalg.norm(embedding, axis=1)
    return (embedding @ unit_e.T @ q) / np.where(norm > 0, norm, np.inf) / len(q)


def test_dqn_phi_equals_the_cxx_potential_bit_for_bit(files):
    (states, phi), attrs = read(files / "dqn.phi.h5", "states", "phi")
    p = qshape.Potential(files / "dqn.h5", files / "dqn.z.h5", "acrobot-restricted")
    assert (p.takes_action, p.kind, p.obs_dim, p.algo, p.source_task, p.target_task) == (
        False, "z", 6, "dqn", "acrobot", "acrobot-restricted")
    assert (p.model_hash, p.z_size, p.embedding_dim) == (attrs["model_hash"], attrs["z_size"], attrs["embedding_dim"])
    got = p.phi(states)
    assert got.shape == (81,) and got.dtype == np.float32
    assert_bits_equal(got, phi.reshape(-1), "phi")
    assert np.ptp(got) > 0
    # Each value depends on its observation alone, whatever the batch and layout.
    assert_bits_equal(p.phi(states[3:8]), got[3:8], "a slice")
    assert_bits_equal(p.phi(states.astype(np.float64)), got, "float64 observations")
    assert_bits_equal(p.phi(np.asfortranarray(states)), got, "Fortran order")
    assert p.phi(np.zeros((0, 6), np.float32)).shape == (0,)


def test_td3_phi_equals_the_cxx_potential_bit_for_bit(files):
    (states, torques, phi), _ = read(files / "td3.phi.h5", "states", "torques", "phi")
    p = qshape.Potential(files / "td3.h5", str(files / "td3.z.h5"), "pendulum-restricted")
    assert p.takes_action and p.algo == "td3"
    obs = np.repeat(states, len(torques), axis=0)  # query (i, k) = state i, torque k
    t = np.tile(torques, len(states))
    got = p.phi(obs, t)
    assert_bits_equal(got, phi.reshape(-1), "phi")
    assert_bits_equal(p.phi(obs, t[:, None]), got, "torques (B, 1)")
    assert np.ptp(got) > 0


def test_phi_agrees_with_numpy_on_the_files(files):
    """The potentials recomputed from the run and Z files in float64 (docs/hdf5_layout.md)."""
    (states,), _ = read(files / "dqn.phi.h5", "states")
    with h5py.File(files / "dqn.h5", "r") as run, h5py.File(files / "dqn.z.h5", "r") as z:
        net = run["model/q_network"]
        x = states.astype(np.float64)
        embedding = mlp(net, x, int(net.attrs["embedding_layer"]) + 1)
        q_values = mlp(net, x)
        e, q = z["z/embeddings"][()].astype(np.float64), z["z/values"][()].astype(np.float64)
    scale = np.abs(q).mean()
    p = qshape.Potential(files / "dqn.h5", files / "dqn.z.h5", "acrobot-restricted")
    np.testing.assert_allclose(p.phi(states), numpy_phi(embedding, e, q), rtol=0, atol=1e-4 * scale)
    # source-value: max over the target's torques {-1, 1}, the source's outputs 0 and 2.
    value = qshape.Potential(files / "dqn.h5", None, "acrobot-restricted", kind="source-value")
    np.testing.assert_allclose(value.phi(states), q_values[:, [0, 2]].max(axis=1), rtol=1e-5, atol=1e-5)
    # td3 source-value: critic_0 at [obs; y], y = torque / 2 (the source's scaled action).
    (td3_states,), _ = read(files / "td3.phi.h5", "states")
    torques = np.linspace(-2, 2, len(td3_states)).astype(np.float32)
    with h5py.File(files / "td3.h5", "r") as run:
        want = mlp(run["model/critic_0"], np.column_stack([td3_states, torques / 2.0]).astype(np.float64))[:, 0]
    critic = qshape.Potential(files / "td3.h5", None, "pendulum", kind="source-value")
    np.testing.assert_allclose(critic.phi(td3_states, torques), want, rtol=1e-5, atol=1e-5)


def test_controls(files):
    (states,), _ = read(files / "dqn.phi.h5", "states")
    run, z = files / "dqn.h5", files / "dqn.z.h5"
    with h5py.File(z, "r") as f:
        values = f["z/values"][()]
    paper = qshape.Potential(run, z, "acrobot-restricted").phi(states)
    constant = qshape.Potential(run, z, "acrobot-restricted", kind="constant").phi(states)
    assert (constant == np.float32(values.astype(np.float64).mean())).all()
    shuffled = [qshape.Potential(run, z, "acrobot-restricted", kind="shuffled", seed=s).phi(states) for s in (0, 1)]
    assert not np.array_equal(shuffled[0], shuffled[1]) and not np.array_equal(shuffled[0], paper)
    assert_bits_equal(qshape.Potential(run, z, "acrobot-restricted", kind="shuffled", seed=1).phi(states), shuffled[1],
                      "the same seed")
    random = qshape.Potential(run, z, "acrobot-restricted", kind="random-embedding").phi(states)
    assert not np.allclose(random, paper)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")  # numpy's, casting 1e300 to float32
def test_bad_arguments_raise(files, tmp_path):
    run, z, td3_z = files / "dqn.h5", files / "dqn.z.h5", files / "td3.z.h5"
    with pytest.raises(FileNotFoundError, match="run file"):
        qshape.Potential(tmp_path / "missing.h5", z, "acrobot")
    with pytest.raises(FileNotFoundError, match="Z file"):
        qshape.Potential(run, tmp_path / "missing.h5", "acrobot")
    with pytest.raises(ValueError, match="Z was produced by model"):
        qshape.Potential(run, td3_z, "acrobot")
    with pytest.raises(ValueError, match="does not fit the source model"):
        qshape.Potential(run, z, "pendulum")
    with pytest.raises(ValueError, match="unknown potential 'zz'"):
        qshape.Potential(run, z, "acrobot", kind="zz")
    with pytest.raises(ValueError, match="source-value reads no Z"):
        qshape.Potential(run, z, "acrobot", kind="source-value")
    with pytest.raises(ValueError, match="needs a Z"):
        qshape.Potential(run, None, "acrobot")
    with pytest.raises(ValueError, match=str(z)):
        qshape.Potential(z, z, "acrobot")  # a Z file is no run file
    with pytest.raises(ValueError, match="unknown.*acrobat"):
        qshape.Potential(run, z, "acrobat")

    p = qshape.Potential(run, z, "acrobot")
    obs = np.zeros((4, 6), np.float32)
    for bad, message in [(np.zeros((4, 3), np.float32), r"shape \(B, 6\).*got \(4, 3\)"),
                         (np.zeros(6, np.float32), r"obs\[None\]"),
                         (np.zeros((4, 6), np.int64), "float array.*int64"),
                         (np.full((4, 6), np.nan, np.float32), r"obs\[0\] is not finite"),
                         (np.full((2, 6), 1e300), r"obs\[0\] is not finite \(as float32\)")]:
        with pytest.raises(ValueError, match=message):
            p.phi(bad)
    with pytest.raises(ValueError, match="reads no actions"):
        p.phi(obs, np.zeros(4, np.float32))
    a = qshape.Potential(files / "td3.h5", td3_z, "pendulum")
    obs = np.zeros((4, 3), np.float32)
    for bad, message in [(None, "reads actions"), (np.zeros(3, np.float32), r"shape \(4,\) or \(4, 1\)"),
                         (np.zeros(4, np.int64), "float torques"), (np.array([0, 0, np.nan, 0], np.float32),
                                                                    "torque 2 is not finite")]:
        with pytest.raises(ValueError, match=message):
            a.phi(obs, bad)
    assert "kind='z'" in repr(a)
