"""The batched face (commgrid.vector): one world equals the PettingZoo face step for step; statistics; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from commgrid import CoordinatedSearch, GridVectorEnv, HiddenGoal


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_parallel_and_vector_faces_agree(task):
    kwargs = {"size": 5, "max_cycles": 25}
    env = task(**kwargs)
    venv = GridVectorEnv(task, num_envs=1, **kwargs)
    obs, _ = env.reset(seed=11)
    vobs, _ = venv.reset(seed=11)
    rng = np.random.default_rng(5)
    finished = 0
    for _ in range(1500):
        np.testing.assert_array_equal(np.stack(list(obs.values())), vobs[0])
        np.testing.assert_array_equal(env.state(), venv.state()[0])
        actions = rng.integers(0, 5, (1, 2))
        obs, rewards, terms, truncs, _ = env.step(dict(zip(env.possible_agents, actions[0].tolist())))
        vobs, vrewards, vterm, vtrunc, info = venv.step(actions)
        np.testing.assert_array_equal(list(rewards.values()), vrewards[0])
        assert terms["agent_0"] == vterm[0] and truncs["agent_0"] == vtrunc[0]
        if not env.agents:
            finished += 1
            np.testing.assert_array_equal(np.stack(list(obs.values())), info["final_obs"][0])
            obs, _ = env.reset()
    assert finished > 20


def test_vector_episode_statistics():
    venv = GridVectorEnv(HiddenGoal, num_envs=64, size=4, max_cycles=12)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    returns = np.zeros(64)
    lengths = np.zeros(64, dtype=int)
    seen = 0
    for _ in range(200):
        _, rewards, terminated, truncated, info = venv.step(rng.integers(0, 5, (64, 2)))
        returns += rewards[:, 0]
        lengths += 1
        if "final_index" in info:
            index = info["final_index"]
            np.testing.assert_allclose(info["episode"]["team_return"], returns[index], rtol=1e-5)
            np.testing.assert_array_equal(info["episode"]["length"], lengths[index])
            np.testing.assert_array_equal(info["episode"]["success"], terminated[index])
            assert np.all(terminated[index] | truncated[index])
            seen += len(index)
            returns[index] = 0
            lengths[index] = 0
    assert seen > 500 and lengths.max() <= 12


def test_bad_vector_input():
    venv = GridVectorEnv(HiddenGoal, num_envs=4)
    with pytest.raises(ValueError, match="reset"):
        venv.step(np.zeros((4, 2), dtype=np.int64))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        venv.step(np.zeros((3, 2), dtype=np.int64))
    with pytest.raises(TypeError, match="float"):
        venv.step(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="5"):
        venv.step(np.full((4, 2), 5))
    with pytest.raises(ValueError, match="sensor_range must be >= 0, got -1"):
        CoordinatedSearch(sensor_range=-1)
    with pytest.raises(ValueError, match="num_agents must be >= 2, got 1"):
        HiddenGoal(num_agents=1)
