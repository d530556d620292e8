"""The batched grid world: positions, goals, sequential moves, rewards and termination for B worlds at once.

Every task in commgrid is a :class:`GridWorld` subclass that adds its observation planes. The rules live here once, as
vectorised numpy over the batch; the PettingZoo face (:mod:`commgrid.parallel`) is the B = 1 view and the batched face
(:mod:`commgrid.vector`) the B = N view, so both run the same code.

Conventions: a cell is the flat index ``row * size + col``; actions are 0 stay, 1 north (row - 1), 2 east (col + 1),
3 south (row + 1), 4 west (col - 1).
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

__all__ = ["ACTION_NAMES", "MOVES", "GridWorld", "RewardConfig", "StepResult", "make_world", "sender_index"]

ACTION_NAMES = ("stay", "north", "east", "south", "west")
MOVES = np.array([[0, 0], [-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int64)


def sender_index(num_agents: int) -> np.ndarray:
    """Return the (K, K-1) table whose row ``j`` lists every agent but ``j``, in agent order.

    Args:
        num_agents: K, the number of agents.

    Example:
        >>> sender_index(3).tolist()
        [[1, 2], [0, 2], [0, 1]]
    """
    order = np.arange(num_agents)
    return np.stack([np.delete(order, j) for j in range(num_agents)]).reshape(num_agents, num_agents - 1)


def check_int(name: str, value: object, minimum: int) -> int:
    """Return ``value`` as an int, raising TypeError/ValueError that name it when it is not an int ≥ ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {value!r} of type {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def check_real(name: str, value: object) -> float:
    """Return ``value`` as a finite float, raising TypeError/ValueError that name it otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} of type {type(value).__name__}")
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class RewardConfig:
    """Per-step reward constants of one agent (the original code's values by default).

    Args:
        idle_penalty: staying anywhere but on the agent's goal.
        blocked_penalty: a move off the grid or into an occupied cell.
        move_penalty: the base of any other move.
        progress_bonus: multiplies the decrease of the Manhattan distance to the goal on an ordinary move.
        goal_reward: staying on, or moving onto, the agent's goal.

    Example:
        >>> RewardConfig().move_penalty
        -0.3
    """

    idle_penalty: float = -0.4
    blocked_penalty: float = -0.4
    move_penalty: float = -0.3
    progress_bonus: float = 0.2
    goal_reward: float = 0.0

    def __post_init__(self) -> None:
        for field in ("idle_penalty", "blocked_penalty", "move_penalty", "progress_bonus", "goal_reward"):
            check_real(field, getattr(self, field))


class StepResult:
    """What one batched step returns.

    Args:
        rewards: (B, K) float32 rewards (the team sum for every agent when rewards are shared).
        terminated: (B,) bool, every agent stands on its goal.
        truncated: (B,) bool, the step count reached ``max_cycles`` without termination.
        team_rewards: (B,) float32, Σ_i r_i of the unshared rewards.
        actions: (B, K) the actions taken.
        moved: (B, K) bool, the agent changed cell.
    """

    __slots__ = ("actions", "moved", "rewards", "team_rewards", "terminated", "truncated")

    def __init__(self, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, team_rewards: np.ndarray,
                 actions: np.ndarray, moved: np.ndarray) -> None:
        self.rewards = rewards
        self.terminated = terminated
        self.truncated = truncated
        self.team_rewards = team_rewards
        self.actions = actions
        self.moved = moved

    @property
    def blocked(self) -> np.ndarray:
        """(B, K) bool, the agent tried to move and stayed."""
        return (self.actions != 0) & ~self.moved


_VIEWS = ("_obs_flat", "_goal_distance_flat", "_goal_code_flat", "_move_flat")


class GridWorld(ABC):
    """B grid worlds of K agents with private goals, stepped together; subclasses add observation planes.

    Args:
        num_worlds: B, the number of worlds stepped together.
        size: the grid is ``size`` × ``size`` cells (≥ 2).
        num_agents: K (≥ 1); K starts and K goals must fit on distinct cells.
        max_cycles: steps after which an episode truncates (≥ 1).
        rewards: the reward constants.
        shared_reward: every agent receives the team sum Σ r_i when True, its own r_i otherwise.

    Subclasses set :attr:`num_planes` and implement :meth:`_write_reset_obs` and :meth:`_write_step_obs`, writing only
    the observation cells that change into :attr:`obs`, shaped (B, K, C, size, size) float32.
    """

    min_agents: int = 1

    def __init__(
        self,
        num_worlds: int,
        size: int = 10,
        num_agents: int = 2,
        max_cycles: int = 256,
        rewards: RewardConfig | None = None,
        shared_reward: bool = True,
    ) -> None:
        self.num_worlds = check_int("num_worlds", num_worlds, 1)
        self.size = check_int("size", size, 2)
        self.num_agents = check_int("num_agents", num_agents, self.min_agents)
        if 2 * self.num_agents > self.size**2:
            raise ValueError(
                f"num_agents={num_agents} needs {2 * num_agents} distinct start and goal cells, "
                f"but a {size}x{size} grid has only {size * size}"
            )
        self.max_cycles = check_int("max_cycles", max_cycles, 1)
        if rewards is None:
            rewards = RewardConfig()
        if not isinstance(rewards, RewardConfig):
            raise TypeError(f"rewards must be a RewardConfig, got {rewards!r}")
        self.rewards = rewards
        if not isinstance(shared_reward, bool | np.bool_):
            raise TypeError(f"shared_reward must be a bool, got {shared_reward!r}")
        self.shared_reward = bool(shared_reward)

        n_cells = self.size**2
        rows, cols = np.divmod(np.arange(n_cells), self.size)
        target_rows = rows[:, None] + MOVES[:, 0]
        target_cols = cols[:, None] + MOVES[:, 1]
        on_grid = (target_rows >= 0) & (target_rows < self.size) & (target_cols >= 0) & (target_cols < self.size)
        # an off-grid move targets the agent's own cell, which the occupancy test then blocks
        self.move_table = np.where(on_grid, target_rows * self.size + target_cols, np.arange(n_cells)[:, None])
        self.distance_table = (np.abs(rows[:, None] - rows) + np.abs(cols[:, None] - cols)).astype(np.int64)
        self._reward_table = self._build_reward_table()

        b, k = self.num_worlds, self.num_agents
        self.pos = np.zeros((b, k), dtype=np.int64)
        self.goal = np.zeros((b, k), dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.obs = np.zeros((b, k, self.num_planes, self.size, self.size), dtype=np.float32)
        self._plane_size = n_cells
        self._world_offset = np.arange(b)[:, None] * (k * self.num_planes * n_cells)
        self._observer_offset = (np.arange(k) * (self.num_planes * n_cells))[:, None]
        self._own_plane_base = self._world_offset + self._observer_offset[:, 0]
        # the hot path works on cells of one occupancy grid over all worlds: world * n_cells + cell
        self._cell_base = np.repeat(np.arange(b)[:, None] * n_cells, k, axis=1)
        self._cells = np.zeros((b, k), dtype=np.int64)
        self._occupied = np.zeros(b * n_cells, dtype=bool)
        # per (world, agent) and cell: the Manhattan distance to the agent's goal, and the reward-table code of
        # arriving there (3 on the goal, minus the distance), see _build_reward_table
        self._goal_distance = np.zeros((b * k, n_cells), dtype=np.int64)
        self._goal_code = np.zeros((b * k, n_cells), dtype=np.int64)
        self._goal_distance_base = np.arange(b * k).reshape(b, k) * n_cells
        self._distance = np.zeros((b, k), dtype=np.int64)
        # numpy takes 0-d array operands faster than Python scalars
        self._five = np.array(len(MOVES))
        self._six = np.array(6)
        self._zero, self._one = np.array(0), np.array(1)
        self._max_cycles = np.array(self.max_cycles)
        self._action_code = np.array([1] + [7] * (len(MOVES) - 1))
        self._ones = np.ones(k, dtype=np.float32)
        self._agent_ones = np.ones(k, dtype=np.int64)
        self._team_sum = np.ones((k, k), dtype=np.float32)
        self._make_views()

    def _make_views(self) -> None:
        """Flat views of the state arrays, written through in the hot paths; rebuilt after unpickling."""
        self._obs_flat = self.obs.reshape(-1)
        self._goal_distance_flat = self._goal_distance.reshape(-1)
        self._goal_code_flat = self._goal_code.reshape(-1)
        self._move_flat = self.move_table.reshape(-1)

    def __getstate__(self) -> dict:
        # pickling a view stores a copy, which would detach it from its array: drop the views, rebuild on load
        return {key: value for key, value in self.__dict__.items() if key not in _VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._make_views()

    def _build_reward_table(self) -> np.ndarray:
        """Rewards indexed by ``(kind * 2 + on_goal) * 3 + Δd + 1``; kind 0 stay, 1 blocked, 2 moved.

        :meth:`step` adds that index from three parts: ``6 * moving + 1`` from the action, ``6 * moved``, and
        ``d_before + 3 * on_goal - d_after`` from the distance before and the goal code of the cell reached.
        """
        cfg = self.rewards
        table = np.empty((3, 2, 3), dtype=np.float32)
        table[0] = [[cfg.idle_penalty] * 3, [cfg.goal_reward] * 3]
        table[1] = cfg.blocked_penalty
        table[2, 0] = cfg.move_penalty + cfg.progress_bonus * np.arange(-1, 2)
        table[2, 1] = cfg.goal_reward
        return table.reshape(-1)

    @property
    @abstractmethod
    def num_planes(self) -> int:
        """C, the number of observation planes per agent."""

    @abstractmethod
    def _write_reset_obs(self, worlds: np.ndarray) -> None:
        """Write the full observation of the freshly reset ``worlds`` (their planes are already zero)."""

    @abstractmethod
    def _write_step_obs(self, prev_pos: np.ndarray) -> None:
        """Update the observation cells that the step from ``prev_pos`` to :attr:`pos` changed."""

    def obs_index(self, plane: np.ndarray, cell: np.ndarray, worlds: np.ndarray | None = None) -> np.ndarray:
        """Flat indices into :attr:`obs` of (world, observer, plane, cell), broadcast as (W, K, ...).

        Args:
            plane: planes, shaped (K, M) (observer, slot) or broadcastable to ``cell``.
            cell: cells, shaped (W, K, M).
            worlds: the W world indices (all worlds when None).
        """
        offset = self._world_offset if worlds is None else self._world_offset[worlds]
        return offset[..., None] + self._observer_offset + plane * self._plane_size + cell

    def reset(self, rng: np.random.Generator, worlds: np.ndarray | None = None) -> None:
        """Draw new starts and goals for ``worlds`` (all when None) from ``rng`` and write their observations.

        Starts are distinct; goals are distinct and on no start cell.

        Args:
            rng: the generator to draw from.
            worlds: indices of the worlds to reset.
        """
        if worlds is None:
            worlds = np.arange(self.num_worlds)
        k = self.num_agents
        cells = rng.random((len(worlds), self.size**2)).argsort(axis=1)[:, : 2 * k]
        self._place(cells[:, :k], cells[:, k:], worlds)

    def place(self, pos: np.ndarray, goal: np.ndarray, worlds: np.ndarray | None = None) -> None:
        """Start ``worlds`` (all when None) from given cells: for scripted scenarios and tests.

        Args:
            pos: (W, K) distinct start cells per world (flat ``row * size + col``).
            goal: (W, K) distinct goal cells per world.
            worlds: the W world indices.

        Example:
            >>> from commgrid.tasks import HiddenGoalWorld
            >>> world = HiddenGoalWorld(num_worlds=1, size=3)
            >>> world.place([[0, 1]], [[8, 7]])
            >>> world.positions().tolist()
            [[[0, 0], [0, 1]]]
        """
        if worlds is None:
            worlds = np.arange(self.num_worlds)
        pos, goal = np.asarray(pos), np.asarray(goal)
        shape = (len(worlds), self.num_agents)
        for name, cells in (("pos", pos), ("goal", goal)):
            if cells.shape != shape or cells.dtype.kind not in "iu":
                raise ValueError(f"{name} must be integer cells shaped {shape}, got {cells.dtype} {cells.shape}")
            if cells.min() < 0 or cells.max() >= self.size**2:
                raise ValueError(f"{name} cells must be in [0, {self.size**2}), got {cells.tolist()}")
            if (np.sort(cells, axis=1)[:, 1:] == np.sort(cells, axis=1)[:, :-1]).any():
                raise ValueError(f"{name} cells must be distinct within a world, got {cells.tolist()}")
        self._place(pos.astype(np.int64), goal.astype(np.int64), worlds)

    def _place(self, pos: np.ndarray, goal: np.ndarray, worlds: np.ndarray) -> None:
        k = self.num_agents
        self.pos[worlds] = pos
        self.goal[worlds] = goal
        self.steps[worlds] = 0
        self._occupied.reshape(self.num_worlds, -1)[worlds] = False
        self._occupied[self._cell_base[worlds] + pos] = True
        goal_distance = self.distance_table[goal]
        self._goal_distance.reshape(self.num_worlds, k, -1)[worlds] = goal_distance
        self._goal_code.reshape(self.num_worlds, k, -1)[worlds] = 3 * (goal_distance == 0) - goal_distance
        self._cells[worlds] = self._cell_base[worlds] + pos
        self._distance[worlds] = np.take_along_axis(goal_distance, pos[:, :, None], axis=2)[:, :, 0]
        self.obs[worlds] = 0.0
        self._write_reset_obs(worlds)

    def step(self, actions: np.ndarray) -> StepResult:
        """Move every agent in agent order, then score, terminate and truncate.

        Args:
            actions: (B, K) integer actions in [0, 5); validated by the faces.

        Returns:
            The step's rewards, terminations, truncations and blocked moves.
        """
        prev_pos = self.pos.copy()
        cells = self._cells
        prev_cells = cells.copy()
        targets = self._move_flat[prev_pos * self._five + actions]
        targets += self._cell_base
        occupied = self._occupied
        for i in range(self.num_agents):
            target, start = targets[:, i], prev_cells[:, i]
            arrived = np.where(occupied[target], start, target)
            occupied[start] = False
            occupied[arrived] = True
            cells[:, i] = arrived
        pos = np.subtract(cells, self._cell_base, out=self.pos)
        at = self._goal_distance_base + pos
        dist_after = self._goal_distance_flat[at]
        moved = cells != prev_cells
        index = self._action_code[actions] + moved * self._six + self._distance + self._goal_code_flat[at]
        rewards = self._reward_table[index]
        self._distance = dist_after
        if self.shared_reward:
            rewards = rewards @ self._team_sum
            team_rewards = rewards[:, 0]
        else:
            team_rewards = rewards @ self._ones
        terminated = dist_after @ self._agent_ones == self._zero
        steps = np.add(self.steps, self._one, out=self.steps)
        truncated = (steps >= self._max_cycles) & ~terminated
        self._write_step_obs(prev_pos)
        return StepResult(rewards, terminated, truncated, team_rewards, actions, moved)

    def state(self, worlds: np.ndarray | None = None) -> np.ndarray:
        """Return the global state: for every agent in order its position plane then its goal plane.

        Args:
            worlds: indices of the worlds (all when None).

        Returns:
            (W, 2K, size, size) float32.
        """
        pos = self.pos if worlds is None else self.pos[worlds]
        goal = self.goal if worlds is None else self.goal[worlds]
        w, k = pos.shape
        state = np.zeros((w, 2 * k, self._plane_size), dtype=np.float32)
        rows = np.arange(w)[:, None]
        planes = 2 * np.arange(k)
        state[rows, planes, pos] = 1.0
        state[rows, planes + 1, goal] = 1.0
        return state.reshape(w, 2 * k, self.size, self.size)

    def positions(self) -> np.ndarray:
        """Return the (B, K, 2) int64 (row, col) of every agent."""
        return np.stack(np.divmod(self.pos, self.size), axis=-1)

    def goals(self) -> np.ndarray:
        """Return the (B, K, 2) int64 (row, col) of every agent's goal."""
        return np.stack(np.divmod(self.goal, self.size), axis=-1)


REWARD_FIELDS = ("idle_penalty", "blocked_penalty", "move_penalty", "progress_bonus", "goal_reward")


def make_world(world_class: type[GridWorld], num_worlds: int, **kwargs) -> GridWorld:
    """Build ``world_class`` from the flat keyword arguments the envs take (reward constants by name).

    Args:
        world_class: the task's :class:`GridWorld` subclass.
        num_worlds: B.
        **kwargs: ``size``, ``num_agents``, ``max_cycles``, ``shared_reward``, the reward constants of
            :class:`RewardConfig` and the task's own arguments.

    Example:
        >>> from commgrid.tasks import HiddenGoalWorld
        >>> make_world(HiddenGoalWorld, 2, size=4, idle_penalty=-1.0).rewards.idle_penalty
        -1.0
    """
    reward_kwargs = {name: kwargs.pop(name) for name in REWARD_FIELDS if name in kwargs}
    return world_class(num_worlds, rewards=RewardConfig(**reward_kwargs), **kwargs)
