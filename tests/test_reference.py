"""The hand-coded search reference policies: deterministic, on the task's rules, at their documented levels."""

from __future__ import annotations

import numpy as np
import pytest

from commgrid.reference import SearchReferencePolicy, search_reference, simulate_search
from commgrid.tasks.coordinated_search import CoordinatedSearchWorld

# measured on 10,000 episodes of seed 0 (the module docstring); tolerances are 4 standard errors of 2,000 episodes
SWEEP_MEAN, SPLIT_MEAN, STD = 26.33, 21.30, 10.9


def test_levels_match_the_documented_means():
    levels = search_reference(episodes=2000, seed=1)
    tolerance = 4 * STD / np.sqrt(2000)
    assert abs(levels["sweep"].mean - SWEEP_MEAN) < tolerance
    assert abs(levels["split"].mean - SPLIT_MEAN) < tolerance
    assert levels["sweep"].success_rate == levels["split"].success_rate == 1.0
    assert 0.15 < levels["sweep"].standard_error < 0.35 and levels["split"].standard_error < 0.35


def test_deterministic_and_seeded():
    first, _ = simulate_search("split", episodes=300, seed=5)
    again, _ = simulate_search("split", episodes=300, seed=5)
    other, _ = simulate_search("split", episodes=300, seed=6)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_messages_never_hurt_a_single_agent_and_help_two():
    # one agent has nobody to talk to: the two policies are the same walk
    alone = [simulate_search(policy, episodes=200, seed=0, num_agents=1)[0] for policy in ("sweep", "split")]
    np.testing.assert_array_equal(*alone)
    sweep, split = (simulate_search(policy, episodes=500, seed=0)[0] for policy in ("sweep", "split"))
    assert split.mean() < sweep.mean() - 3


def test_the_sweeping_agent_sees_every_cell_before_giving_up():
    world = CoordinatedSearchWorld(num_worlds=20, size=6, num_agents=1)
    world.reset(np.random.default_rng(3))
    policy = SearchReferencePolicy(world, "sweep")
    for _ in range(60):
        world.step(policy())
        policy.update()
    assert policy.known.all() and (world.pos == world.goal).all()


def test_bad_arguments():
    with pytest.raises(ValueError, match="policy"):
        simulate_search("teleport", episodes=3, seed=0)
    with pytest.raises(TypeError, match="seed"):
        simulate_search("sweep", episodes=3, seed=1.5)
    with pytest.raises(TypeError, match="world"):
        SearchReferencePolicy("world", "sweep")
