"""The batched grid world: positions, goals, sequential moves, rewards and termination for B worlds at once.

Every task in commgrid is a :class:`GridWorld` subclass that adds its observation planes. The rules live here once, as
vectorised numpy over the batch; the PettingZoo face (:mod:`commgrid.parallel`) is the B = 1 view and the batched face
(:mod:`commgrid.vector`) the B = N view, so both run the same code.

Conventions: a cell is the flat index ``row * size + col``; actions are 0 stay, 1 north (row - 1), 2 east (col + 1),
3 south (row + 1), 4 west (col - 1).

Each rule is one vectorised function: :func:`apply_moves` for movement, :func:`step_rewards` for rewards. For speed
they are also tabulated once per grid size and shared by every world: :func:`joint_moves` over every joint position
and joint action (when that table is small), :func:`relative_rewards` over every offset from the goal. A step is then
a handful of gathers instead of dozens of array operations. Tests hold the tabulated and the direct paths equal.
"""

from __future__ import annotations

import functools
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "ACTION_NAMES",
    "MOVES",
    "GridWorld",
    "JointMoves",
    "RewardConfig",
    "StepResult",
    "apply_moves",
    "joint_moves",
    "make_world",
    "move_codes",
    "move_table",
    "padded_cells",
    "relative_rewards",
    "sender_index",
    "step_rewards",
]

ACTION_NAMES = ("stay", "north", "east", "south", "west")
MOVES = np.array([[0, 0], [-1, 0], [0, 1], [1, 0], [0, -1]], dtype=np.int64)
MOVES.setflags(write=False)
NUM_ACTIONS = len(MOVES)
# a move code packs (cell, action, moved) as (padded cell * 5 + action) * 2 + moved, see move_codes
_CODES_PER_CELL = 2 * NUM_ACTIONS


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


@functools.lru_cache(maxsize=16)
def move_table(size: int) -> np.ndarray:
    """Return the read-only (size², 5) table of the cell each action leads to; a move off the grid stays put.

    Args:
        size: the side of the square grid.

    Example:
        >>> move_table(3)[0].tolist()  # from the top-left corner: stay, north, east, south, west
        [0, 0, 1, 3, 0]
    """
    rows, cols = np.divmod(np.arange(size * size), size)
    target_rows = rows[:, None] + MOVES[:, 0]
    target_cols = cols[:, None] + MOVES[:, 1]
    on_grid = (target_rows >= 0) & (target_rows < size) & (target_cols >= 0) & (target_cols < size)
    table = np.where(on_grid, target_rows * size + target_cols, np.arange(size * size)[:, None])
    table.setflags(write=False)
    return table


def apply_moves(moves: np.ndarray, pos: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Move agents one at a time in agent order; a move off the grid or onto an occupied cell is blocked.

    This is the one statement of the movement rule: :class:`GridWorld` calls it, or a table tabulated from it
    (:func:`joint_moves`), and the oracle simulates with it. Inputs are not validated.

    Args:
        moves: the (cells, 5) table of :func:`move_table`.
        pos: (W, K) distinct cells per world.
        actions: (W, K) actions in [0, 5).

    Returns:
        The new (W, K) cells.

    Example:
        >>> apply_moves(move_table(3), np.array([[0, 1]]), np.array([[2, 2]])).tolist()  # agent 0 is blocked by 1
        [[0, 2]]
    """
    targets = moves[pos, actions]
    moved = pos.copy()
    num_agents = pos.shape[1]
    for i in range(num_agents):
        others = moved[:, np.arange(num_agents) != i]  # agents before i where they went, after i where they are
        free = (targets[:, i] != pos[:, i]) & (targets[:, i, None] != others).all(axis=1)
        moved[:, i] = np.where(free, targets[:, i], pos[:, i])
    return moved


@functools.lru_cache(maxsize=16)
def padded_cells(size: int) -> np.ndarray:
    """Return each cell's index on a grid of row stride ``2 * size - 1`` (read-only, (size²,) int64).

    The difference of two padded cells identifies their (Δrow, Δcol) uniquely, since |Δcol| < size; the reward
    table (:func:`relative_rewards`) is indexed by it.

    Example:
        >>> padded_cells(3).tolist()
        [0, 1, 2, 5, 6, 7, 10, 11, 12]
    """
    rows, cols = np.divmod(np.arange(size * size), size)
    padded = rows * (2 * size - 1) + cols
    padded.setflags(write=False)
    return padded


def move_codes(size: int, pos: np.ndarray, actions: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """Pack where each agent stood, what it did and whether it changed cell: ``(padded cell * 5 + action) * 2 + moved``.

    With the padded cell of the agent's goal, the code indexes the reward (:func:`relative_rewards`).

    Args:
        size: the side of the grid.
        pos: cells before the move, any shape.
        actions: the actions, shaped like ``pos``.
        moved: bools, shaped like ``pos``.

    Example:
        >>> move_codes(3, np.array([4]), np.array([2]), np.array([True])).tolist()  # cell 4 is padded 6
        [65]
    """
    return (padded_cells(size)[pos] * NUM_ACTIONS + actions) * 2 + moved


def step_rewards(
    rewards: RewardConfig, actions: np.ndarray, moved: np.ndarray, d_before: np.ndarray, d_after: np.ndarray
) -> np.ndarray:
    """The reward rule: one agent's reward for one step, elementwise over any shape (float32).

    Staying is ``goal_reward`` on the goal and ``idle_penalty`` elsewhere; a move that left the agent where it was is
    ``blocked_penalty``; a move onto the goal is ``goal_reward``; any other move is
    ``move_penalty + progress_bonus * (d_before - d_after)``, d the Manhattan distance to the goal.

    Args:
        rewards: the constants.
        actions: the actions taken.
        moved: whether the agent changed cell.
        d_before: the distance to the goal before the step.
        d_after: the distance after it.

    Example:
        >>> step_rewards(RewardConfig(), np.array([0, 1, 2]), np.array([False, False, True]),
        ...              np.array([3, 3, 3]), np.array([3, 3, 2])).astype(float).round(2).tolist()
        [-0.4, -0.4, -0.1]
    """
    on_goal = d_after == 0
    move = np.where(on_goal, rewards.goal_reward, rewards.move_penalty + rewards.progress_bonus * (d_before - d_after))
    stay = np.where(on_goal, rewards.goal_reward, rewards.idle_penalty)
    return np.where(moved, move, np.where(actions == 0, stay, rewards.blocked_penalty)).astype(np.float32)


@functools.lru_cache(maxsize=16)
def relative_rewards(size: int, rewards: RewardConfig) -> np.ndarray:
    """Tabulate :func:`step_rewards` by move code relative to the goal (read-only float32).

    The reward of an agent with move code ``c`` (:func:`move_codes`) whose goal has padded cell ``g`` is
    ``table[c - 10 * g + 10 * (size - 1) * 2 * size]``: the entry of its (Δrow, Δcol) to the goal, action and
    ``moved``. There are ``(2 * size - 1)**2 * 10`` entries.

    Args:
        size: the side of the grid.
        rewards: the constants.

    Example:
        >>> table = relative_rewards(3, RewardConfig())
        >>> goal, code = padded_cells(3)[8], move_codes(3, np.array([4]), np.array([2]), np.array([True]))
        >>> table[code - 10 * goal + 10 * 2 * 2 * 3].astype(float).round(2).tolist()  # east from the centre to a corner
        [-0.1]
    """
    span = 2 * size - 1
    delta_row, delta_col, action, moved = np.meshgrid(
        np.arange(span) - (size - 1), np.arange(span) - (size - 1), np.arange(NUM_ACTIONS), [False, True],
        indexing="ij",
    )
    d_before = np.abs(delta_row) + np.abs(delta_col)
    d_after = np.abs(delta_row + moved * MOVES[action, 0]) + np.abs(delta_col + moved * MOVES[action, 1])
    table = step_rewards(rewards, action, moved, d_before, d_after).reshape(-1)
    table.setflags(write=False)
    return table


class JointMoves(NamedTuple):
    """:func:`apply_moves` tabulated over every joint position and joint action of K agents on one grid.

    A joint position ``p`` (the K cells as digits in base size², agent 0 most significant) and a joint action ``a``
    (the K actions in base 5) index the entry ``p * 5**K + a``.

    Args:
        outcome: (P·A, 1 + 2K) int64; per entry the next joint position times ``5**K`` (the row of the next step),
            the K cells after the move and every agent's :func:`move_codes`, so that one gather reads all three.
        cell_weights: (K,) int64, a joint position is ``pos @ cell_weights``.
        action_weights: (K,) int64, a joint action is ``actions @ action_weights``.
    """

    outcome: np.ndarray
    cell_weights: np.ndarray
    action_weights: np.ndarray

    @property
    def num_joint_actions(self) -> int:
        """A = 5**K."""
        return NUM_ACTIONS ** len(self.action_weights)

    @property
    def next_row(self) -> np.ndarray:
        """(P·A,) the row of the next step."""
        return self.outcome[:, 0]

    @property
    def next_pos(self) -> np.ndarray:
        """(P·A, K) the cells after the move."""
        return self.outcome[:, 1 : 1 + len(self.cell_weights)]

    @property
    def move_code(self) -> np.ndarray:
        """(P·A, K) every agent's :func:`move_codes`."""
        return self.outcome[:, 1 + len(self.cell_weights) :]


@functools.lru_cache(maxsize=4)
def joint_moves(size: int, num_agents: int) -> JointMoves:
    """Tabulate :func:`apply_moves` for ``num_agents`` on a ``size`` × ``size`` grid (shared, read-only arrays).

    There are ``size**(2K) * 5**K`` entries; the table pays off when that is small (10×10 and 2 agents: 250,000).

    Args:
        size: the side of the grid.
        num_agents: K.

    Example:
        >>> table = joint_moves(3, 2)
        >>> entry = (0 * 9 + 1) * 25 + 2 * 5 + 2  # agents on cells 0 and 1, both move east
        >>> table.next_pos[entry].tolist()
        [0, 2]
    """
    cells, actions = size * size, NUM_ACTIONS**num_agents
    cell_weights = cells ** np.arange(num_agents - 1, -1, -1)
    action_weights = NUM_ACTIONS ** np.arange(num_agents - 1, -1, -1)
    pos = np.repeat(np.arange(cells**num_agents)[:, None] // cell_weights % cells, actions, axis=0)
    joint_actions = np.tile(np.arange(actions)[:, None] // action_weights % NUM_ACTIONS, (cells**num_agents, 1))
    next_pos = apply_moves(move_table(size), pos, joint_actions)
    codes = move_codes(size, pos, joint_actions, next_pos != pos)
    outcome = np.concatenate([(next_pos @ cell_weights * actions)[:, None], next_pos, codes], axis=1)
    table = JointMoves(outcome, cell_weights, action_weights)
    for array in table:
        array.setflags(write=False)
    return table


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
    """What one batched step returns; per-agent views are computed when asked for.

    Args:
        agent_rewards: (B, K) float32, every agent's own reward r_i.
        team_rewards: (B,) float32, Σ_i r_i.
        shared: whether every agent receives the team sum (:attr:`rewards`).
        terminated: (B,) bool, every agent stands on its goal.
        truncated: (B,) bool, the step count reached ``max_cycles`` without termination.
        actions: (B, K) the actions taken.
        move_code: (B, K) int64 :func:`move_codes` of the step.
    """

    __slots__ = ("actions", "agent_rewards", "move_code", "shared", "team_rewards", "terminated", "truncated")

    def __init__(self, agent_rewards: np.ndarray, team_rewards: np.ndarray, shared: bool, terminated: np.ndarray,
                 truncated: np.ndarray, actions: np.ndarray, move_code: np.ndarray) -> None:
        self.agent_rewards = agent_rewards
        self.team_rewards = team_rewards
        self.shared = shared
        self.terminated = terminated
        self.truncated = truncated
        self.actions = actions
        self.move_code = move_code

    @property
    def rewards(self) -> np.ndarray:
        """(B, K) float32: the team sum for every agent when rewards are shared, else each agent's own."""
        if self.shared:
            return np.repeat(self.team_rewards[:, None], self.agent_rewards.shape[1], axis=1)
        return self.agent_rewards

    @property
    def moved(self) -> np.ndarray:
        """(B, K) bool, the agent changed cell."""
        return (self.move_code & 1).astype(bool)

    @property
    def blocked(self) -> np.ndarray:
        """(B, K) bool, the agent tried to move and stayed."""
        return (self.actions != 0) & ~self.moved


_REBUILT_ON_LOAD = ("_obs_flat", "_joint", "_reward_table")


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
    joint_table_limit: int = 1 << 19
    """Worlds whose joint-move table (:func:`joint_moves`) has at most this many entries step by table lookup."""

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
        self.move_table = move_table(self.size)

        b, k = self.num_worlds, self.num_agents
        self.pos = np.zeros((b, k), dtype=np.int64)
        self.goal = np.zeros((b, k), dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.obs = np.zeros((b, k, self.num_planes, self.size, self.size), dtype=np.float32)
        self._plane_size = n_cells
        self._world_offset = np.arange(b)[:, None] * (k * self.num_planes * n_cells)
        self._observer_offset = (np.arange(k) * (self.num_planes * n_cells))[:, None]
        self._own_plane_base = self._world_offset + self._observer_offset[:, 0]
        # per (world, agent): what turns a move code into the index of the reward table (see relative_rewards)
        self._goal_offset = np.zeros((b, k), dtype=np.int64)
        # the joint-move table's row of every world's current and goal positions (when the table is used)
        self._uses_joint_table = n_cells**k * NUM_ACTIONS**k <= self.joint_table_limit
        self._row = np.zeros(b, dtype=np.int64)
        self._goal_row = np.zeros(b, dtype=np.int64)
        # numpy takes 0-d array operands faster than Python scalars; in-place ufuncs on their own input are slower
        # than fresh arrays, so the hot path rebinds its state arrays
        self._one = np.array(1)
        self._max_cycles = np.array(self.max_cycles)
        self._ones = np.ones(k, dtype=np.float32)
        self._make_views()

    def _make_views(self) -> None:
        """Flat views of the state arrays, written through in the hot paths, and the shared tables; rebuilt after
        unpickling."""
        self._obs_flat = self.obs.reshape(-1)
        self._joint = joint_moves(self.size, self.num_agents) if self._uses_joint_table else None
        self._reward_table = relative_rewards(self.size, self.rewards)

    def __getstate__(self) -> dict:
        # pickling a view stores a copy, which would detach it from its array, and the move table is shared and
        # large: drop them, rebuild on load
        return {key: value for key, value in self.__dict__.items() if key not in _REBUILT_ON_LOAD}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._make_views()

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
        self.pos[worlds] = pos
        self.goal[worlds] = goal
        self.steps[worlds] = 0
        # a move code plus this offset is the reward-table entry of the agent's offset from its goal
        self._goal_offset[worlds] = _CODES_PER_CELL * ((self.size - 1) * 2 * self.size - padded_cells(self.size)[goal])
        if self._joint is not None:
            row_weights = self._joint.cell_weights * self._joint.num_joint_actions
            self._row[worlds] = pos @ row_weights
            self._goal_row[worlds] = goal @ row_weights
        self.obs[worlds] = 0.0
        self._write_reset_obs(worlds)

    def step(self, actions: np.ndarray) -> StepResult:
        """Move every agent in agent order, then score, terminate and truncate.

        Args:
            actions: (B, K) integer actions in [0, 5); validated by the faces.

        Returns:
            The step's rewards, terminations, truncations and move codes.
        """
        prev_pos = self.pos
        joint = self._joint
        if joint is not None:
            outcome = joint.outcome.take(actions.dot(joint.action_weights) + self._row, axis=0)
            k = self.num_agents
            self._row = row = outcome[:, 0]
            self.pos = pos = outcome[:, 1 : 1 + k]
            codes = outcome[:, 1 + k :]
            terminated = row == self._goal_row
        else:
            self.pos = pos = apply_moves(self.move_table, prev_pos, actions)
            codes = move_codes(self.size, prev_pos, actions, pos != prev_pos)
            terminated = (pos == self.goal).all(axis=1)
        agent_rewards = self._reward_table[codes + self._goal_offset]
        self.steps = steps = self.steps + self._one
        truncated = (steps >= self._max_cycles) > terminated  # on bools, a > b is a & ~b in one operation
        self._write_step_obs(prev_pos)
        return StepResult(agent_rewards, agent_rewards.dot(self._ones), self.shared_reward, terminated, truncated,
                          actions, codes)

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
