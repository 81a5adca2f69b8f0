#!/usr/bin/env python3
"""Validates a qshape run file with h5py only (no qshape) and prints its key
numbers as JSON.

    check_run_file.py RUN.h5 [--obs X1,X2,... ...] [--same-as OTHER.h5]

Checks the layout documented in docs/hdf5_layout.md ("Run file"): root
attributes, /model/<net> self-describing MLPs, /curves/train, /curves/eval and
the optional /replay group, with their dtypes, shapes and the consistency of
their values. Exits 1 with "check_run_file: <problem>" on stderr if the file
does not conform; otherwise prints one JSON object on stdout:

    format, version, task, algo, method, seed, status, total_steps, updates,
    task_definition ({name, env, kind, torques | intervals} from /task, or null),
    config (the settings, parsed from TOML), num_episodes, sum_episode_return,
    sum_episode_length, eval_steps, eval_episodes, final_eval_mean,
    networks: {name: {layer_sizes, layer_shapes, embedding_layer}},
    replay: {size, capacity, position, obs_dim, truncated, terminated} or null

With --obs (repeatable), also "q": for each observation (rounded to float32,
as qshape stores them) the Q-values of /model/q_network recomputed with
numpy (float64 arithmetic on the stored float32 weights: y = W @ x + b per
layer, ReLU on every layer but the last), and "q_scale": the same forward
pass with |W|, |b| and |x| (units cut by a ReLU dropped), which bounds the
rounding error of a float32 evaluation (about n * 2^-24 * q_scale).

With --same-as, also "differences": every dataset or attribute (wall-clock
times excepted) whose dtype, shape or value differs between the two files,
or that only one of them has; [] if they hold the same data bit for bit.

Sums and means are computed left to right in float64, as qshape computes
them (std::accumulate), so they compare exactly with its numbers.
"""

import argparse
import json
import sys

import h5py
import numpy as np

try:
    import tomllib
except ImportError:  # Python < 3.11: skip the config checks
    tomllib = None

RUN_FORMAT = "qshape-run"
RUN_VERSIONS = (1, 2)  # version 2: actor-critic networks read scaled actions
REPLAY_FORMAT = "qshape-replay"
WALL_TIME = {"/wall_time", "/curves/train/wall_time"}


class Invalid(Exception):
    pass


def require(condition, message):
    if not condition:
        raise Invalid(message)


def attr(node, name, kind):
    """The attribute `name` of `node`, checked to be of `kind`: 'str', 'int', 'float' or 'ints'."""
    require(name in node.attrs, f"{node.name}: missing attribute '{name}'")
    value = node.attrs[name]
    if kind == "str":
        require(isinstance(value, str), f"{node.name}: attribute '{name}' is {type(value).__name__}, expected str")
    elif kind == "int":
        require(isinstance(value, np.integer) and value.dtype == np.int64,
                f"{node.name}: attribute '{name}' is {getattr(value, 'dtype', type(value))}, expected int64")
        value = int(value)
    elif kind == "float":
        require(isinstance(value, np.floating) and value.dtype == np.float64,
                f"{node.name}: attribute '{name}' is {getattr(value, 'dtype', type(value))}, expected float64")
        value = float(value)
    elif kind == "ints":
        require(isinstance(value, np.ndarray) and value.dtype == np.int64 and value.ndim == 1,
                f"{node.name}: attribute '{name}' must be a 1-D int64 array")
        value = [int(v) for v in value]
    return value


def dataset(group, name, dtype, shape):
    """The dataset group/name, checked to have `dtype` and `shape` (None entries match any size)."""
    require(name in group, f"{group.name}: missing dataset '{name}'")
    d = group[name]
    require(isinstance(d, h5py.Dataset), f"{d.name} is not a dataset")
    require(d.dtype == np.dtype(dtype), f"{d.name} has dtype {d.dtype}, expected {dtype}")
    require(len(d.shape) == len(shape) and all(e is None or e == s for e, s in zip(shape, d.shape)),
            f"{d.name} has shape {d.shape}, expected {tuple('n' if e is None else e for e in shape)}")
    return d[()]


def group(parent, name):
    require(name in parent and isinstance(parent[name], h5py.Group), f"{parent.name}: missing group '{name}'")
    return parent[name]


def left_to_right_sum(values):
    total = 0.0
    for v in values:
        total += float(v)
    return total


def check_mlp(g):
    sizes = attr(g, "layer_sizes", "ints")
    require(len(sizes) >= 2 and all(s >= 1 for s in sizes), f"{g.name}: bad layer_sizes {sizes}")
    require(attr(g, "hidden_activation", "str") == "relu", f"{g.name}: hidden_activation must be 'relu'")
    require(attr(g, "output_activation", "str") == "linear", f"{g.name}: output_activation must be 'linear'")
    layers = len(sizes) - 1
    embedding = attr(g, "embedding_layer", "int")
    require(embedding == layers - 2, f"{g.name}: embedding_layer {embedding}, expected {layers - 2}")
    names = [f"layer_{k}" for k in range(layers)]
    require(sorted(g.keys()) == sorted(names), f"{g.name}: members {sorted(g.keys())}, expected {names}")
    weights = []
    for k in range(layers):
        layer = group(g, f"layer_{k}")
        w = dataset(layer, "weight", "float32", (sizes[k + 1], sizes[k]))
        b = dataset(layer, "bias", "float32", (sizes[k + 1],))
        require(np.all(np.isfinite(w)) and np.all(np.isfinite(b)), f"{layer.name}: non-finite parameters")
        weights.append((w, b))
    return sizes, embedding, weights


def forward(weights, obs):
    """Q(obs) in float64 from the float32 weights, and the same pass on absolute values."""
    x = np.asarray(obs, dtype=np.float32).astype(np.float64)  # qshape's observations are float32
    scale = np.abs(x)
    for k, (w, b) in enumerate(weights):
        w64, b64 = w.astype(np.float64), b.astype(np.float64)
        x = w64 @ x + b64
        scale = np.abs(w64) @ scale + np.abs(b64)
        if k + 1 < len(weights):
            scale = np.where(x > 0, scale, 0.0)  # a unit cut by ReLU contributes no error
            x = np.maximum(x, 0.0)
    return x, scale


def check_replay(g, obs_dim, discrete):
    require(attr(g, "qshape_format", "str") == REPLAY_FORMAT, f"{g.name}: qshape_format must be '{REPLAY_FORMAT}'")
    require(attr(g, "qshape_format_version", "int") == 1, f"{g.name}: unsupported qshape_format_version")
    capacity, size, position = attr(g, "capacity", "int"), attr(g, "size", "int"), attr(g, "position", "int")
    require(attr(g, "obs_dim", "int") == obs_dim, f"{g.name}: obs_dim differs from the observation size of the networks")
    kind, action_dim = attr(g, "action_kind", "str"), attr(g, "action_dim", "int")
    require(kind == ("discrete" if discrete else "continuous"), f"{g.name}: action_kind '{kind}' does not fit the algo")
    require(action_dim >= 1 and (not discrete or action_dim == 1), f"{g.name}: bad action_dim {action_dim}")
    potentials = attr(g, "potentials", "int")
    require(0 <= size <= capacity and 0 <= position < capacity and (size == capacity or position == size),
            f"{g.name}: inconsistent size {size}, position {position}, capacity {capacity}")
    dataset(g, "obs", "float32", (size, obs_dim))
    dataset(g, "next_obs", "float32", (size, obs_dim))
    if discrete:
        dataset(g, "actions", "int32", (size,))
    else:
        dataset(g, "actions", "float32", (size, action_dim))
    dataset(g, "rewards", "float32", (size,))
    terminated = dataset(g, "terminated", "uint8", (size,))
    truncated = dataset(g, "truncated", "uint8", (size,))
    require(np.all(terminated <= 1) and np.all(truncated <= 1), f"{g.name}: flags must be 0 or 1")
    if potentials:
        dataset(g, "phi", "float32", (size,))
        dataset(g, "phi_next", "float32", (size,))
    return {"size": size, "capacity": capacity, "position": position, "obs_dim": obs_dim,
            "terminated": int(terminated.sum()), "truncated": int(truncated.sum())}


def check_task(g, task_name):
    """The /task group: the task's definition (absent from older run files)."""
    name, env, kind = attr(g, "name", "str"), attr(g, "env", "str"), attr(g, "kind", "str")
    require(name == task_name, f"{g.name}: name '{name}', the root attribute task is '{task_name}'")
    expected = {"acrobot": "discrete", "pendulum": "continuous"}
    require(env in expected, f"{g.name}: unknown env '{env}'")
    require(kind == expected[env], f"{g.name}: kind '{kind}' for env '{env}', expected '{expected[env]}'")
    if kind == "discrete":
        require(sorted(g.keys()) == ["torques"], f"{g.name}: members {sorted(g.keys())}, expected ['torques']")
        torques = dataset(g, "torques", "float64", (None,))
        require(len(torques) >= 1 and len(set(torques.tolist())) == len(torques), f"{g.name}: bad torque table")
        return {"name": name, "env": env, "kind": kind, "torques": [float(t) for t in torques]}
    require(sorted(g.keys()) == ["intervals"], f"{g.name}: members {sorted(g.keys())}, expected ['intervals']")
    intervals = dataset(g, "intervals", "float64", (None, 2))
    require(len(intervals) >= 1 and bool(np.all(intervals[:, 0] < intervals[:, 1])) and
            bool(np.all(intervals[1:, 0] > intervals[:-1, 1])), f"{g.name}: intervals not increasing and disjoint")
    return {"name": name, "env": env, "kind": kind, "intervals": intervals.tolist()}


def check(f, obs):
    root = f["/"]
    require(attr(root, "qshape_format", "str") == RUN_FORMAT,
            f"not a qshape run file: qshape_format is not '{RUN_FORMAT}'")
    version = attr(root, "qshape_format_version", "int")
    require(version in RUN_VERSIONS, f"run file version {version}, this script reads {RUN_VERSIONS}")
    info = {"format": RUN_FORMAT, "version": version}
    for name in ("task", "algo", "method", "status"):
        info[name] = attr(root, name, "str")
    require(info["status"] == "complete", f"status is '{info['status']}'")
    info["seed"] = attr(root, "seed", "int")
    info["total_steps"] = attr(root, "total_steps", "int")
    info["updates"] = attr(root, "updates", "int")
    wall_time = attr(root, "wall_time", "float")
    require(wall_time >= 0, "negative wall_time")
    require(info["total_steps"] >= 1 and info["updates"] >= 0, "bad total_steps or updates")
    config_text = attr(root, "config", "str")
    info["config"] = tomllib.loads(config_text) if tomllib else None
    require(set(root.keys()) <= {"model", "optimizer", "curves", "replay", "task"},
            f"unexpected members {sorted(root.keys())}")
    info["task_definition"] = check_task(group(root, "task"), info["task"]) if "task" in root else None
    require(sorted(group(root, "curves").keys()) == ["eval", "train"], "/curves must hold exactly eval and train")

    networks = {}
    model = group(root, "model")
    # DQN stores /model/q_network; the actor-critic algorithms their actor and critics.
    required = {"dqn": ["q_network"], "td3": ["actor", "critic_0"], "ddpg": ["actor", "critic_0"]}
    require(info["algo"] in required, f"unknown algo '{info['algo']}'")
    for name in required[info["algo"]]:
        require(name in model, f"/model has no {name}")
    q_weights = None
    for name in model:
        sizes, embedding, weights = check_mlp(group(model, name))
        networks[name] = {"layer_sizes": sizes, "embedding_layer": embedding,
                          "layer_shapes": [list(w.shape) for w, _ in weights]}
        if name == "q_network":
            q_weights = weights
    if "optimizer" in root:  # the Adam state of every network, shaped as /model
        optimizer = group(root, "optimizer")
        require(sorted(optimizer.keys()) == sorted(model.keys()), "/optimizer does not hold every network of /model")
        for name in optimizer:
            state = group(optimizer, name)
            require(attr(state, "step", "int") >= 0, f"/optimizer/{name}: negative step")
            require(sorted(state.keys()) == ["exp_avg", "exp_avg_sq"], f"/optimizer/{name} members {sorted(state.keys())}")
            shapes = networks[name]["layer_shapes"]
            for moment in ("exp_avg", "exp_avg_sq"):
                for k, (rows, cols) in enumerate(shapes):
                    w = dataset(group(state, moment), f"layer_{k}/weight", "float32", (rows, cols))
                    b = dataset(group(state, moment), f"layer_{k}/bias", "float32", (rows,))
                    require(np.all(np.isfinite(w)) and np.all(np.isfinite(b)), f"/optimizer/{name}/{moment}: non-finite")
                    if moment == "exp_avg_sq":
                        require(np.all(w >= 0) and np.all(b >= 0), f"/optimizer/{name}/exp_avg_sq: negative")

    train = group(root, "curves/train")
    require(sorted(train.keys()) == ["end_step", "episode_length", "episode_return", "wall_time"],
            f"/curves/train members {sorted(train.keys())}")
    returns = dataset(train, "episode_return", "float64", (None,))
    e = len(returns)
    lengths = dataset(train, "episode_length", "int64", (e,))
    end_steps = dataset(train, "end_step", "int64", (e,))
    wall = dataset(train, "wall_time", "float64", (e,))
    require(np.all(lengths >= 1), "an episode of length < 1")
    require(np.all(np.diff(end_steps) >= 0), "end_step decreases")
    require(e == 0 or (end_steps[0] >= lengths[0] and end_steps[-1] <= info["total_steps"]), "end_step out of range")
    require(int(lengths.sum()) <= info["total_steps"], "episode lengths sum past total_steps")
    require(np.all(np.diff(wall) >= 0) and np.all(wall >= 0), "wall_time decreases")
    require(np.all(np.isfinite(returns)), "non-finite episode return")

    ev = group(root, "curves/eval")
    require(sorted(ev.keys()) == ["mean_return", "returns", "step"], f"/curves/eval members {sorted(ev.keys())}")
    steps = dataset(ev, "step", "int64", (None,))
    v = len(steps)
    require(v >= 1, "no evaluation (the final one is always written)")
    means = dataset(ev, "mean_return", "float64", (v,))
    eval_returns = dataset(ev, "returns", "float64", (v, None))
    k = eval_returns.shape[1]
    require(k >= 1, "evaluations of zero episodes")
    require(np.all(np.diff(steps) > 0) and steps[0] >= 1, "evaluation steps must increase")
    require(steps[-1] == info["total_steps"], "the last evaluation is not at total_steps")
    for i in range(v):
        require(means[i] == left_to_right_sum(eval_returns[i]) / k, f"mean_return[{i}] is not the mean of returns[{i}]")

    if info["config"] is not None and info["algo"] == "dqn":
        c = info["config"]
        require(c["net_arch"] == networks["q_network"]["layer_sizes"][1:-1], "config net_arch != the Q-network")
        require(c["eval_episodes"] == k, "config eval_episodes != evaluation width")
        require(info["total_steps"] >= c["total_timesteps"] and info["total_steps"] % c["n_envs"] == 0,
                "total_steps does not fit total_timesteps and n_envs")

    info.update({
        "num_episodes": e,
        "sum_episode_return": left_to_right_sum(returns),
        "sum_episode_length": int(lengths.sum()),
        "eval_steps": [int(s) for s in steps],
        "eval_episodes": k,
        "final_eval_mean": float(means[-1]),
        "networks": networks,
        "replay": check_replay(group(root, "replay"), min(n["layer_sizes"][0] for n in networks.values()),
                               info["algo"] == "dqn")
        if "replay" in root else None,
    })
    if obs:
        require(q_weights is not None, "--obs needs a /model/q_network")
        info["q"], info["q_scale"] = [], []
        for x in obs:
            require(len(x) == networks["q_network"]["layer_sizes"][0], f"--obs {x} has the wrong length")
            q, scale = forward(q_weights, x)
            info["q"].append([float(v) for v in q])
            info["q_scale"].append([float(v) for v in scale])
    return info


def differences(a, b):
    """Paths of datasets and attributes that differ between files a and b (wall-clock times excepted)."""
    found = []

    def items(f):
        out = {}

        def visit(name, obj):
            out["/" + name] = obj
        out["/"] = f["/"]
        f.visititems(visit)
        return out

    ia, ib = items(a), items(b)
    for path in sorted(set(ia) | set(ib)):
        if path not in ia or path not in ib:
            found.append(f"{path}: only in one file")
            continue
        x, y = ia[path], ib[path]
        if isinstance(x, h5py.Dataset) != isinstance(y, h5py.Dataset):
            found.append(f"{path}: dataset in one file, group in the other")
            continue
        if isinstance(x, h5py.Dataset) and path not in WALL_TIME:
            if x.dtype != y.dtype or x.shape != y.shape:
                found.append(f"{path}: dtype/shape {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
            elif x[()].tobytes() != y[()].tobytes():
                found.append(f"{path}: values differ")
        for name in sorted(set(x.attrs) | set(y.attrs)):
            full = (path.rstrip("/") + "/" + name)
            if full in WALL_TIME:
                continue
            if name not in x.attrs or name not in y.attrs:
                found.append(f"{full}: attribute only in one file")
            elif not np.array_equal(np.asarray(x.attrs[name]), np.asarray(y.attrs[name])) or \
                    np.asarray(x.attrs[name]).dtype != np.asarray(y.attrs[name]).dtype:
                found.append(f"{full}: attribute differs")
    return found


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--obs", action="append", default=[],
                        help="comma-separated observation for the Q-network forward pass (repeatable)")
    parser.add_argument("--same-as", help="another run file to compare dataset by dataset")
    args = parser.parse_args()
    obs = [[float(x) for x in text.split(",")] for text in args.obs]
    try:
        with h5py.File(args.run, "r") as f:
            info = check(f, obs)
            if args.same_as:
                with h5py.File(args.same_as, "r") as other:
                    info["differences"] = differences(f, other)
    except Invalid as problem:
        print(f"check_run_file: {args.run}: {problem}", file=sys.stderr)
        return 1
    except (OSError, KeyError) as problem:
        print(f"check_run_file: {args.run}: {problem}", file=sys.stderr)
        return 1
    json.dump(info, sys.stdout, sort_keys=True)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
