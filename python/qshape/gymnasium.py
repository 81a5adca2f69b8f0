"""qshape batches as real gymnasium.vector.VectorEnv objects (docs/python.md).

Importing this module needs no Gymnasium; make_vec imports it when called.
"""

import numpy as np

from ._qshape import make_vec as _make_batch


def _space(gym, description):
    """A Gymnasium space from the plain-data description of a qshape batch."""
    if description["type"] == "Discrete":
        return gym.spaces.Discrete(description["n"], start=description["start"])
    return gym.spaces.Box(np.array(description["low"]), np.array(description["high"]),
                          shape=tuple(description["shape"]), dtype=description["dtype"])


def make_vec(task, num_envs, seed=0, precision="float", threads=1, tasks=None, copy=True):
    """A gymnasium.vector.VectorEnv over qshape.make_vec(task, num_envs, ...), autoreset mode SAME_STEP.

    reset(seed=S) starts a new batch drawn from seed S (qshape's streams, not
    Gymnasium's); reset() continues the current one. step() returns what the
    batch's step() does: with copy=False (Gymnasium's copy argument of its
    vector envs) read-only views valid until the next step() or reset().
    Raises ImportError if Gymnasium is not installed.
    """
    try:
        import gymnasium as gym
        from gymnasium.vector import AutoresetMode, VectorEnv
        from gymnasium.vector.utils import batch_space
    except ImportError as error:
        raise ImportError("qshape.gymnasium.make_vec needs Gymnasium (pip install gymnasium); "
                          "qshape.make_vec works without it") from error

    class QshapeVectorEnv(VectorEnv):
        metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

        def __init__(self):
            self._batch = _make_batch(task, num_envs, seed=seed, precision=precision, threads=threads, tasks=tasks,
                                      copy=copy)
            self.num_envs = num_envs
            self.single_observation_space = _space(gym, self._batch.single_observation_space)
            self.single_action_space = _space(gym, self._batch.single_action_space)
            self.observation_space = batch_space(self.single_observation_space, num_envs)
            self.action_space = batch_space(self.single_action_space, num_envs)

        def reset(self, *, seed=None, options=None):
            if seed is not None:
                self._batch = _make_batch(task, num_envs, seed=seed, precision=precision,
                                          threads=self._batch.threads, tasks=tasks, copy=copy)
            return self._batch.reset(), {}

        def step(self, actions):
            return self._batch.step(actions)

    return QshapeVectorEnv()
