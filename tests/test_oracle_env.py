"""The oracle through the real envs: its episode lengths there equal its own simulation's, episode by episode."""

from __future__ import annotations

import numpy as np
import pytest

from commgrid import GridVectorEnv, HiddenGoal, make_parallel
from commgrid.oracle import oracle_actions, simulate_oracle


@pytest.mark.parametrize(("size", "num_agents"), [(10, 2), (5, 3)])
def test_oracle_lengths_through_the_batched_env(size, num_agents):
    episodes = 1000
    venv = GridVectorEnv(HiddenGoal, episodes, size=size, num_agents=num_agents)
    venv.reset(seed=0)
    lengths = np.zeros(episodes, dtype=np.int64)
    running = np.ones(episodes, dtype=bool)
    for _ in range(256):
        *_, info = venv.step(oracle_actions(size, venv.world.pos, venv.world.goal))
        if "final_index" in info:
            first = info["final_index"][running[info["final_index"]]]
            lengths[first] = info["episode"]["length"][running[info["final_index"]]]
            assert info["episode"]["success"][running[info["final_index"]]].all()
            running[first] = False
        if not running.any():
            break
    np.testing.assert_array_equal(lengths, simulate_oracle(size, num_agents, episodes, seed=0))


def test_oracle_through_the_parallel_env():
    env = make_parallel("commgrid/CoordinatedSearch-v0")
    lengths = []
    for seed in range(200):
        env.reset(seed=seed)
        steps = 0
        while env.agents:
            actions = oracle_actions(10, env.world.pos[0], env.world.goal[0])
            _, _, terms, _, _ = env.step(dict(zip(env.agents, actions.tolist())))
            steps += 1
        assert all(terms.values())
        lengths.append(steps)
    assert 7.5 < np.mean(lengths) < 9.7  # 8.57 ± 0.07 over 2000 episodes; 200 here give a s.e. of about 0.23


@pytest.mark.parametrize(("num_agents", "density"), [(2, 0.2), (3, 0.1), (4, 0.1)])
def test_oracle_plans_around_obstacles_and_solves_every_episode(num_agents, density):
    episodes, size = 300, 10
    venv = GridVectorEnv(HiddenGoal, episodes, size=size, num_agents=num_agents, obstacle_density=density)
    venv.reset(seed=1)
    lengths = np.zeros(episodes, dtype=np.int64)
    running = np.ones(episodes, dtype=bool)
    for _ in range(256):
        world = venv.world
        actions = oracle_actions(size, world.pos, world.goal, world.obstacles)
        targets = world.move_table[world.pos, actions]
        assert not world.obstacles[np.arange(episodes)[:, None], targets].any()  # it never walks into an obstacle
        *_, info = venv.step(actions)
        if "final_index" in info:
            first = info["final_index"][running[info["final_index"]]]
            assert info["episode"]["success"][running[info["final_index"]]].all()
            lengths[first] = info["episode"]["length"][running[info["final_index"]]]
            running[first] = False
        if not running.any():
            break
    assert not running.any()  # every episode solved
    expected = simulate_oracle(size, num_agents, episodes, seed=1, obstacle_density=density)
    np.testing.assert_array_equal(lengths, expected)
