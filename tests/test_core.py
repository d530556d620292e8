"""The batched core's tables: the joint-move table and the reward table agree with the rules they tabulate."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from commgrid.core import (
    GridWorld,
    RewardConfig,
    apply_moves,
    joint_moves,
    move_codes,
    move_table,
    padded_cells,
    relative_rewards,
    step_rewards,
)
from commgrid.tasks import CoordinatedSearchWorld, HiddenGoalWorld


def run(world: GridWorld, steps: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    """Step ``world`` with random actions, resetting finished worlds, and record everything a step gives."""
    rng = np.random.default_rng(seed)
    world.reset(rng)
    record = []
    for _ in range(steps):
        result = world.step(rng.integers(0, 5, (world.num_worlds, world.num_agents)))
        record.append((world.pos.copy(), world.obs.copy(), result.rewards, result.terminated, result.truncated,
                       result.moved, result.blocked))
        done = np.flatnonzero(result.terminated | result.truncated)
        if done.size:
            world.reset(rng, done)
    return record


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize(("size", "num_agents"), [(10, 2), (4, 3), (2, 2)])
@pytest.mark.parametrize("shared_reward", [True, False])
def test_joint_table_steps_exactly_as_the_rules(world_class, size, num_agents, shared_reward, monkeypatch):
    assert_paths_agree(world_class, dict(size=size, num_agents=num_agents, max_cycles=30, shared_reward=shared_reward),
                       monkeypatch)


def test_joint_table_steps_exactly_as_the_rules_for_one_searcher(monkeypatch):
    assert_paths_agree(CoordinatedSearchWorld, dict(size=5, num_agents=1, max_cycles=30), monkeypatch)


def assert_paths_agree(world_class: type[GridWorld], kwargs: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    tabulated = world_class(16, **kwargs)
    monkeypatch.setattr(GridWorld, "joint_table_limit", 0)
    computed = world_class(16, **kwargs)
    assert tabulated._joint is not None and computed._joint is None
    for with_table, with_rules in zip(run(tabulated, 600, seed=1), run(computed, 600, seed=1), strict=True):
        for a, b in zip(with_table, with_rules, strict=True):
            np.testing.assert_array_equal(a, b)


def test_joint_table_is_used_only_when_small_and_is_shared():
    assert HiddenGoalWorld(1, size=10, num_agents=2)._joint is joint_moves(10, 2)
    assert HiddenGoalWorld(1, size=6, num_agents=4)._joint is None  # 36**4 * 5**4 entries
    assert HiddenGoalWorld(1, size=12, num_agents=2)._joint is not None  # 144**2 * 25 <= 2**19
    assert HiddenGoalWorld(1, size=13, num_agents=2)._joint is None  # 169**2 * 25 > 2**19
    table = joint_moves(3, 2)
    assert all(not array.flags.writeable for array in table)
    assert table.next_pos.shape == (81 * 25, 2) and table.num_joint_actions == 25


def test_joint_table_entries_are_apply_moves():
    size, k = 5, 2
    table = joint_moves(size, k)
    rng = np.random.default_rng(0)
    pos = np.stack([rng.choice(size * size, k, replace=False) for _ in range(2000)])
    actions = rng.integers(0, 5, pos.shape)
    entry = pos @ table.cell_weights * table.num_joint_actions + actions @ table.action_weights
    expected = apply_moves(move_table(size), pos, actions)
    np.testing.assert_array_equal(table.next_pos[entry], expected)
    np.testing.assert_array_equal(table.next_row[entry], expected @ table.cell_weights * table.num_joint_actions)
    np.testing.assert_array_equal(table.move_code[entry], move_codes(size, pos, actions, expected != pos))


@pytest.mark.parametrize("size", [2, 5, 10])
def test_reward_table_is_step_rewards_of_the_manhattan_distances(size):
    config = RewardConfig(idle_penalty=-0.7, blocked_penalty=-0.9, move_penalty=-0.25, progress_bonus=0.3,
                          goal_reward=1.5)
    rng = np.random.default_rng(size)
    cells = rng.integers(0, size * size, 5000)
    goals = rng.integers(0, size * size, 5000)
    actions = rng.integers(0, 5, 5000)
    after = move_table(size)[cells, actions]
    moved = (after != cells) & (rng.random(5000) < 0.8)  # some moves blocked by a neighbour
    after = np.where(moved, after, cells)

    def manhattan(a, b):
        return np.abs(a // size - b // size) + np.abs(a % size - b % size)

    expected = step_rewards(config, actions, moved, manhattan(cells, goals), manhattan(after, goals))
    offset = 10 * ((size - 1) * 2 * size - padded_cells(size)[goals])
    np.testing.assert_array_equal(relative_rewards(size, config)[move_codes(size, cells, actions, moved) + offset],
                                  expected)


def test_step_rewards_cases():
    config = RewardConfig()
    actions = np.array([0, 0, 3, 1, 2, 2])
    moved = np.array([False, False, False, True, True, True])
    d_before = np.array([0, 4, 2, 1, 5, 5])
    d_after = np.array([0, 4, 2, 0, 4, 6])
    got = step_rewards(config, actions, moved, d_before, d_after)
    np.testing.assert_allclose(got, [0.0, -0.4, -0.4, 0.0, -0.1, -0.5], atol=1e-7)
    assert got.dtype == np.float32


def test_pickled_world_leaves_the_shared_tables_out():
    world = HiddenGoalWorld(4)
    world.reset(np.random.default_rng(0))
    payload = pickle.dumps(world)
    assert len(payload) < 100_000  # the joint table alone is several MB
    copy = pickle.loads(payload)
    assert copy._joint is world._joint and copy._reward_table is world._reward_table
    actions = np.ones((4, 2), dtype=np.int64)
    np.testing.assert_array_equal(copy.step(actions).rewards, world.step(actions).rewards)
    np.testing.assert_array_equal(copy.obs, world.obs)
