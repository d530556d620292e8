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


# ---------------------------------------------------------------------------------------------------------------
# the single-world path (scalar Python over the same tables) and the per-agent batched path
# ---------------------------------------------------------------------------------------------------------------
def run_one(world: GridWorld, steps: int, seed: int, use_step_one) -> list[tuple]:
    """Step a one-world set with random actions, choosing per step between step_one and step."""
    rng = np.random.default_rng(seed)
    world.reset(rng)
    record = []
    for t in range(steps):
        actions = rng.integers(0, 5, (1, world.num_agents))
        if use_step_one(t):
            rewards, team, terminated, truncated = world.step_one(actions[0].tolist())
            rewards = np.float32(team) if world.shared_reward else np.array(rewards, np.float32)
        else:
            result = world.step(actions)
            rewards = result.team_rewards[0] if world.shared_reward else result.agent_rewards[0]
            terminated, truncated = bool(result.terminated[0]), bool(result.truncated[0])
        record.append((world.pos.copy(), world.obs.copy(), world.state(), rewards, terminated, truncated))
        if terminated or truncated:
            world.reset(rng)
    return record


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize(("size", "num_agents"), [(10, 2), (3, 3), (6, 4), (5, 8), (40, 2)])
@pytest.mark.parametrize(("shared_reward", "obs_dtype"), [(True, "float32"), (False, "uint8"), (True, "bool")])
def test_single_world_path_steps_exactly_as_the_batched_one(world_class, size, num_agents, shared_reward, obs_dtype):
    kwargs = dict(size=size, num_agents=num_agents, max_cycles=20, shared_reward=shared_reward, obs_dtype=obs_dtype)
    batched = run_one(world_class(1, **kwargs), 300, seed=3, use_step_one=lambda t: False)
    scalar = run_one(world_class(1, **kwargs), 300, seed=3, use_step_one=lambda t: True)
    mixed = run_one(world_class(1, **kwargs), 300, seed=3, use_step_one=lambda t: (t // 7) % 2 == 0)
    for a, b, c in zip(batched, scalar, mixed, strict=True):
        for x, y, z in zip(a, b, c, strict=True):
            np.testing.assert_array_equal(x, y)
            np.testing.assert_array_equal(x, z)


def test_single_world_path_refuses_a_batch():
    world = HiddenGoalWorld(2, size=4)
    world.reset(np.random.default_rng(0))
    with pytest.raises(ValueError, match="one world"):
        world.step_one([0, 0])


def naive_moves(size: int, pos: list[int], actions: list[int]) -> list[int]:
    """The movement rule from the spec, one agent at a time over (row, col)."""
    pos = list(pos)
    for i, action in enumerate(actions):
        row, col = divmod(pos[i], size)
        d_row, d_col = ((0, 0), (-1, 0), (0, 1), (1, 0), (0, -1))[action]
        target = (row + d_row) * size + col + d_col
        if action and 0 <= row + d_row < size and 0 <= col + d_col < size and target not in pos:
            pos[i] = target
    return pos


@pytest.mark.parametrize(("size", "num_agents"), [(3, 4), (4, 8), (10, 3), (40, 8)])
def test_apply_moves_is_the_sequential_rule(size, num_agents):
    rng = np.random.default_rng(size * num_agents)
    pos = np.stack([rng.choice(size * size, num_agents, replace=False) for _ in range(500)])
    actions = rng.integers(0, 5, pos.shape)
    expected = [naive_moves(size, p, a) for p, a in zip(pos.tolist(), actions.tolist())]
    np.testing.assert_array_equal(apply_moves(move_table(size), pos, actions), expected)


@pytest.mark.parametrize(("size", "num_agents"), [(3, 4), (10, 3), (12, 8), (40, 8), (200, 3)])
def test_take_turns_in_the_compact_dtype_is_the_rule_and_says_who_moved(size, num_agents):
    from commgrid.core import cell_dtype, take_turns

    rng = np.random.default_rng(size)
    pos = np.stack([rng.choice(size * size, num_agents, replace=False) for _ in range(500)])
    actions = rng.integers(0, 5, pos.shape)
    expected = [naive_moves(size, p, a) for p, a in zip(pos.tolist(), actions.tolist())]
    targets = move_table(size)[pos, actions].T
    dtype = cell_dtype(size * size)
    assert np.dtype(dtype).itemsize < 8
    cells, moved = take_turns(targets, pos.T, dtype)
    assert cells.dtype == np.int64
    np.testing.assert_array_equal(cells.T, expected)
    np.testing.assert_array_equal(moved.astype(bool), cells != pos.T)
    np.testing.assert_array_equal(take_turns(targets, pos.T)[0], cells)  # int64 throughout


def test_cell_dtype_holds_every_cell():
    from commgrid.core import cell_dtype

    for cells in (4, 100, 128, 129, 1600, 32768, 32769, 40000):
        assert np.iinfo(cell_dtype(cells)).max >= cells - 1
    assert cell_dtype(128) == np.int8 and cell_dtype(129) == np.int16


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
def test_one_hot_writes_in_chunks_keep_the_planes(world_class, monkeypatch):
    from commgrid import core

    reference = run(world_class(16, size=5, num_agents=3, max_cycles=12), 60, seed=4)
    monkeypatch.setattr(core, "ONE_HOT_CHUNK", 7)  # many chunks, one ending inside a world's entries
    chunked_world = world_class(16, size=5, num_agents=3, max_cycles=12)
    for mine, theirs in zip(reference, run(chunked_world, 60, seed=4), strict=True):
        np.testing.assert_array_equal(mine[1], theirs[1])
    np.testing.assert_array_equal(chunked_world.observations(np.arange(16)), chunked_world.obs)


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize("num_worlds", [1, 16])
def test_resets_that_zero_whole_planes_equal_resets_that_clear_the_old_entries(world_class, num_worlds, monkeypatch):
    from commgrid import core

    kwargs = {"size": 5, "num_agents": 3, "max_cycles": 12, "obstacle_density": 0.2}
    monkeypatch.setattr(core, "DENSE_CLEAR_ENTRIES", 0)  # every reset clears the old episode's entries
    reference = run(world_class(num_worlds, **kwargs), 60, seed=5)
    monkeypatch.setattr(core, "DENSE_CLEAR_ENTRIES", 1 << 30)  # every reset zeroes its worlds' planes
    for mine, theirs in zip(reference, run(world_class(num_worlds, **kwargs), 60, seed=5), strict=True):
        np.testing.assert_array_equal(mine[1], theirs[1])


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize("num_worlds", [1, 16])
def test_a_reset_of_every_world_equals_a_reset_by_their_indices(world_class, num_worlds):
    # reset(rng) indexes the worlds with a slice (views), reset(rng, indices) with an index array (copies)
    kwargs = {"size": 6, "num_agents": 3, "max_cycles": 9, "obstacle_density": 0.2}
    records = []
    for every_world in (None, np.arange(num_worlds)):
        world, rng, record = world_class(num_worlds, **kwargs), np.random.default_rng(3), []
        for _ in range(4):
            world.reset(rng, every_world)
            for _ in range(5):
                result = world.step(rng.integers(0, 5, (num_worlds, 3)))
                record.append((world.pos.copy(), world.goal.copy(), world.obs.copy(), world.state(), result.rewards))
        records.append(record)
    for by_slice, by_index in zip(*records, strict=True):
        for x, y in zip(by_slice, by_index, strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize("kwargs", [{"size": 10}, {"size": 20, "num_agents": 3}, {"size": 8, "obstacle_density": 0.25}])
def test_a_whole_reset_after_single_world_steps_leaves_the_batched_step_exact(world_class, kwargs):
    # such a reset skips rebuilding what step_one leaves stale for the batched step: the placement rewrites it
    def play(single_world_episodes: list[bool]) -> list[tuple]:
        world, rng, record = world_class(1, max_cycles=6, **kwargs), np.random.default_rng(7), []
        world.reset(rng)
        for single_world in single_world_episodes:
            for _ in range(6):
                actions = rng.integers(0, 5, (1, world.num_agents))
                if single_world:
                    rewards = np.array(world.step_one(actions[0].tolist())[0], np.float32)
                else:
                    rewards = world.step(actions).agent_rewards[0]
                record.append((world.pos.copy(), world.obs.copy(), world.state(), rewards))
            world.reset(rng)
        return record

    alternating = play([True, False] * 5)
    for x, y in zip(play([False] * 10), alternating, strict=True):
        for a, b in zip(x, y, strict=True):
            np.testing.assert_array_equal(a, b)


def assert_uniform_over_distinct_tuples(draws: np.ndarray, cells: int) -> None:
    n = len(draws)
    ordered = np.sort(draws, axis=1)
    assert (ordered[:, 1:] != ordered[:, :-1]).all() and draws.min() >= 0 and draws.max() < cells
    # every column is uniform over the cells: its chi-square statistic within 5 sd of its mean, cells - 1
    for column in draws.T:
        counts = np.bincount(column, minlength=cells)
        chi2 = ((counts - n / cells) ** 2 / (n / cells)).sum()
        assert abs(chi2 - (cells - 1)) < 5 * np.sqrt(2 * (cells - 1))
    # two columns are as a uniform draw of distinct pairs: P(second = first + 1 mod cells) = 1 / (cells - 1)
    hits = np.mean((draws[:, 0] + 1) % cells == draws[:, 1])
    p = 1 / (cells - 1)
    assert abs(hits - p) < 5 * np.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize(("cells", "count"), [(100, 4), (9, 4), (1600, 16)])
def test_distinct_cells_are_uniform_over_distinct_tuples(cells, count):
    from commgrid.core import distinct_cells

    assert_uniform_over_distinct_tuples(distinct_cells(np.random.default_rng(cells), 20000, cells, count), cells)


@pytest.mark.parametrize(("cells", "count"), [(100, 4), (16, 3)])
def test_one_world_at_a_time_draws_distinct_cells_uniformly(cells, count):
    """A single world's reset checks its rows in Python: the same distribution, one world per call."""
    from commgrid.core import distinct_cells

    rng = np.random.default_rng(cells + 1)
    draws = np.concatenate([distinct_cells(rng, 1, cells, count) for _ in range(20000)])
    assert_uniform_over_distinct_tuples(draws, cells)


def test_tables_are_shared_and_freed(monkeypatch):
    import gc

    from commgrid import core

    monkeypatch.setattr(core, "_RECENT", __import__("collections").deque(maxlen=0))
    worlds = [HiddenGoalWorld(1, size=size) for size in (5, 6, 7, 8, 9) for _ in range(12)]
    tables = {id(world._joint) for world in worlds}
    assert len(tables) == 5  # one table per size, not one per world
    assert worlds[0]._joint is HiddenGoalWorld(3, size=5)._joint
    del worlds
    gc.collect()
    assert not [key for key in core._SHARED if key[0] == "joint" and key[1] in (5, 6, 7, 8, 9)]


def test_search_memory_grows_with_the_cells():
    world = CoordinatedSearchWorld(1, size=60)
    table_bytes = sum(value.nbytes for value in vars(world).values() if isinstance(value, np.ndarray))
    assert table_bytes < 200 * 60 * 60 * 8  # the old observer x goal visibility table alone was 60**4 bytes


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
def test_a_world_too_large_for_memory_is_refused_at_once(world_class):
    import tracemalloc

    tracemalloc.start()  # numpy reports its allocations to tracemalloc: a refusal must come before any table
    try:
        with pytest.raises(ValueError, match=r"would need about [\d.]+ GiB"):
            world_class(1, size=10000)
        with pytest.raises(ValueError, match="GiB"):
            world_class(10**9, size=10)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize("obs_dtype", ["uint8", "bool", np.uint8, np.bool_])
def test_observation_dtypes_hold_the_same_planes(world_class, obs_dtype):
    reference = run(world_class(8, size=6, max_cycles=20), 100, seed=2)
    other_world = world_class(8, size=6, max_cycles=20, obs_dtype=obs_dtype)
    assert other_world.obs.dtype == np.dtype(obs_dtype) and other_world.state().dtype == np.dtype(obs_dtype)
    for mine, theirs in zip(reference, run(other_world, 100, seed=2), strict=True):
        np.testing.assert_array_equal(mine[0], theirs[0])
        np.testing.assert_array_equal(mine[1], theirs[1].astype(np.float32))
    assert other_world.obs.nbytes * 4 == world_class(8, size=6).obs.nbytes


def test_bad_observation_dtype():
    with pytest.raises(ValueError, match="obs_dtype must be one of 'float32', 'uint8', 'bool', got 'float64'"):
        HiddenGoalWorld(1, obs_dtype="float64")
    with pytest.raises(TypeError, match="obs_dtype"):
        HiddenGoalWorld(1, obs_dtype=3)


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
def test_observations_of_some_worlds_equal_the_live_planes(world_class):
    world = world_class(6, size=5, num_agents=3, max_cycles=10)
    rng = np.random.default_rng(0)
    world.reset(rng)
    for _ in range(30):
        world.step(rng.integers(0, 5, (6, 3)))
        for worlds in (np.arange(6), np.array([4, 1]), np.array([], dtype=np.int64)):
            np.testing.assert_array_equal(world.observations(worlds), world.obs[worlds])
            state = world.state(worlds)
            for m, w in enumerate(worlds):
                for i in range(3):
                    assert state[m, 2 * i].reshape(-1).nonzero()[0].tolist() == [world.pos[w, i]]
                    assert state[m, 2 * i + 1].reshape(-1).nonzero()[0].tolist() == [world.goal[w, i]]


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize("size", [10, 20])  # with and without the joint table
def test_a_world_pickled_between_single_world_steps_continues_identically(world_class, size):
    world = world_class(1, size=size)
    rng = np.random.default_rng(0)
    world.reset(rng)
    for _ in range(5):
        world.step_one(rng.integers(0, 5, 2).tolist())
    copy = pickle.loads(pickle.dumps(world))
    for _ in range(20):
        actions = rng.integers(0, 5, (1, 2))
        np.testing.assert_array_equal(world.step(actions).rewards, copy.step(actions).rewards)
        assert world.step_one(actions[0].tolist()) == copy.step_one(actions[0].tolist())
        np.testing.assert_array_equal(world.obs, copy.obs)
        np.testing.assert_array_equal(world.pos, copy.pos)


# ---------------------------------------------------------------------------------------------------------------
# obstacles
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
@pytest.mark.parametrize(("size", "num_agents", "density"), [(10, 2, 0.2), (6, 3, 0.3), (20, 4, 0.1)])
def test_obstacles_are_never_entered_and_the_map_is_connected_and_observed(world_class, size, num_agents, density):
    from commgrid.core import free_cells_connected, well_formed

    world = world_class(32, size=size, num_agents=num_agents, max_cycles=15, obstacle_density=density)
    assert world.num_obstacles == round(density * size * size) and world.obstacle_planes == 1
    rng = np.random.default_rng(1)
    world.reset(rng)
    blocked_by_obstacles = 0
    for _ in range(120):
        cells = world._obstacle_cells
        assert free_cells_connected(size, cells).all() and well_formed(size, cells, world.goal).all()
        assert world.obstacles.sum(axis=1).tolist() == [world.num_obstacles] * 32
        assert not world.obstacles[np.arange(32)[:, None], world.pos].any()
        assert not world.obstacles[np.arange(32)[:, None], world.goal].any()
        maps = world.obs[:, :, -1].reshape(32, num_agents, -1)
        np.testing.assert_array_equal(maps, np.repeat(world.obstacles[:, None], num_agents, axis=1))
        np.testing.assert_array_equal(world.state()[:, -1].reshape(32, -1), world.obstacles)
        np.testing.assert_array_equal(world.observations(np.arange(32)), world.obs)
        before = world.pos.copy()
        actions = rng.integers(0, 5, (32, num_agents))
        targets = move_table(size)[before, actions]
        result = world.step(actions)
        into_obstacle = world.obstacles[np.arange(32)[:, None], targets]
        assert not result.moved[into_obstacle].any()
        blocked_by_obstacles += into_obstacle.sum()
        done = np.flatnonzero(result.terminated | result.truncated)
        if done.size:
            world.reset(rng, done)
    assert blocked_by_obstacles > 100


@pytest.mark.parametrize("world_class", [HiddenGoalWorld, CoordinatedSearchWorld])
def test_single_world_path_with_obstacles_steps_as_the_batched_one(world_class):
    kwargs = dict(size=8, num_agents=3, max_cycles=20, obstacle_density=0.25)
    batched = run_one(world_class(1, **kwargs), 300, seed=3, use_step_one=lambda t: False)
    scalar = run_one(world_class(1, **kwargs), 300, seed=3, use_step_one=lambda t: t % 3 > 0)
    for a, b in zip(batched, scalar, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_obstacles_can_be_placed_and_apply_moves_respects_them():
    world = HiddenGoalWorld(1, size=3, obstacle_density=0.12)  # one obstacle
    world.place([[0, 8]], [[2, 6]], obstacles=[[1]])
    result = world.step(np.array([[2, 0]]))  # agent 0 moves east into the obstacle
    assert world.pos.tolist() == [[0, 8]] and result.blocked.tolist() == [[True, False]]
    with pytest.raises(ValueError, match="obstacles"):
        world.place([[0, 8]], [[2, 6]], obstacles=[[8]])
    with pytest.raises(ValueError, match="obstacles must be cells shaped"):
        world.place([[0, 8]], [[2, 6]], obstacles=[[1, 2]])
    obstacles = np.zeros((1, 9), dtype=bool)
    obstacles[0, 1] = True
    moved = apply_moves(move_table(3), np.array([[0, 8]]), np.array([[2, 1]]), obstacles)
    assert moved.tolist() == [[0, 5]]


@pytest.mark.parametrize(
    ("density", "error", "match"),
    [(-0.1, ValueError, "obstacle_density must be >= 0.0"), (0.31, ValueError, "obstacle_density must be <= 0.3"),
     ("dense", TypeError, "obstacle_density"), (True, TypeError, "obstacle_density")],
)
def test_bad_obstacle_density(density, error, match):
    with pytest.raises(error, match=match):
        HiddenGoalWorld(1, obstacle_density=density)


def test_obstacles_leave_room_for_the_agents():
    with pytest.raises(ValueError, match="free cells"):
        HiddenGoalWorld(1, size=3, num_agents=4, obstacle_density=0.2)
