"""Coordinated search (paper §4.4): every agent must find its own goal, which it sees only when near it."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from commgrid.core import GridWorld, check_int, sender_index
from commgrid.parallel import GridParallelEnv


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

    def __init__(self, num_worlds: int, sensor_range: int = 1, **kwargs) -> None:
        self.sensor_range = check_int("sensor_range", sensor_range, 0)
        super().__init__(num_worlds, **kwargs)
        k = self.num_agents
        self._order = np.concatenate([np.arange(k)[:, None], sender_index(k)], axis=1)
        self._pos_planes = np.broadcast_to(2 * np.arange(k), (k, k))
        rows, cols = np.divmod(np.arange(self.size**2), self.size)
        chebyshev = np.maximum(np.abs(rows[:, None] - rows), np.abs(cols[:, None] - cols))
        self.visible_table = chebyshev <= self.sensor_range
        # indexed by goal cell * size² + observer cell (the table is symmetric), as the observation's float32
        self._visible_values = self.visible_table.astype(np.float32).reshape(-1)
        # per world, fixed within an episode: observer i's m-th goal cell, and where its plane sits in obs
        self._goal_cells = np.zeros((self.num_worlds, k, k), dtype=np.int64)
        self._goal_obs_index = np.zeros((self.num_worlds, k, k), dtype=np.int64)
        self._observer_of = np.repeat(np.arange(k)[:, None], k, axis=1)
        # one gather of the positions serves both kinds of plane: part 0 gives observer i the cells of its plane
        # pairs' agents (-> their position-plane entries in obs), part 1 its own cell K times (-> the entries of the
        # visibility table for those agents' goals); (2, B, K, K) so that both parts are contiguous
        cells_of = np.stack([self._order, self._observer_of])
        self._cells_gather = np.arange(self.num_worlds)[None, :, None, None] * k + cells_of[:, None]
        self._cell_base = np.zeros((2, self.num_worlds, k, k), dtype=np.int64)
        self._cell_base[0] = self.obs_index(self._pos_planes, 0)
        self._pos_obs_index = np.zeros((self.num_worlds, k, k), dtype=np.int64)  # where the position planes are set

    @property
    def num_planes(self) -> int:
        return 2 * self.num_agents

    def visible(self, worlds: np.ndarray | None = None) -> np.ndarray:
        """Return (W, K, K) bool: ``[w, i, m]`` is whether observer i sees the goal of its m-th plane pair's agent."""
        pos = self.pos if worlds is None else self.pos[worlds]
        goal_cells = self._goal_cells if worlds is None else self._goal_cells[worlds]
        observer_cells = pos.take(self._observer_of, axis=1)
        return self.visible_table.reshape(-1)[goal_cells * self._plane_size + observer_cells]

    def _write_reset_obs(self, worlds: np.ndarray) -> None:
        goal_cells = self.goal[worlds][:, self._order]
        self._goal_cells[worlds] = goal_cells
        self._cell_base[1, worlds] = goal_cells * self._plane_size
        self._goal_obs_index[worlds] = self.obs_index(self._pos_planes + 1, goal_cells, worlds)
        pos_obs_index = self.obs_index(self._pos_planes, self.pos[worlds][:, self._order], worlds)
        self._pos_obs_index[worlds] = pos_obs_index
        self._obs_flat[pos_obs_index] = 1.0
        self._obs_flat[self._goal_obs_index[worlds]] = self.visible(worlds)

    def _write_step_obs(self, prev_pos: np.ndarray) -> None:
        self._obs_flat[self._pos_obs_index] = 0.0
        index = self._cell_base + self.pos.reshape(-1)[self._cells_gather]
        self._pos_obs_index = index[0]
        self._obs_flat[index[0]] = 1.0
        self._obs_flat[self._goal_obs_index] = self._visible_values[index[1]]


class CoordinatedSearch(GridParallelEnv):
    """Coordinated search: agents see each other but their goals only up close, so they search and tell.

    ## Agents
    ``agent_0`` … ``agent_{K-1}`` (``num_agents`` = K ≥ 1, default 2). All leave ``env.agents`` together.

    ## Actions
    ``Discrete(5)``: 0 stay, 1 north, 2 east, 3 south, 4 west; sequential resolution, blocked moves as in HiddenGoal.

    ## Observations
    ``Box(0, 1, (2K, size, size), float32)``: plane 0 the agent's position, plane 1 its goal if visible; then for every
    other agent in agent order its position plane and its goal plane if visible to the observer. A goal is visible to
    an agent within Chebyshev distance ``sensor_range`` (default 1, the 3×3 block). Visibility is of the current step
    only, so agents need memory. ``state()``: ``(2K, size, size)`` with every position and goal.

    ## Rewards
    As HiddenGoal: stay 0 on its goal else −0.4, blocked −0.4, onto its goal 0, else −0.3 + 0.2 Δd; shared team sum
    by default.

    ## Episode end
    Terminates when every agent stands on its own goal; truncates after ``max_cycles`` (default 256) steps.

    ## Arguments
    ``size`` (10), ``num_agents`` (2), ``max_cycles`` (256), ``sensor_range`` (1), the reward constants,
    ``shared_reward`` (True), ``render_mode``.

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
