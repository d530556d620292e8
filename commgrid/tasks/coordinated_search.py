"""Coordinated search (paper §4.4): every agent must find its own goal, which it sees only when near it."""

from __future__ import annotations

import functools
from typing import ClassVar

import numpy as np

from commgrid.core import GridWorld, move_one_hots, padded_cells, read_only, sender_index
from commgrid.parallel import GridParallelEnv
from wrappers._checks import check_int


def relative_visibility(size: int, sensor_range: int) -> np.ndarray:
    """Whether a goal is visible, by its offset from the observer: indexed by ``padded(goal) - padded(observer) +
    (size - 1) * 2 * size`` (:func:`~commgrid.core.padded_cells`), ``(2 * size - 1)**2`` read-only bools.

    Memory grows with the grid's cells, not with their square.

    Example:
        >>> from commgrid.core import padded_cells
        >>> table, padded = relative_visibility(5, 1), padded_cells(5)
        >>> bool(table[padded[12] - padded[6] + 40]), bool(table[padded[12] - padded[2] + 40])  # from (1,1), (0,2)
        (True, False)
    """
    offsets = np.arange(2 * size - 1) - (size - 1)
    chebyshev = np.maximum(np.abs(offsets)[:, None], np.abs(offsets)[None, :])
    return read_only(chebyshev.reshape(-1) <= sensor_range, bool)


class CoordinatedSearchWorld(GridWorld):
    """B search worlds: for the agent itself, then every other agent, a position plane and a visible-goal plane.

    Args:
        sensor_range: a goal is visible to an agent within this Chebyshev distance of it (≥ 0; 1 is the 3×3 block).
        **kwargs: the :class:`~commgrid.core.GridWorld` arguments.

    Example:
        >>> world = CoordinatedSearchWorld(num_worlds=3, size=6, sensor_range=1)
        >>> world.reset(np.random.default_rng(0))
        >>> world.obs.shape
        (3, 2, 4, 6, 6)
    """

    rebuilt_on_load = (*GridWorld.rebuilt_on_load, "_single_world_tables")

    def __init__(self, num_worlds: int, sensor_range: int = 1, **kwargs) -> None:
        self.sensor_range = check_int("sensor_range", sensor_range, minimum=0)
        super().__init__(num_worlds, **kwargs)
        k = self.num_agents
        self._order = np.concatenate([np.arange(k)[:, None], sender_index(k)], axis=1)
        self._pos_planes = np.broadcast_to(2 * np.arange(k), (k, k))
        # an observer's entries: the position planes of its plane pairs' agents, then their goal planes
        self._entry_planes = np.concatenate([self._pos_planes, self._pos_planes + 1], axis=1)
        self._entry_cells = np.concatenate([self._order, k + self._order], axis=1)
        self._padded = padded_cells(self.size)
        self._center = (self.size - 1) * 2 * self.size
        self.visible_offsets = relative_visibility(self.size, self.sensor_range)
        self._visible_values = self.visible_offsets.astype(self.obs_dtype)
        # per world, fixed within an episode: observer i's m-th goal cell, and where its plane sits in obs
        self._goal_cells = np.zeros((self.num_worlds, k, k), dtype=np.int64)
        self._goal_obs_index = np.zeros((self.num_worlds, k, k), dtype=np.int64)
        self._observer_of = np.repeat(np.arange(k)[:, None], k, axis=1)
        # gathers of the positions: part 0 gives observer i the cells of its plane pairs' agents (-> their
        # position-plane entries in obs), part 1 its own cell K times (-> the visibility of those agents' goals)
        cells_of = np.stack([self._order, self._observer_of])
        self._cells_gather = np.arange(self.num_worlds)[None, :, None, None] * k + cells_of[:, None]
        self._pos_base = np.broadcast_to(self.obs_index(self._pos_planes, 0), (self.num_worlds, k, k))
        self._goal_base = np.zeros((self.num_worlds, k, k), dtype=np.int64)  # padded goal + centre
        self._pos_obs_index = np.zeros((self.num_worlds, k, k), dtype=np.int64)  # where the position planes are set

    @property
    def num_planes(self) -> int:
        return 2 * self.num_agents + self.obstacle_planes

    def visible(self, worlds: np.ndarray | None = None) -> np.ndarray:
        """Return (W, K, K) bool: ``[w, i, m]`` is whether observer i sees the goal of its m-th plane pair's agent."""
        pos = self.pos if worlds is None else self.pos[worlds]
        goal = self.goal if worlds is None else self.goal[worlds]
        observer = self._padded[pos.take(self._observer_of, axis=1)]
        return self.visible_offsets[self._padded[goal.take(self._order, axis=1)] - observer + self._center]

    def _entries(self, worlds: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """The cells of every observer's entries in ``worlds`` and their indices into :attr:`obs`, (W, K, 2K) each:
        the positions of its plane pairs' agents, then their goals."""
        layouts = np.concatenate([self.pos[worlds], self.goal[worlds]], axis=1)  # (W, 2K): starts, then goals
        cells = layouts[:, self._entry_cells]
        return cells, self.obs_index(self._entry_planes, cells, worlds)

    def _obs_entries(self, worlds: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        index = self._entries(worlds)[1]
        values = np.ones(index.shape, self.obs_dtype)  # the position planes' entries are ones
        values[:, :, self.num_agents :] = self.visible(worlds)
        return index, values

    def _on_place(self, worlds: np.ndarray | slice) -> None:
        k = self.num_agents
        cells, index = self._entries(worlds)
        goal_cells = cells[:, :, k:]
        self._goal_cells[worlds] = goal_cells
        self._goal_base[worlds] = self._padded[goal_cells] + self._center
        self._pos_obs_index[worlds], self._goal_obs_index[worlds] = index[:, :, :k], index[:, :, k:]

    def _write_step_obs(self, prev_pos: np.ndarray) -> None:
        obs = self._obs_flat
        cells = self.pos.reshape(-1).take(self._cells_gather)
        old_index = self._pos_obs_index
        self._pos_obs_index = self._pos_base + cells[0]
        move_one_hots(obs, old_index, self._pos_obs_index)
        obs[self._goal_obs_index] = self._visible_values.take(self._goal_base - self._padded.take(cells[1]))

    def _single_world_state(self, world) -> None:
        world.pos_bases, world.padded, world.visible = self._single_world_tables
        world.goal_index = self._goal_obs_index[0].tolist()
        world.goal_base = self._goal_base[0].tolist()
        world.agents = range(self.num_agents)

    @functools.cached_property
    def _single_world_tables(self) -> tuple[list[list[int]], list[int], list]:
        """What :meth:`_single_world_state` reads that no episode changes, as lists: for every agent the base of its
        position plane in each observer's planes, the padded cells, and the visibility table."""
        slot = np.argsort(self._order, axis=1)  # slot[i, m]: where agent m sits in observer i's order
        bases = self.obs_index(2 * slot, 0)[0]  # (K observers, K agents)
        return bases.T.tolist(), self._padded.tolist(), self._visible_values.tolist()

    def _write_step_obs_one(self, prev: list[int], pos: list[int], world) -> None:
        obs, one, zero = world.obs_view, world.one, world.zero
        padded, visible = world.padded, world.visible
        for agent, before, after in zip(world.agents, prev, pos):
            if before != after:
                for base in world.pos_bases[agent]:
                    obs[base + before] = zero
                    obs[base + after] = one
                observer = padded[after]
                for index, goal in zip(world.goal_index[agent], world.goal_base[agent]):
                    obs[index] = visible[goal - observer]

    def _after_single_world_steps(self) -> None:
        super()._after_single_world_steps()
        self._pos_obs_index = self.obs_index(self._pos_planes, self.pos[:, self._order])


class CoordinatedSearch(GridParallelEnv):
    """Coordinated search: agents see each other but their goals only up close, so they search and tell.

    ## Agents
    ``agent_0`` … ``agent_{K-1}`` (``num_agents`` = K ≥ 1, default 2). All leave ``env.agents`` together.

    ## Actions
    ``Discrete(5)``: 0 stay, 1 north, 2 east, 3 south, 4 west; sequential resolution, blocked moves as in HiddenGoal.

    ## Observations
    ``Box(0, 1, (2K, size, size), obs_dtype)``: plane 0 the agent's position, plane 1 its goal if visible; then for
    every other agent in agent order its position plane and its goal plane if visible to the observer. A goal is
    visible to an agent within Chebyshev distance ``sensor_range`` (default 1, the 3×3 block). Visibility is of the
    current step only, so agents need memory. ``state()``: ``(2K, size, size)`` with every position and goal.

    ## Rewards
    As HiddenGoal: stay 0 on its goal else −0.4, blocked −0.4, onto its goal 0, else −0.3 + 0.2 Δd; shared team sum
    by default.

    ## Episode end
    Terminates when every agent stands on its own goal; truncates after ``max_cycles`` (default 256) steps.

    ## Arguments
    ``size`` (10), ``num_agents`` (2), ``max_cycles`` (256), ``sensor_range`` (1), the reward constants,
    ``shared_reward`` (True), ``obs_dtype`` ("float32", "uint8" or "bool"), ``render_mode``.

    ## Version history
    v0: first release, the rules of the paper's original code.

    Example:
        >>> env = CoordinatedSearch(size=5)
        >>> obs, infos = env.reset(seed=0)
        >>> obs["agent_1"].shape
        (4, 5, 5)
    """

    world_class = CoordinatedSearchWorld
    metadata: ClassVar[dict] = {**GridParallelEnv.metadata, "name": "commgrid/CoordinatedSearch-v0"}
