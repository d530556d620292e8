"""The gymnasium joint view (commgrid.joint): gymnasium's checker on every task id, and bad joint actions refused."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import commgrid
from commgrid import ENV_IDS, CoordinatedSearch, HiddenGoal

TASKS = {"commgrid/HiddenGoal-v0": HiddenGoal, "commgrid/CoordinatedSearch-v0": CoordinatedSearch}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_joint_view(env_id):
    env = gymnasium.make(f"commgrid:{env_id}", size=6)
    check_env(env.unwrapped, skip_render_check=True)
    assert isinstance(env.unwrapped.parallel_env, TASKS[env_id])
    assert env.unwrapped.parallel_env.world.size == 6
    obs, _ = env.reset(seed=3)
    _, reward, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.int64))
    assert reward == pytest.approx(-0.8) and not terminated and not truncated
    assert set(obs) == {"agent_0", "agent_1"}


@pytest.mark.parametrize(
    ("action", "error", "match"),
    [
        ([1.7, 3.99], TypeError, r"float64 in \[1\.7, 3\.99\]"),
        (np.array([1.0, 2.0]), TypeError, "float64"),
        (["1", "2"], TypeError, r"\['1', '2'\]"),
        ("12", TypeError, "'12'"),
        ([True, False], TypeError, r"bool in \[True, False\]"),
        (np.array([1, None], dtype=object), TypeError, r"action\[1\] must be an int, got None"),
        (np.array([1, True], dtype=object), TypeError, r"action\[1\] must be an int, got True"),
        ([1, 5], ValueError, r"action\[1\] must be in \[0, 5\), got 5"),
        ([-1, 0], ValueError, r"action\[0\] must be in \[0, 5\), got -1"),
        ([1], ValueError, r"shape \(2,\)"),
        ([[1, 2]], ValueError, r"shape \(2,\)"),
    ],
)
def test_joint_view_refuses_bad_actions_and_leaves_the_episode_unchanged(action, error, match):
    env = commgrid.JointEnv(HiddenGoal(size=5))
    reference = commgrid.JointEnv(HiddenGoal(size=5))
    env.reset(seed=3)
    reference.reset(seed=3)
    with pytest.raises(error, match=match):
        env.step(action)
    for good in ([1, 2], np.array([3, 0], dtype=np.uint8), (np.int64(4), np.array(1)), np.array([2, 2], dtype=object)):
        mine, theirs = env.step(good), reference.step([int(a) for a in good])
        assert mine[1:4] == theirs[1:4]
        assert all(np.array_equal(mine[0][agent], theirs[0][agent]) for agent in mine[0])
