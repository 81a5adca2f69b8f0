"""qshape.gymnasium: a real gymnasium.vector.VectorEnv where Gymnasium is installed."""

import importlib.util

import numpy as np
import pytest

import qshape
import qshape.gymnasium

HAVE_GYMNASIUM = importlib.util.find_spec("gymnasium") is not None


@pytest.mark.skipif(HAVE_GYMNASIUM, reason="Gymnasium is installed")
def test_without_gymnasium_make_vec_says_what_is_missing():
    with pytest.raises(ImportError, match="needs Gymnasium"):
        qshape.gymnasium.make_vec("acrobot", 4)


@pytest.mark.skipif(not HAVE_GYMNASIUM, reason="Gymnasium is not installed (it is not in Debian's archive)")
def test_a_vector_env_that_steps_as_the_batch():
    import gymnasium as gym

    env = qshape.gymnasium.make_vec("acrobot-restricted", 8, seed=5)
    assert isinstance(env, gym.vector.VectorEnv)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert env.single_action_space == gym.spaces.Discrete(2)
    assert env.single_observation_space.shape == (6,) and env.observation_space.shape == (8, 6)
    batch = qshape.make_vec("acrobot-restricted", 8, seed=5)
    obs, info = env.reset()
    assert info == {} and np.array_equal(obs, batch.reset())
    for _ in range(600):
        actions = env.action_space.sample()
        got, want = env.step(actions), batch.step(actions)
        for a, b in zip(got[:4], want[:4]):
            assert np.array_equal(a, b)
    reseeded, _ = env.reset(seed=5)
    assert np.array_equal(reseeded, qshape.make_vec("acrobot-restricted", 8, seed=5).reset())


@pytest.mark.skipif(not HAVE_GYMNASIUM, reason="Gymnasium is not installed (it is not in Debian's archive)")
def test_a_vector_env_of_views_steps_as_the_batch():
    env = qshape.gymnasium.make_vec("pendulum", 8, seed=5, copy=False)
    batch = qshape.make_vec("pendulum", 8, seed=5)
    obs, _ = env.reset()
    assert not obs.flags.writeable and np.array_equal(obs, batch.reset())
    for _ in range(250):
        actions = env.action_space.sample()
        got, want = env.step(actions), batch.step(actions)
        assert got[0] is obs
        for a, b in zip(got[:4], want[:4]):
            assert np.array_equal(a, b)
    reseeded, _ = env.reset(seed=6)
    assert reseeded is not obs and not reseeded.flags.writeable
