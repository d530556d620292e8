"""The tasks' rules (commgrid.core, commgrid.tasks) against an independent model of DESIGN §3; bad arguments."""

from __future__ import annotations

import numpy as np
import pettingzoo.test as pzt
import pytest

from commgrid import CoordinatedSearch, GridVectorEnv, HiddenGoal

# ---------------------------------------------------------------------------------------------------------------
# an independent, deliberately naive model of DESIGN §3 (Python loops over (row, col) tuples)
# ---------------------------------------------------------------------------------------------------------------
STEP = {0: (0, 0), 1: (-1, 0), 2: (0, 1), 3: (1, 0), 4: (0, -1)}


def reference_step(size, pos, goals, actions, shared=True):
    """Return (new positions, rewards, all-on-goal) for one step of the rules, written from the spec."""
    pos = list(pos)
    rewards = []
    for i, action in enumerate(actions):
        r0, c0 = pos[i]
        d_before = abs(r0 - goals[i][0]) + abs(c0 - goals[i][1])
        dr, dc = STEP[action]
        target = (r0 + dr, c0 + dc)
        if action == 0:
            reward = 0.0 if pos[i] == goals[i] else -0.4
        elif not (0 <= target[0] < size and 0 <= target[1] < size) or target in pos:
            reward = -0.4
        else:
            pos[i] = target
            d_after = abs(target[0] - goals[i][0]) + abs(target[1] - goals[i][1])
            reward = 0.0 if d_after == 0 else -0.3 + 0.2 * (d_before - d_after)
        rewards.append(reward)
    if shared:
        rewards = [sum(rewards)] * len(rewards)
    return pos, rewards, all(p == g for p, g in zip(pos, goals))


def reference_obs(task, size, pos, goals, sensor_range=1):
    """Observation planes of every agent, from the spec."""
    k = len(pos)
    out = []
    for i in range(k):
        others = [j for j in range(k) if j != i]
        if task is HiddenGoal:
            planes = np.zeros((k, size, size), np.float32)
            planes[0][pos[i]] = 1
            for m, j in enumerate(others):
                planes[1 + m][goals[j]] = 1
        else:
            planes = np.zeros((2 * k, size, size), np.float32)
            for m, j in enumerate([i, *others]):
                planes[2 * m][pos[j]] = 1
                if max(abs(pos[i][0] - goals[j][0]), abs(pos[i][1] - goals[j][1])) <= sensor_range:
                    planes[2 * m + 1][goals[j]] = 1
        out.append(planes)
    return out


def positions_of(env):
    return [tuple(rc) for rc in env.world.positions()[0].tolist()]


def goals_of(env):
    return [tuple(rc) for rc in env.world.goals()[0].tolist()]


# ---------------------------------------------------------------------------------------------------------------
# observation semantics, scripted rewards, episode end
# ---------------------------------------------------------------------------------------------------------------
def place(env, positions, goals):
    """Put agents and goals at the given (row, col) cells and rewrite the observation."""
    size = env.world.size
    env.world.place([[r * size + c for r, c in positions]], [[r * size + c for r, c in goals]])


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
@pytest.mark.parametrize(("size", "num_agents"), [(10, 2), (4, 3), (6, 4)])
def test_rules_match_independent_model(task, size, num_agents):
    env = task(size=size, num_agents=num_agents, max_cycles=60)
    rng = np.random.default_rng(123)
    steps = 0
    for episode in range(6):
        obs, _ = env.reset(seed=episode)
        goals = goals_of(env)
        pos = positions_of(env)
        assert len(set(pos)) == num_agents and len(set(goals)) == num_agents and not set(pos) & set(goals)
        while env.agents:
            for agent, expected in zip(env.possible_agents, reference_obs(task, size, pos, goals)):
                np.testing.assert_array_equal(obs[agent], expected)
            actions = rng.integers(0, 5, num_agents).tolist()
            pos, rewards, done = reference_step(size, pos, goals, actions)
            obs, got_rewards, terms, truncs, _ = env.step(dict(zip(env.possible_agents, actions)))
            steps += 1
            assert positions_of(env) == pos
            assert len(set(pos)) == num_agents
            np.testing.assert_allclose(list(got_rewards.values()), rewards, atol=1e-6)
            assert all(t is done for t in terms.values())
            assert all(t is (not done and bool(env.world.steps[0] == 60)) for t in truncs.values())
    assert steps > 100


def test_hidden_goal_agent_never_sees_own_goal_nor_others():
    env = HiddenGoal(size=10, num_agents=3)
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for i, agent in enumerate(env.possible_agents):
            planes = obs[agent]
            own_goal = env.world.goal[0, i]
            others_pos = np.delete(env.world.pos[0], i)
            assert planes[0].reshape(-1)[env.world.pos[0, i]] == 1 and planes[0].sum() == 1
            assert planes[1:].reshape(2, -1)[:, own_goal].sum() == 0
            assert planes.reshape(3, -1)[:, others_pos].sum() == 0
            assert planes[1:].sum() == 2


def test_search_goal_visible_only_within_sensor_range():
    env = CoordinatedSearch(size=8, sensor_range=1)
    env.reset(seed=0)
    place(env, [(3, 3), (7, 7)], [(4, 4), (0, 0)])
    obs = env._observations()
    assert obs["agent_0"][1, 4, 4] == 1  # own goal diagonal-adjacent: visible
    assert obs["agent_1"][1].sum() == 0  # agent_1's goal far away
    assert obs["agent_1"][3, 4, 4] == 0  # agent_0's goal is far from agent_1
    assert obs["agent_1"][2, 3, 3] == 1  # but agent_1 sees agent_0's position
    env.step({"agent_0": 1, "agent_1": 0})  # agent_0 to (2, 3): goal (4, 4) now at Chebyshev distance 2
    obs = env._observations()
    assert obs["agent_0"][1].sum() == 0


@pytest.mark.parametrize(
    ("positions", "goals", "actions", "expected"),
    [
        ([(0, 0), (5, 5)], [(0, 3), (9, 9)], [0, 0], [-0.4, -0.4]),  # idle
        ([(0, 3), (5, 5)], [(0, 3), (9, 9)], [0, 0], [0.0, -0.4]),  # staying on the goal
        ([(0, 0), (5, 5)], [(0, 3), (9, 9)], [1, 4], [-0.4, -0.5]),  # off the grid; moving away
        ([(0, 0), (5, 5)], [(0, 3), (9, 9)], [2, 3], [-0.1, -0.1]),  # progress
        ([(0, 2), (5, 5)], [(0, 3), (9, 9)], [2, 0], [0.0, -0.4]),  # onto the goal
        ([(0, 0), (0, 1)], [(0, 3), (9, 9)], [2, 0], [-0.4, -0.4]),  # into an occupied cell
        ([(0, 0), (0, 1)], [(0, 3), (9, 9)], [0, 4], [-0.4, -0.4]),  # agent 1 into agent 0
        ([(0, 1), (0, 2)], [(0, 3), (9, 9)], [2, 3], [-0.4, -0.1]),  # agent 0 moves first: blocked by agent 1
    ],
)
def test_scripted_rewards(positions, goals, actions, expected):
    env = HiddenGoal(size=10, shared_reward=False)
    env.reset(seed=0)
    place(env, positions, goals)
    _, rewards, *_ = env.step(dict(zip(env.possible_agents, actions)))
    np.testing.assert_allclose(list(rewards.values()), expected, atol=1e-6)
    shared = HiddenGoal(size=10)
    shared.reset(seed=0)
    place(shared, positions, goals)
    _, rewards, *_ = shared.step(dict(zip(shared.possible_agents, actions)))
    np.testing.assert_allclose(list(rewards.values()), [sum(expected)] * 2, atol=1e-6)


def test_agent_moves_into_cell_just_vacated():
    env = HiddenGoal(size=10)
    env.reset(seed=0)
    place(env, [(0, 1), (0, 0)], [(0, 3), (9, 9)])
    env.step({"agent_0": 2, "agent_1": 2})  # agent 0 leaves (0, 1) first, so agent 1 may take it
    assert positions_of(env) == [(0, 2), (0, 1)]


def test_termination_and_truncation():
    env = HiddenGoal(size=10, max_cycles=3)
    env.reset(seed=0)
    place(env, [(0, 2), (5, 4)], [(0, 3), (5, 5)])
    _, _, terms, truncs, _ = env.step({"agent_0": 2, "agent_1": 0})
    assert terms == {"agent_0": False, "agent_1": False} and env.agents
    _, _, terms, truncs, _ = env.step({"agent_0": 0, "agent_1": 2})
    assert terms == {"agent_0": True, "agent_1": True} and truncs == {"agent_0": False, "agent_1": False}
    assert env.agents == []
    env.reset(seed=1)
    for _ in range(3):
        _, _, terms, truncs, _ = env.step({"agent_0": 0, "agent_1": 0})
    assert truncs == {"agent_0": True, "agent_1": True} and not any(terms.values()) and env.agents == []
    with pytest.raises(ValueError, match="reset"):
        env.step({"agent_0": 0, "agent_1": 0})


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"size": 1}, ValueError, "size must be >= 2, got 1"),
        ({"size": 2.5}, TypeError, "size must be an int, got 2.5"),
        ({"size": 3, "num_agents": 5}, ValueError, "num_agents=5"),
        ({"max_cycles": -3}, ValueError, "max_cycles must be >= 1, got -3"),
        ({"num_agents": 0}, ValueError, "num_agents must be >= "),
        ({"idle_penalty": "big"}, TypeError, "idle_penalty"),
        ({"shared_reward": 1}, TypeError, "shared_reward"),
        ({"render_mode": "pygame"}, ValueError, "pygame"),
        ({"no_such_argument": 1}, TypeError, "no_such_argument"),
    ],
)
def test_bad_arguments(task, kwargs, error, match):
    with pytest.raises(error, match=match):
        task(**kwargs)


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
def test_obstacle_setting_passes_the_checkers_and_adds_one_last_plane(task):
    env = task(obstacle_density=0.2)
    pzt.parallel_api_test(env, num_cycles=200)
    k = env.world.num_agents
    planes = (k if task is HiddenGoal else 2 * k) + 1
    assert env.observation_space("agent_0").shape == (planes, 10, 10) and env.state_space.shape == (2 * k + 1, 10, 10)
    obs, _ = env.reset(seed=0)
    for agent in env.agents:
        np.testing.assert_array_equal(obs[agent][-1].reshape(-1), env.world.obstacles[0])
    text = task(obstacle_density=0.2, render_mode="ansi")
    text.reset(seed=0)
    assert text.render().count("#") == 20
    venv = GridVectorEnv(task, 4, obstacle_density=0.2)
    vobs, _ = venv.reset(seed=0)
    assert vobs.shape == (4, k, planes, 10, 10) and venv.state().shape == (4, 2 * k + 1, 10, 10)


@pytest.mark.parametrize("task", [HiddenGoal, CoordinatedSearch])
@pytest.mark.parametrize("obs_dtype", ["uint8", "bool"])
def test_observation_dtype_on_both_faces(task, obs_dtype):
    env, venv = task(size=5, obs_dtype=obs_dtype), GridVectorEnv(task, 2, size=5, obs_dtype=obs_dtype)
    obs, _ = env.reset(seed=0)
    vobs, _ = venv.reset(seed=0)
    assert env.observation_space("agent_0").dtype == np.dtype(obs_dtype) == venv.single_observation_space.dtype
    assert obs["agent_0"].dtype == np.dtype(obs_dtype) and vobs.dtype == np.dtype(obs_dtype)
    assert env.state().dtype == np.dtype(obs_dtype) and env.state_space.dtype == np.dtype(obs_dtype)
    assert all(env.observation_space(agent).contains(obs[agent]) for agent in obs)
    float_env = task(size=5)
    float_obs, _ = float_env.reset(seed=0)
    for _ in range(50):
        assert all(np.array_equal(obs[a].astype(np.float32), float_obs[a]) for a in obs)
        actions = {agent: 2 for agent in env.agents}
        obs, *_ = env.step(actions)
        float_obs, *_ = float_env.step(actions)
        if not env.agents:
            obs, _ = env.reset()
            float_obs, _ = float_env.reset()
