#!/usr/bin/env python3
"""Random search over linear policies on qshape batches, optionally with a shaped reward.

    PYTHONPATH=build/python /usr/bin/python3 examples/train_numpy.py [--task acrobot] [--iterations 10]
    ... --run SOURCE.h5 --z Z.h5     # objective: the return shaped by the source's potential Phi

Every iteration runs one episode in each of --envs environments of one batch,
env j acting with the current weights plus noise +-eps_j (antithetic pairs),
and moves the weights along the noise weighted by the return differences
(basic random search). With --run, the objective is the shaped return
sum_t r_t + gamma Phi(s_t+1, a_t+1) - Phi(s_t, a_t) (Phi = 0 after
termination); the printed returns are always the raw ones. Numpy only.
"""

import argparse
import time

import numpy as np

import qshape

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--task", default="acrobot", help="any task of qshape.task_names() (default acrobot)")
parser.add_argument("--envs", type=int, default=32, help="environments, an even number (default 32)")
parser.add_argument("--iterations", type=int, default=20)
parser.add_argument("--sigma", type=float, default=0.1, help="noise of the weights")
parser.add_argument("--lr", type=float, default=0.05, help="step size")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--run", help="a source's run file: shape the reward with its potential")
parser.add_argument("--z", help="the source's Z file (qshape sample-z)")
parser.add_argument("--kind", default="z", help="the potential: z, constant, shuffled, random-embedding, source-value")
parser.add_argument("--gamma", type=float, default=0.99)
args = parser.parse_args()

env = qshape.make_vec(args.task, args.envs, seed=args.seed)
space = env.single_action_space
discrete = space["type"] == "Discrete"
outputs = space["n"] if discrete else 1
potential = qshape.Potential(args.run, args.z, args.task, kind=args.kind) if args.run else None
rng = np.random.default_rng(args.seed)
weights = np.zeros((env.obs_dim, outputs))


def act(obs, w):
    """Actions of obs (n, obs_dim) under per-env weights w (n, obs_dim, outputs)."""
    y = np.einsum("nd,ndo->no", obs, w)
    return y.argmax(axis=1) if discrete else (space["high"][0] * np.tanh(y[:, 0])).astype(np.float32)


def phi(obs, actions):
    return potential.phi(obs, actions) if potential.takes_action else potential.phi(obs)


start = time.perf_counter()
for iteration in range(args.iterations):
    noise = rng.standard_normal((args.envs // 2, env.obs_dim, outputs))
    w = weights + args.sigma * np.concatenate([noise, -noise])
    obs = env.reset()
    actions = act(obs, w)
    raw, shaped = np.zeros(args.envs), np.zeros(args.envs)
    alive = np.ones(args.envs, bool)  # each env's first episode only
    for _ in range(env.time_limit):
        next_obs, reward, terminated, truncated, info = env.step(actions)
        done = terminated | truncated
        s_next = np.where(done[:, None], info["final_obs"], next_obs) if done.any() else next_obs
        next_actions = act(s_next, w)
        bonus = 0.0
        if potential:
            phi_next = np.where(terminated, 0.0, phi(s_next, next_actions))
            bonus = args.gamma * phi_next - phi(obs, actions)
        raw += alive * reward
        shaped += alive * (reward + bonus)
        alive &= ~done
        if not alive.any():
            break
        obs = next_obs  # where an episode ended: the next one's first action
        actions = act(next_obs, w) if done.any() else next_actions
    objective = shaped if potential else raw
    half = args.envs // 2
    spread = objective.std() or 1.0
    weights += args.lr / (half * spread) * np.einsum("j,jdo->do", objective[:half] - objective[half:], noise)
    line = f"iteration {iteration + 1:3d}: raw return mean {raw.mean():8.1f} best {raw.max():8.1f}"
    print(line + (f"  shaped mean {shaped.mean():8.1f}" if potential else "") +
          f"  ({time.perf_counter() - start:.1f} s)")
