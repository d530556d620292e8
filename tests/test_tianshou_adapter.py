"""Tianshou's own PettingZoo adapter on every registered id (skipped where tianshou is not installed).

Tianshou is not a dependency: its install pulls numba, pandas, h5py and tensorboard. Install it to run these.
"""

from __future__ import annotations

import numpy as np
import pytest

import commgrid

tianshou_env = pytest.importorskip("tianshou.env")


@pytest.mark.parametrize("env_id", [*commgrid.ENV_IDS, *commgrid.COMM_ENV_IDS])
def test_tianshou_rollout(env_id):
    env = tianshou_env.PettingZooEnv(commgrid.make_aec(env_id))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    episodes = 0
    for _ in range(600):
        assert env.observation_space.contains(obs["obs"])
        obs, rewards, terminated, truncated, _ = env.step(env.action_space.sample())
        assert len(rewards) == 2
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
    assert episodes >= 1


def test_tianshou_sees_the_message_of_the_other_agent():
    env = tianshou_env.PettingZooEnv(commgrid.make_aec("commgrid/HiddenGoalComm-v0"))
    obs, _ = env.reset(seed=0)
    assert obs["agent_id"] == "agent_0"
    message = (np.arange(40) % 3 == 0).astype(np.int8)
    env.step({"action": 0, "message": np.zeros(40, np.int8)})
    obs, *_ = env.step({"action": 0, "message": message})  # agent_1 acts last: the world steps
    assert obs["agent_id"] == "agent_0"
    np.testing.assert_array_equal(obs["obs"]["messages"], message)
