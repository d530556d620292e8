"""Tests of the registered variants beyond the paper's setting (obstacles, 3 and 4 agents), on every face."""

from __future__ import annotations

import gymnasium
import numpy as np
import pettingzoo.test as pzt  # the module, not its test_* names, so pytest collects nothing from it
import pytest
from gymnasium.utils.env_checker import check_env

import commgrid
from commgrid import VARIANT_COMM_ENV_IDS, VARIANT_ENV_IDS, VARIANTS
from commgrid.registration import PETTINGZOO_REGISTRY


def variant_of(env_id: str) -> dict:
    """The arguments a variant id fixes, read off its name."""
    return next(kwargs for name, kwargs in VARIANTS.items() if name and name in env_id)


def planes_per_agent(env_id: str) -> int:
    return 1 if "HiddenGoal" in env_id else 2


def test_every_variant_of_every_task_and_kind_is_registered():
    assert len(VARIANT_ENV_IDS) == 2 * (len(VARIANTS) - 1)
    assert len(VARIANT_COMM_ENV_IDS) == 2 * len(VARIANT_ENV_IDS)
    assert set(commgrid.ALL_IDS) == {*commgrid.ENV_IDS, *commgrid.COMM_ENV_IDS, *VARIANT_ENV_IDS, *VARIANT_COMM_ENV_IDS}
    assert "commgrid/HiddenGoalObstaclesNoisyComm-v0" in VARIANT_COMM_ENV_IDS


@pytest.mark.parametrize("env_id", VARIANT_ENV_IDS + VARIANT_COMM_ENV_IDS)
def test_variant_spaces_follow_its_setting(env_id):
    setting = variant_of(env_id)
    env = commgrid.make_parallel(env_id, size=6)
    k = setting.get("num_agents", 2)
    obstacle_plane = int(setting.get("obstacle_density", 0) > 0)
    assert len(env.possible_agents) == k
    space = env.observation_space("agent_0")
    grid = space["observation"] if "Comm" in env_id else space
    assert grid.shape == (planes_per_agent(env_id) * k + obstacle_plane, 6, 6)
    assert env.state_space.shape == (2 * k + obstacle_plane, 6, 6)
    if "Comm" in env_id:
        assert space["messages"].shape == ((k - 1) * 40,)


@pytest.mark.parametrize("env_id", VARIANT_ENV_IDS + VARIANT_COMM_ENV_IDS)
def test_variants_pass_pettingzoo_checks(env_id):
    env = commgrid.make_parallel(env_id, size=6, max_cycles=30)
    pzt.parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize("env_id", VARIANT_ENV_IDS)
def test_variant_joint_views_pass_gymnasium_checks(env_id):
    env = gymnasium.make(f"commgrid:{env_id}", size=6)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.nvec.tolist() == [5] * variant_of(env_id).get("num_agents", 2)


@pytest.mark.skipif(not PETTINGZOO_REGISTRY, reason="pettingzoo < 1.27 has no registry")
@pytest.mark.parametrize("env_id", VARIANT_COMM_ENV_IDS)
def test_variant_faces_agree_for_a_seed(env_id):
    import pettingzoo

    env = pettingzoo.make("parallel", env_id, size=5, max_cycles=20, noise=None)
    venv = commgrid.make_vector(env_id, 1, size=5, max_cycles=20, noise=None)
    obs, _ = env.reset(seed=3)
    vobs, _ = venv.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        np.testing.assert_array_equal(np.stack([obs[a]["observation"] for a in env.possible_agents]),
                                      vobs["observation"][0])
        np.testing.assert_array_equal(np.stack([obs[a]["messages"] for a in env.possible_agents]), vobs["messages"][0])
        moves = rng.integers(0, 5, len(env.possible_agents))
        bits = rng.integers(0, 2, (len(env.possible_agents), 40)).astype(bool)
        actions = {a: {"action": int(m), "message": b} for a, m, b in zip(env.possible_agents, moves, bits)}
        obs, rewards, *_ = env.step(actions)
        vobs, vrewards, *_ = venv.step(moves[None], bits[None])
        np.testing.assert_array_equal(list(rewards.values()), vrewards[0])
        if not env.agents:
            obs, _ = env.reset()


@pytest.mark.parametrize("env_id", [i for i in VARIANT_ENV_IDS if "Obstacles" in i])
def test_obstacle_variants_are_never_entered(env_id):
    env = commgrid.make_parallel(env_id)
    obs, _ = env.reset(seed=0)
    obstacles = env.state()[-1].astype(bool)
    assert obstacles.sum() == round(0.1 * 100)
    rng = np.random.default_rng(1)
    for _ in range(300):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.agents})
        if not env.agents:
            obs, _ = env.reset()
            obstacles = env.state()[-1].astype(bool)
        for agent in env.agents:
            assert not (obs[agent][0].astype(bool) & obstacles).any()
