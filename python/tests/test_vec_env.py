"""qshape.make_vec: stepping against the C++ batch and Gymnasium, threads, spaces, views, errors."""

import csv
import gc
import json
import math
import subprocess

import numpy as np
import pytest

import qshape
from helpers import assert_bits_equal

TASKS = ["acrobot", "acrobot-restricted", "acrobot-expanded", "pendulum", "pendulum-restricted",
         "pendulum-disjoint", "pendulum-restricted-rescale", "pendulum-discrete"]


def random_actions(env, steps, rng):
    """steps x num_envs actions as float64: indices, or torques beyond [-2, 2] (clipped or projected)."""
    space = env.single_action_space
    if space["type"] == "Discrete":
        return rng.integers(0, space["n"], size=(steps, env.num_envs)).astype(np.float64)
    return rng.uniform(-3.0, 3.0, size=(steps, env.num_envs))


def as_actions(env, row):
    if env.single_action_space["type"] == "Discrete":
        return row.astype(np.int64)
    return row.astype(np.float32 if env.precision == "float" else np.float64)


def cxx_trace(vec_trace, tmp_path, env, threads, actions):
    """Every column of the C++ batch stepped with `actions`, from python/tests/vec_trace.cpp."""
    actions_file, out_file = tmp_path / "actions.bin", tmp_path / "trace.bin"
    np.ascontiguousarray(actions, dtype=np.float64).tofile(actions_file)
    subprocess.run([str(vec_trace), env.task, str(env.num_envs), str(env.seed), env.precision, str(threads),
                    str(actions_file), str(out_file)], check=True)
    data = out_file.read_bytes()
    real = np.float32 if env.precision == "float" else np.float64
    n, d = env.num_envs, env.obs_dim
    offset = 0

    def take(dtype, count):
        nonlocal offset
        array = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
        offset += array.nbytes
        return array

    first_obs = take(real, d * n).reshape(d, n)
    steps = []
    for _ in range(len(actions)):
        steps.append({"obs": take(real, d * n).reshape(d, n), "reward": take(real, n),
                      "terminated": take(np.uint8, n).astype(bool), "truncated": take(np.uint8, n).astype(bool),
                      "final_obs": take(real, d * n).reshape(d, n), "final_return": take(real, n),
                      "final_length": take(np.int32, n)})
    assert offset == len(data)
    return first_obs, steps


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("task", TASKS)
def test_steps_match_the_cxx_batch_bit_for_bit(task, precision, vec_trace, tmp_path):
    env = qshape.make_vec(task, 5, seed=11, precision=precision)
    steps = env.time_limit + 30  # every env ends an episode and runs into the next
    actions = random_actions(env, steps, np.random.default_rng(1))
    first_obs, want = cxx_trace(vec_trace, tmp_path, env, 1, actions)
    real = np.float32 if precision == "float" else np.float64
    assert_bits_equal(env.reset(), first_obs.T, "reset")
    finished = 0
    for t in range(steps):
        obs, reward, terminated, truncated, info = env.step(as_actions(env, actions[t]))
        w = want[t]
        assert_bits_equal(obs, w["obs"].T, f"obs at step {t}")
        assert_bits_equal(reward, w["reward"], f"reward at step {t}")
        assert_bits_equal(terminated, w["terminated"], f"terminated at step {t}")
        assert_bits_equal(truncated, w["truncated"], f"truncated at step {t}")
        done = terminated | truncated
        if not done.any():
            assert info == {}
            continue
        finished += done.sum()
        assert set(info) == {"final_obs", "_final_obs", "final_info", "_final_info", "episode", "_episode"}
        for mask in ("_final_obs", "_final_info", "_episode"):
            assert_bits_equal(info[mask], done, f"{mask} at step {t}")
        assert not np.shares_memory(info["_final_obs"], info["_final_info"])
        assert not np.shares_memory(info["_final_obs"], info["_episode"])
        assert info["final_info"] == {}
        assert info["final_obs"].dtype == real and info["final_obs"].shape == obs.shape
        assert_bits_equal(info["final_obs"][done], w["final_obs"].T[done], f"final_obs at step {t}")
        assert np.isnan(info["final_obs"][~done]).all()
        assert_bits_equal(info["episode"]["r"][done], w["final_return"][done], f"episode return at step {t}")
        assert_bits_equal(info["episode"]["l"], np.where(done, w["final_length"], 0).astype(np.int64),
                          f"episode length at step {t}")
        assert (info["episode"]["r"][~done] == 0).all()
    assert finished >= env.num_envs


@pytest.mark.parametrize("task,precision,num_envs,steps", [
    ("pendulum", "float", 10000, 210),  # 10000 float envs: two chunks of the OpenMP step
    ("acrobot", "float", 9000, 40),
    ("acrobot", "double", 300, 510),  # the double kernels split from 128 envs
    ("pendulum-disjoint", "double", 200, 210),
])
def test_threads_do_not_change_results(task, precision, num_envs, steps):
    one = qshape.make_vec(task, num_envs, seed=5, precision=precision, threads=1)
    two = qshape.make_vec(task, num_envs, seed=5, precision=precision, threads=2)
    assert (one.threads, two.threads) == (1, 2)
    assert_bits_equal(one.reset(), two.reset(), "reset")
    actions = random_actions(one, steps, np.random.default_rng(2))
    ended = 0
    for t in range(steps):
        a = as_actions(one, actions[t])
        got, want = two.step(a), one.step(a)
        for k, name in enumerate(("obs", "reward", "terminated", "truncated")):
            assert_bits_equal(got[k], want[k], f"{name} at step {t}")
        assert set(got[4]) == set(want[4])
        if want[4]:
            ended += want[4]["_final_obs"].sum()
            assert_bits_equal(got[4]["final_obs"], want[4]["final_obs"], f"final_obs at step {t}")
            assert_bits_equal(got[4]["episode"]["r"], want[4]["episode"]["r"], f"episode return at step {t}")
    assert ended > 0 or steps < one.time_limit


def read_golden(path):
    episodes = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            key = (int(row.pop("seed")), int(row.pop("episode")))
            episodes.setdefault(key, []).append({k: float(v) for k, v in row.items()})
    return list(episodes.values())


@pytest.mark.parametrize("file,task,state,steps", [
    ("acrobot_v1.csv", "acrobot", ["theta1", "theta2", "dtheta1", "dtheta2"], 2500),
    ("pendulum_v1.csv", "pendulum", ["th", "thdot"], 1000),
])
def test_double_precision_replays_gymnasium_bit_for_bit(file, task, state, steps, data_dir):
    """data/reference/: the episodes of Gymnasium 1.3.0, from their recorded start states and actions."""
    episodes = read_golden(data_dir / "reference" / file)
    env = qshape.make_vec(task, len(episodes), precision="double")
    env.reset()
    for e, rows in enumerate(episodes):
        env.set_state(e, [rows[0][k] for k in state])
    obs_keys = [f"obs{k}" for k in range(env.obs_dim)]
    dtype = np.int64 if env.single_action_space["type"] == "Discrete" else np.float64
    compared, ended = 0, {"terminated": 0, "truncated": 0}
    for t in range(1, max(map(len, episodes))):
        live = [t < len(rows) for rows in episodes]
        actions = np.array([rows[t]["action"] if ok else 0 for rows, ok in zip(episodes, live)], dtype=dtype)
        obs, reward, terminated, truncated, info = env.step(actions)
        states = env.state()
        for e, rows in enumerate(episodes):
            if not live[e]:
                continue
            want = rows[t]
            done = terminated[e] or truncated[e]
            got = info["final_obs"][e] if done else obs[e]
            assert got.tolist() == [want[k] for k in obs_keys], f"episode {e} step {t}"
            assert reward[e] == want["reward"], f"episode {e} step {t}"
            assert (terminated[e], truncated[e]) == (want["terminated"] == 1, want["truncated"] == 1)
            if not done:
                assert states[e].tolist() == [want[k] for k in state], f"episode {e} step {t}"
            ended["terminated"] += bool(terminated[e])
            ended["truncated"] += bool(truncated[e])
            compared += 1
    assert compared == steps
    assert sum(ended.values()) == len(episodes)


def test_first_reset_is_the_batch_start_and_later_resets_draw_new_starts(vec_trace, tmp_path):
    env = qshape.make_vec("pendulum", 4, seed=9)
    first_obs, _ = cxx_trace(vec_trace, tmp_path, env, 1, np.zeros((0, 4)))
    first = env.reset()
    assert_bits_equal(first, first_obs.T, "first reset")
    second = env.reset()
    assert not np.array_equal(first, second)
    assert_bits_equal(qshape.make_vec("pendulum", 4, seed=9).reset(), first, "same seed")
    assert not np.array_equal(qshape.make_vec("pendulum", 4, seed=10).reset(), first)


def test_spaces_describe_the_task():
    assert qshape.make_vec("acrobot", 2).single_action_space == {
        "type": "Discrete", "n": 3, "start": 0, "dtype": "int64", "torques": [-1.0, 0.0, 1.0]}
    assert qshape.make_vec("acrobot-restricted", 2).single_action_space["torques"] == [-1.0, 1.0]
    assert qshape.make_vec("acrobot-restricted", 2).single_action_space["n"] == 2
    assert qshape.make_vec("acrobot-expanded", 2).single_action_space["n"] == 5
    assert qshape.make_vec("pendulum", 2).single_action_space == {
        "type": "Box", "low": (-2.0,), "high": (2.0,), "shape": (1,), "dtype": "float32",
        "intervals": [(-2.0, 2.0)], "action_map": "clip"}
    restricted = qshape.make_vec("pendulum-restricted", 2, precision="double").single_action_space
    assert (restricted["low"], restricted["high"], restricted["dtype"]) == ((0.0,), (2.0,), "float64")
    assert qshape.make_vec("pendulum-disjoint", 2).single_action_space["intervals"] == [(-2.0, -1.0), (1.0, 2.0)]
    assert qshape.make_vec("pendulum-restricted-rescale", 2).single_action_space["action_map"] == "rescale"

    acrobot = qshape.make_vec("acrobot", 2).single_observation_space
    high = (1.0, 1.0, 1.0, 1.0, float(np.float32(4 * math.pi)), float(np.float32(9 * math.pi)))
    assert acrobot == {"type": "Box", "low": tuple(-h for h in high), "high": high, "shape": (6,),
                       "dtype": "float32"}
    assert qshape.make_vec("acrobot", 2, precision="double").single_observation_space["high"][4] == 4 * math.pi
    assert qshape.make_vec("pendulum", 2).single_observation_space["high"] == (1.0, 1.0, 8.0)
    for task in TASKS:  # plain data
        env = qshape.make_vec(task, 1)
        json.dumps([env.single_observation_space, env.single_action_space])


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("task", ["acrobot", "pendulum"])
def test_observations_stay_inside_the_observation_space(task, precision):
    env = qshape.make_vec(task, 64, seed=3, precision=precision)
    space = env.single_observation_space
    low, high = np.array(space["low"]), np.array(space["high"])
    obs = env.reset()
    actions = random_actions(env, 300, np.random.default_rng(4))
    speeds = []
    for row in actions:
        assert obs.dtype == np.dtype(space["dtype"]) and obs.shape == (64,) + space["shape"]
        assert ((obs >= low) & (obs <= high)).all()
        speeds.append(np.abs(obs[:, -1]).max())
        obs, reward, terminated, truncated, _ = env.step(as_actions(env, row))
        assert reward.dtype == obs.dtype and terminated.dtype == truncated.dtype == np.bool_
    assert max(speeds) > 0.1 * high[-1]  # the bounds were approached, not trivially kept


@pytest.mark.parametrize("copy", [True, False])
def test_bad_discrete_actions_raise_value_error_and_leave_the_batch_unchanged(copy):
    env, twin = qshape.make_vec("acrobot", 4, seed=2, copy=copy), qshape.make_vec("acrobot", 4, seed=2)
    env.reset(), twin.reset()
    before = env.obs_feature_major.copy()
    cases = [
        (np.zeros(3, np.int64), r"shape \(4,\).*got \(3,\)"),
        (np.zeros((4, 1), np.int64), r"got \(4, 1\)"),
        (np.zeros(4, np.float64), "integer action indices.*float64"),
        (np.zeros(4, np.float32), "integer action indices.*float32"),
        (np.zeros(4, bool), "integer action indices.*bool"),
        (np.array([0, 1, 2, 3]), r"action 3 of env 3 .*Discrete\{-1, 0, 1\}.*valid indices 0\.\.2"),
        (np.array([0, -1, 0, 0]), r"action -1 of env 1"),
        (np.array([0, 7, -1, 9]), r"action 7 of env 1 "),  # the first one outside
        (np.array([0, 0, 0, 2 ** 40]), r"action 1099511627776 of env 3"),
        (np.array([0, 0, 0, 2 ** 64 - 1], np.uint64), r"action 18446744073709551615 of env 3"),
        (np.array([0, 0, 0, 2 ** 32]), r"action 4294967296 of env 3"),  # would be 0 as int32
        ("abcd", "integer action indices"),
        (None, "integer action indices"),
        (3, r"got \(\)"),
    ]
    for actions, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    assert_bits_equal(env.obs_feature_major, before, "obs after refused steps")
    good = np.array([0, 1, 2, 0], np.int32)  # any integer dtype, and lists, are fine
    for actions in (good, good.tolist(), good.astype(np.uint8)):
        got, want = env.step(actions), twin.step(good.astype(np.int64))
        for k in range(4):
            assert_bits_equal(got[k], want[k], "step after refused steps")


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")  # numpy's, casting 1e300 to float32
@pytest.mark.parametrize("copy", [True, False])
@pytest.mark.parametrize("precision", ["float", "double"])
def test_bad_continuous_actions_raise_value_error_and_leave_the_batch_unchanged(precision, copy):
    env = qshape.make_vec("pendulum", 4, seed=2, precision=precision, copy=copy)
    twin = qshape.make_vec("pendulum", 4, seed=2, precision=precision)
    env.reset(), twin.reset()
    before = env.obs_feature_major.copy()
    real = np.float32 if precision == "float" else np.float64
    cases = [
        (np.zeros(3, real), r"shape \(4,\) or \(4, 1\).*got \(3,\)"),
        (np.zeros((4, 2), real), r"got \(4, 2\)"),
        (np.zeros((1, 4), real), r"got \(1, 4\)"),
        (np.zeros(4, np.int64), "float torques.*int64"),
        (np.zeros(4, bool), "float torques.*bool"),
        (np.array([0, np.nan, 0, 0], real), "env 1 is nan"),
        (np.array([0, 0, np.inf, 0], real), "env 2 is inf"),
        (np.array([0, 0, 0, -np.inf], np.float64), "env 3 is -inf"),
        (np.array([0, 0, 0, np.nan], np.float16), "env 3"),
        (None, "float torques"),
    ]
    if precision == "float":
        cases.append((np.array([0, 1e300, 0, 0]), r"env 1 is 1e\+300, not finite as float32"))
    for actions, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    assert_bits_equal(env.obs_feature_major, before, "obs after refused steps")
    torques = np.array([0.5, -1.0, 2.5, -3.0], real)
    for actions in (torques[:, None], torques.tolist(), torques.astype(np.float64), np.repeat(torques, 2)[::2]):
        got, want = env.step(actions), twin.step(torques)
        for k in range(4):
            assert_bits_equal(got[k], want[k], "step after refused steps")


def test_step_before_reset_raises():
    env = qshape.make_vec("acrobot", 2)
    with pytest.raises(RuntimeError, match=r"reset\(\) before step"):
        env.step(np.zeros(2, np.int64))
    with pytest.raises(RuntimeError, match=r"reset\(\) before set_state"):
        env.set_state(0, [0.0, 0.0, 0.0, 0.0])


def test_make_vec_refuses_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown.*'acrobat'.*acrobot-restricted"):
        qshape.make_vec("acrobat", 2)
    for kwargs, message in [({"num_envs": 0}, "num_envs must be >= 1, got 0"),
                            ({"num_envs": -3}, "got -3"),
                            ({"seed": -1}, r"seed must be in \[0, 2\*\*64\)"),
                            ({"seed": 2 ** 64}, "seed must be in"),
                            ({"seed": 1.5}, "seed must be an integer"),
                            ({"precision": "half"}, "precision must be 'float'.*got 'half'"),
                            ({"threads": 0}, "threads must be >= 1")]:
        with pytest.raises(ValueError, match=message):
            qshape.make_vec("pendulum", **{"num_envs": 2, **kwargs})
    assert qshape.make_vec("pendulum", 2, seed=2 ** 64 - 1).seed == 2 ** 64 - 1
    assert qshape.make_vec("pendulum", 2, seed=np.int64(3)).seed == 3
    env = qshape.make_vec("pendulum", 2)
    with pytest.raises(ValueError, match="threads must be >= 1"):
        env.threads = 0
    env.threads = 2
    assert env.threads == 2
    with pytest.raises(FileNotFoundError, match="task file"):
        qshape.make_vec("pendulum", 2, tasks=tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[task.x]\nenv = \"pendulum\"\nintervals = [[0.0, 3.0]]\n")
    with pytest.raises(ValueError, match="bad.toml:"):
        qshape.make_vec("x", 2, tasks=bad)


def test_user_tasks_come_from_task_files(data_dir):
    tasks = data_dir / "tasks" / "example.toml"
    positive = qshape.make_vec("pendulum-positive", 3, tasks=tasks)
    assert positive.single_action_space["low"] == (0.5,)
    assert qshape.make_vec("acrobot-strong", 3, tasks=[str(tasks)]).single_action_space["torques"] == [-2.0, 0.0, 2.0]
    with pytest.raises(ValueError, match="pendulum-positive"):
        qshape.make_vec("pendulum-positive", 3)
    # The torque reaching the pendulum is clipped into [0.5, 2]: a negative command pushes like 0.5.
    a, b = qshape.make_vec("pendulum-positive", 3, tasks=tasks), qshape.make_vec("pendulum", 3)
    a.reset(), b.reset()
    assert_bits_equal(a.step(np.full(3, -2.0, np.float32))[0], b.step(np.full(3, 0.5, np.float32))[0], "clipped")


def test_set_state_checks_its_arguments():
    env = qshape.make_vec("pendulum", 4)
    env.reset()
    env.set_state(3, [0.5, -1.0])
    assert env.state()[3].tolist() == [np.float32(0.5), -1.0]
    np.testing.assert_allclose(env.obs_feature_major[:, 3], [np.cos(0.5), np.sin(0.5), -1.0], rtol=1e-6)
    with pytest.raises(IndexError, match="env 4 is not in a batch of 4"):
        env.set_state(4, [0.0, 0.0])
    with pytest.raises(IndexError):
        env.set_state(-1, [0.0, 0.0])
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.set_state(0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        env.set_state(0, [np.nan, 0.0])


def test_obs_feature_major_is_a_read_only_view_without_a_copy():
    env = qshape.make_vec("acrobot", 5, seed=1)
    obs = env.reset()
    view = env.obs_feature_major
    assert view.shape == (6, 5) and view.dtype == np.float32 and not view.flags.writeable
    assert_bits_equal(view, obs.T, "view after reset")
    with pytest.raises(ValueError):
        view[0, 0] = 1.0
    address = view.__array_interface__["data"][0]
    assert env.obs_feature_major.__array_interface__["data"][0] == address
    obs1 = env.step(np.zeros(5, np.int64))[0]
    kept = obs1.copy()
    assert_bits_equal(view, obs1.T, "view after a step")  # the batch's own column, overwritten by the step
    obs2 = env.step(np.full(5, 2, np.int64))[0]
    assert_bits_equal(obs1, kept, "a step's obs")  # step() returns copies
    assert not np.array_equal(obs1, obs2)
    del env
    gc.collect()
    assert_bits_equal(view, obs2.T, "view of a dropped batch")  # the view keeps the batch alive


def test_repr_and_properties():
    env = qshape.make_vec("acrobot-restricted", 3, seed=4, precision="double", threads=2)
    assert repr(env) == ("qshape.VecEnv(task='acrobot-restricted', num_envs=3, seed=4, precision='double', "
                         "threads=2, copy=True)")
    assert env.copy and not qshape.make_vec("acrobot", 3, copy=False).copy
    assert (env.family, env.obs_dim, env.time_limit) == ("acrobot", 6, 500)
    assert "pendulum-disjoint" in qshape.task_names()


def address(array):
    return array.__array_interface__["data"][0]


@pytest.mark.parametrize("precision", ["float", "double"])
@pytest.mark.parametrize("task", ["acrobot", "pendulum"])
def test_views_equal_the_copies_bit_for_bit(task, precision):
    copies = qshape.make_vec(task, 7, seed=13, precision=precision)
    views = qshape.make_vec(task, 7, seed=13, precision=precision, copy=False)
    assert copies.copy and not views.copy
    real = np.dtype(np.float32 if precision == "float" else np.float64)
    obs = views.reset()
    assert_bits_equal(obs, copies.reset(), "reset")
    assert obs.shape == (7, views.obs_dim) and obs.strides == (real.itemsize, 7 * real.itemsize)
    assert np.shares_memory(obs, views.obs_feature_major)
    first = None
    steps = views.time_limit + 40  # every env ends an episode and runs into the next
    actions = random_actions(views, steps, np.random.default_rng(6))
    ended = 0
    for t in range(steps):
        got, want = views.step(as_actions(views, actions[t])), copies.step(as_actions(copies, actions[t]))
        for k, name in enumerate(("obs", "reward", "terminated", "truncated")):
            assert_bits_equal(got[k], want[k], f"{name} at step {t}")
        assert got[0].strides == obs.strides and got[0].flags.f_contiguous and got[1].strides == (real.itemsize,)
        assert got[2].strides == got[3].strides == (1,)
        assert set(got[4]) == set(want[4])
        if want[4]:
            ended += want[4]["_final_obs"].sum()
            for key in ("final_obs", "_final_obs", "_final_info", "_episode"):
                assert_bits_equal(got[4][key], want[4][key], f"{key} at step {t}")
            for key in ("r", "l"):
                assert_bits_equal(got[4]["episode"][key], want[4]["episode"][key], f"episode {key} at step {t}")
        # Every call returns the same arrays, over the same memory.
        first = first or got[:4]
        assert all(a is b for a, b in zip(got[:4], first))
        assert address(got[0]) == address(obs)
    assert ended >= 7
    assert views.reset() is obs
    assert_bits_equal(obs, copies.reset(), "a later reset")


@pytest.mark.parametrize("task", ["acrobot", "pendulum"])
def test_a_view_is_overwritten_by_the_next_step_and_reset(task):
    env, twin = qshape.make_vec(task, 6, seed=2, copy=False), qshape.make_vec(task, 6, seed=2)
    obs = env.reset()
    start = twin.reset()
    actions = random_actions(env, 2, np.random.default_rng(3))
    first = env.step(as_actions(env, actions[0]))[:4]
    want_first = twin.step(as_actions(twin, actions[0]))[:4]
    assert_bits_equal(obs, want_first[0], "the reset's view after a step")
    assert not np.array_equal(want_first[0], start)
    env.step(as_actions(env, actions[1]))
    want_second = twin.step(as_actions(twin, actions[1]))[:4]
    for got, want, name in zip(first, want_second, ("obs", "reward", "terminated", "truncated")):
        assert_bits_equal(got, want, f"the first step's {name} after the second step")
    assert not np.array_equal(want_second[0], want_first[0])
    env.reset()
    assert_bits_equal(first[0], twin.reset(), "a step's obs after reset()")


def test_views_are_read_only():
    env = qshape.make_vec("pendulum", 4, copy=False)
    obs = env.reset()
    obs, reward, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
    before = [a.copy() for a in (obs, reward, terminated, truncated)]
    for array, value in ((obs, 1.0), (reward, 1.0), (terminated, True), (truncated, True)):
        assert not array.flags.writeable and not array.flags.owndata
        with pytest.raises(ValueError, match="read-only"):
            array[0] = value
        with pytest.raises(ValueError, match="read-only"):
            array += array
        with pytest.raises(ValueError):
            array.flags.writeable = True
    for got, want in zip((obs, reward, terminated, truncated), before):
        assert_bits_equal(got, want, "a view after refused writes")


@pytest.mark.parametrize("which", [0, 1, 2, 3])  # obs, reward, terminated, truncated
@pytest.mark.parametrize("task", ["acrobot", "pendulum"])
def test_a_view_outlives_its_vec_env(task, which):
    env = qshape.make_vec(task, 3000, seed=4, copy=False)
    env.reset()
    actions = random_actions(env, env.time_limit, np.random.default_rng(5))  # the last step truncates
    for row in actions[:-1]:
        env.step(as_actions(env, row))
    if task == "acrobot":  # every third env upright: terminated by the last step (the pendulum never is)
        for i in range(0, env.num_envs, 3):
            env.set_state(i, [np.pi, 0.0, 0.0, 0.0])
    step = env.step(as_actions(env, actions[-1]))
    assert step[3].any() and (step[2].any() or task == "pendulum")
    view = step[which]  # alone: any other view, or obs_feature_major, would keep the batch alive too
    kept = view.copy()
    del env, step
    gc.collect()
    # Batches of the same size would reuse freed memory and overwrite it.
    others = [qshape.make_vec(task, 3000, seed=s) for s in range(4)]
    for other in others:
        other.reset()
    assert_bits_equal(view, kept, "a view of a dropped batch")
