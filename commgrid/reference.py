"""Hand-coded reference policies for coordinated search, played on the task's own rules.

The shortest-path oracle (:mod:`commgrid.oracle`) knows every goal, so it says nothing about search, where the goals
must first be found. These two policies give the levels a learned search policy can be read against:

- ``"sweep"`` (no communication): every agent remembers the cells it has seen (those within ``sensor_range``,
  Chebyshev, of every cell it stood on) and walks to the nearest cell it has not seen (Manhattan distance, ties to
  the lowest cell index) until it sees its own goal, then walks to the goal and stays there.
- ``"split"`` (perfect communication): the grid is cut into K vertical bands of columns, assigned to the agents in
  the order of their start columns (agents see each other, so they agree without a word). Every agent sweeps its
  own band first (then, if its goal is still unknown, the rest of the grid), and an agent that sees a partner's goal
  tells it: the partner knows its goal one step later, as a message sent at step t acts at t + 1 (DESIGN §4). The
  message is read from the world, i.e. the policy models a perfect channel.

Movement: an agent takes a Manhattan-improving move towards its target, the axis with more distance left first, the
other improving axis when that cell is occupied (by an agent that has already moved this step, or one that moves
later), else a side step, else it stays. Agents decide in agent order, as the world resolves their moves.

Measured with :func:`search_reference` (10×10, 2 agents, sensor range 1, 10,000 episodes, seed 0): ``sweep`` 26.33 ±
0.11 steps, ``split`` 21.30 ± 0.11 (mean ± standard error), every episode solved: messages can save about 20%.

Example:
    >>> levels = search_reference(episodes=200, seed=0)
    >>> sorted(levels), levels["split"].mean < levels["sweep"].mean
    (['split', 'sweep'], True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commgrid.core import move_table
from commgrid.tasks.coordinated_search import CoordinatedSearchWorld
from wrappers._checks import check_choice, check_int, check_seed

__all__ = ["POLICIES", "ReferenceLevel", "SearchReferencePolicy", "search_reference", "simulate_search"]

POLICIES = ("sweep", "split")
"""The reference policies: ``sweep`` searches alone (no messages), ``split`` divides the grid and tells goals."""

_PERPENDICULAR = np.array([[0, 0], [2, 4], [1, 3], [2, 4], [1, 3]], dtype=np.int64)
_UNREACHABLE = 1 << 20


@dataclass(frozen=True)
class ReferenceLevel:
    """The mean episode length of a reference policy.

    Args:
        policy: its name (:data:`POLICIES`).
        mean: mean episode length over the episodes.
        standard_error: standard error of that mean.
        episodes: how many episodes were played.
        success_rate: the fraction that terminated within ``max_cycles``.
    """

    policy: str
    mean: float
    standard_error: float
    episodes: int
    success_rate: float

    def __str__(self) -> str:
        return f"{self.mean:.2f} ± {self.standard_error:.2f}"


class SearchReferencePolicy:
    """A reference search policy for B worlds of :class:`~commgrid.tasks.coordinated_search.CoordinatedSearchWorld`.

    It keeps what each agent has seen and what it knows of its goal, and reads positions and goals from the world
    (goals only as far as the policy's agents could have seen or been told them). Memory: a few arrays of
    (B, K, size²).

    Args:
        world: the worlds to act in (already reset).
        policy: ``"sweep"`` or ``"split"``.

    Example:
        >>> world = CoordinatedSearchWorld(num_worlds=4, size=6)
        >>> world.reset(np.random.default_rng(0))
        >>> policy = SearchReferencePolicy(world, "split")
        >>> policy().shape
        (4, 2)
    """

    def __init__(self, world: CoordinatedSearchWorld, policy: str) -> None:
        if not isinstance(world, CoordinatedSearchWorld):
            raise TypeError(f"world must be a CoordinatedSearchWorld, got {type(world).__name__}")
        self.policy = check_choice("policy", policy, POLICIES)
        self.world = world
        size, cells = world.size, world.size**2
        self._moves = move_table(size)
        rows, cols = np.divmod(np.arange(cells), size)
        self._rows, self._cols = rows, cols
        b, k = world.num_worlds, world.num_agents
        self.seen = np.zeros((b, k, cells), dtype=bool)
        self.known = np.zeros((b, k), dtype=bool)
        self._told = np.zeros((b, k), dtype=bool)  # a partner saw the goal this step: known from the next step
        self.band = np.ones((b, k, cells), dtype=bool)
        if self.policy == "split":
            self._assign_bands()
        self._observe()

    def _assign_bands(self) -> None:
        """Cut the columns into K bands; the agent with the i-th smallest start column (ties by index) takes band i."""
        world = self.world
        k = world.num_agents
        order = np.argsort(self._cols[world.pos] * k + np.arange(k), axis=1)
        rank = np.argsort(order, axis=1)  # (B, K): which band each agent takes
        band_of_column = np.arange(world.size) * k // world.size
        self.band = band_of_column[self._cols][None, None, :] == rank[:, :, None]

    def _observe(self) -> None:
        """Record what every agent sees from where it stands, and the goals it learns or is told."""
        world = self.world
        rows, cols = self._rows, self._cols
        here_rows, here_cols = rows[world.pos][..., None], cols[world.pos][..., None]
        # (B, K, cells): the cells within sensor range (Chebyshev) of each agent
        visible = np.maximum(np.abs(rows - here_rows), np.abs(cols - here_cols)) <= world.sensor_range
        self.seen |= visible
        self.known |= self._told
        sees_goal = np.take_along_axis(visible, world.goal[:, None, :], axis=2)  # [w, i, j]: i sees j's goal
        if self.policy == "split":
            self._told = sees_goal.any(axis=1) & ~self.known
        self.known |= sees_goal[:, np.arange(world.num_agents), np.arange(world.num_agents)]

    def _targets(self) -> np.ndarray:
        """(B, K) the cell each agent walks to: its goal when known, else the nearest unseen cell (its band first)."""
        world = self.world
        rows, cols = self._rows, self._cols
        distance = (np.abs(rows - rows[world.pos][..., None])
                    + np.abs(cols - cols[world.pos][..., None]))  # (B, K, cells): Manhattan distance to every cell
        unseen = ~self.seen
        in_band = unseen & self.band
        candidates = np.where(in_band.any(axis=2, keepdims=True), in_band, unseen)
        nearest = np.where(candidates, distance, _UNREACHABLE).argmin(axis=2)
        stuck = ~candidates.any(axis=2)  # seen everything and still no goal: cannot happen, stay put
        explore = np.where(stuck, world.pos, nearest)
        return np.where(self.known, world.goal, explore)

    def __call__(self) -> np.ndarray:
        """The (B, K) int64 joint action for the worlds' current state; call :meth:`update` after the world steps."""
        world = self.world
        target = self._targets()
        pos = world.pos.copy()
        actions = np.zeros_like(pos)
        for agent in range(world.num_agents):
            action = self._move_towards(pos, agent, target[:, agent])
            actions[:, agent] = action
            moved_to = self._moves[pos[:, agent], action]
            free = ~(moved_to[:, None] == np.delete(pos, agent, axis=1)).any(axis=1)
            pos[:, agent] = np.where(free, moved_to, pos[:, agent])
        return actions

    def _move_towards(self, pos: np.ndarray, agent: int, target: np.ndarray) -> np.ndarray:
        here = pos[:, agent]
        d_row = self._rows[target] - self._rows[here]
        d_col = self._cols[target] - self._cols[here]
        vertical = np.where(d_row < 0, 1, np.where(d_row > 0, 3, 0))
        horizontal = np.where(d_col > 0, 2, np.where(d_col < 0, 4, 0))
        rows_first = np.abs(d_row) >= np.abs(d_col)
        first, second = np.where(rows_first, vertical, horizontal), np.where(rows_first, horizontal, vertical)
        preferred = np.where(first == 0, second, first)
        side_a, side_b = _PERPENDICULAR[preferred].T
        others = np.delete(pos, agent, axis=1)
        action = np.zeros_like(here)
        undecided = here != target
        for option in (first, second, side_a, side_b):
            cell = self._moves[here, option]
            usable = undecided & (option != 0) & (cell != here) & ~(cell[:, None] == others).any(axis=1)
            action = np.where(usable, option, action)
            undecided &= ~usable
        return action

    def update(self) -> None:
        """Take in the observations after the world stepped."""
        self._observe()


def simulate_search(
    policy: str,
    episodes: int,
    seed: int,
    size: int = 10,
    num_agents: int = 2,
    sensor_range: int = 1,
    max_cycles: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Play a reference policy on ``episodes`` random search layouts (drawn as the env draws them), all at once.

    Args:
        policy: ``"sweep"`` or ``"split"``.
        episodes: number of episodes (each its own world).
        seed: seed of the layout generator (``np.random.default_rng(seed)``, as ``reset(seed=...)``).
        size: grid side.
        num_agents: K.
        sensor_range: Chebyshev radius within which a goal is seen.
        max_cycles: step limit.

    Returns:
        ``(lengths, terminated)``: int64 ``(episodes,)`` steps until every agent stood on its goal (``max_cycles`` if
        not), and bool ``(episodes,)`` whether each terminated.

    Example:
        >>> lengths, terminated = simulate_search("sweep", episodes=50, seed=1, size=5)
        >>> bool(terminated.all()), int(lengths.max()) < 40
        (True, True)
    """
    check_int("episodes", episodes, minimum=1)
    check_seed("seed", seed)
    world = CoordinatedSearchWorld(episodes, size=size, num_agents=num_agents, sensor_range=sensor_range,
                                   max_cycles=max_cycles)
    world.reset(np.random.default_rng(seed))
    agents = SearchReferencePolicy(world, policy)
    lengths = np.full(episodes, max_cycles, dtype=np.int64)
    done = np.zeros(episodes, dtype=bool)
    for step in range(1, max_cycles + 1):
        result = world.step(agents())
        agents.update()
        finished = result.terminated & ~done
        lengths[finished] = step
        done |= finished
        if done.all():
            break
    return lengths, done


def search_reference(
    episodes: int = 2000, seed: int = 0, size: int = 10, num_agents: int = 2, sensor_range: int = 1,
    max_cycles: int = 256,
) -> dict[str, ReferenceLevel]:
    """Mean episode length ± standard error of every reference policy on the same seeded layouts.

    Args:
        episodes: episodes per policy.
        seed: seed of the layouts (both policies play the same ones).
        size, num_agents, sensor_range, max_cycles: the task's arguments.

    Returns:
        ``{"sweep": ReferenceLevel, "split": ReferenceLevel}``.
    """
    levels = {}
    for policy in POLICIES:
        lengths, terminated = simulate_search(policy, episodes, seed, size, num_agents, sensor_range, max_cycles)
        levels[policy] = ReferenceLevel(policy, float(lengths.mean()), float(lengths.std(ddof=1) / np.sqrt(episodes))
                                        if episodes > 1 else 0.0, episodes, float(terminated.mean()))
    return levels

