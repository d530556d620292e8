"""The batched grid world: positions, goals, obstacles, sequential moves, rewards and termination for B worlds at once.

Every task in commgrid is a :class:`GridWorld` subclass that adds its observation planes. The rules live here once, as
vectorised numpy over the batch; the batched face (:mod:`commgrid.vector`) steps B = N worlds with
:meth:`GridWorld.step` and the PettingZoo face (:mod:`commgrid.parallel`) one world with :meth:`GridWorld.step_one`,
which reads the same tables from scalar Python (numpy's per-call cost dominates at B = 1).

Conventions: a cell is the flat index ``row * size + col``; actions are 0 stay, 1 north (row - 1), 2 east (col + 1),
3 south (row + 1), 4 west (col - 1).

Each rule is one vectorised function: :func:`apply_moves` for movement (a loop over the K agents, vectorised over
worlds), :func:`step_rewards` for rewards. For speed they are also tabulated and shared by every world of a setting
(:func:`_shared`): :func:`joint_moves` over every joint position and joint action (when that table is small and there
are no obstacles), :func:`relative_rewards` over every offset from the goal. Tests hold every tabulated and scalar
path equal to the direct one.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import os
import struct
import weakref
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from wrappers._checks import check_choice, check_int, check_real
from wrappers.routing import sender_index

__all__ = [
    "ACTION_NAMES",
    "MAX_OBSTACLE_DENSITY",
    "MOVES",
    "NUM_ACTIONS",
    "OBS_DTYPES",
    "ONE_HOT_CHUNK",
    "REWARD_FIELDS",
    "GridWorld",
    "JointMoves",
    "RewardConfig",
    "StepResult",
    "apply_moves",
    "available_memory",
    "cell_dtype",
    "check_cells",
    "check_memory",
    "check_obs_dtype",
    "check_obstacle_density",
    "distinct_cells",
    "draw_layouts",
    "filled_zeros",
    "free_cells_connected",
    "joint_moves",
    "joint_table_entries",
    "make_world",
    "move_codes",
    "move_one_hots",
    "move_table",
    "obstacle_map",
    "padded_cells",
    "put_entries",
    "read_only",
    "relative_rewards",
    "resolve_in_turn",
    "sender_index",
    "sequential_moves",
    "step_rewards",
    "take_turns",
    "team_reward",
    "unmoved_codes",
    "validate_layout",
    "well_formed",
]


def read_only(values: Any, dtype: Any = np.int64) -> np.ndarray:
    """``values`` as a new read-only array of ``dtype``: the one way the package freezes its constant tables.

    Example:
        >>> read_only([1, 2]).flags.writeable
        False
    """
    array = np.array(values, dtype=dtype)
    array.setflags(write=False)
    return array


ACTION_NAMES = ("stay", "north", "east", "south", "west")
MOVES = read_only([[0, 0], [-1, 0], [0, 1], [1, 0], [0, -1]])
"""``MOVES[a]`` is the (row, col) step of action ``a`` (read-only)."""
NUM_ACTIONS = len(MOVES)
# a move code packs (cell, action, moved) as (padded cell * 5 + action) * 2 + moved, see move_codes
_CODES_PER_CELL = 2 * NUM_ACTIONS
MAX_OBSTACLE_DENSITY = 0.3
"""The largest ``obstacle_density``: denser maps are rarely connected, so layouts would take long to draw."""
OBS_DTYPES = ("float32", "uint8", "bool")
"""The observation dtypes a task can be built with (``obs_dtype``); the planes hold 0 and 1 in each."""


# ---------------------------------------------------------------------------------------------------------------
# tables shared by every world: built once per key, held while any world uses them
# ---------------------------------------------------------------------------------------------------------------
_SHARED: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_RECENT: collections.deque = collections.deque(maxlen=4)  # keeps the last few alive for short-lived envs


def _shared(key: tuple, build: Callable[[], Any]) -> Any:
    """The table of ``key``: built by ``build()`` once and shared by every world that holds it.

    Worlds keep a reference, so every world of one setting uses the same object, and a table that no world uses
    (and that is not among the last few built) is freed: tables never pile up per world.
    """
    table = _SHARED.get(key)
    if table is None:
        table = build()
        _SHARED[key] = table
        _RECENT.append(table)
    return table


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def move_table(size: int) -> np.ndarray:
    """Return the shared read-only (size², 5) table of the cell each action leads to; a move off the grid stays put.

    Args:
        size: the side of the square grid.

    Example:
        >>> move_table(3)[0].tolist()  # from the top-left corner: stay, north, east, south, west
        [0, 0, 1, 3, 0]
    """
    return _shared(("moves", size), lambda: _build_move_table(size))


def _build_move_table(size: int) -> np.ndarray:
    rows, cols = np.divmod(np.arange(size * size), size)
    target_rows = rows[:, None] + MOVES[:, 0]
    target_cols = cols[:, None] + MOVES[:, 1]
    on_grid = (target_rows >= 0) & (target_rows < size) & (target_cols >= 0) & (target_cols < size)
    return _frozen(np.where(on_grid, target_rows * size + target_cols, np.arange(size * size)[:, None]))


def apply_moves(
    moves: np.ndarray, pos: np.ndarray, actions: np.ndarray, obstacles: np.ndarray | None = None
) -> np.ndarray:
    """Move agents one at a time in agent order; a move off the grid, onto an obstacle or onto an occupied cell is
    blocked.

    This is the one statement of the movement rule: :class:`GridWorld` steps by its loop (:func:`take_turns`) or by a
    table tabulated from it (:func:`joint_moves`), and the oracle simulates with it; the single-world fast path
    (:meth:`GridWorld.step_one`) is tested equal to it. Inputs are not validated.

    Args:
        moves: the (cells, 5) table of :func:`move_table`.
        pos: (W, K) distinct cells per world.
        actions: (W, K) actions in [0, 5).
        obstacles: optional (W, cells) bool obstacle maps.

    Returns:
        The new (W, K) cells.

    Example:
        >>> apply_moves(move_table(3), np.array([[0, 1]]), np.array([[2, 2]])).tolist()  # agent 0 is blocked by 1
        [[0, 2]]
    """
    pos_t = pos.T
    targets = moves.reshape(-1).take(pos_t * NUM_ACTIONS + actions.T)
    if obstacles is not None:
        targets = np.where(np.take_along_axis(obstacles, targets.T, axis=1).T, pos_t, targets)
    return np.ascontiguousarray(take_turns(targets, pos_t, cell_dtype(len(moves)))[0].T)


def sequential_moves(moves: np.ndarray, pos: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """:func:`apply_moves` on agent-major arrays: ``pos`` and ``actions`` (K, W), ``moves`` the flat move table.

    Vectorised over worlds with a loop over the K agents: agent ``i``'s target is checked against every agent's
    cell at its turn (those before ``i`` where they went, those after where they are; its own cell only when it does
    not move). Agent-major rows keep every operation contiguous (a reduction over a short last axis is ten times
    slower in numpy).

    Returns:
        The new (K, W) cells, C-contiguous.

    Example:
        >>> sequential_moves(move_table(3).reshape(-1), np.array([[0], [1]]), np.array([[2], [2]])).tolist()
        [[0], [2]]
    """
    return take_turns(moves.take(pos * NUM_ACTIONS + actions), pos, cell_dtype(moves.size // NUM_ACTIONS))[0]


def resolve_in_turn(targets: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The loop of :func:`sequential_moves` (:func:`take_turns`, in int64): each agent in turn goes to its (K, W)
    target cell unless an agent stands there (itself included, which is staying or a move off the grid).

    Returns:
        The new (K, W) int64 cells.

    Example:
        >>> resolve_in_turn(np.array([[1], [2]]), np.array([[0], [1]])).tolist()  # 0 waits for 1, which leaves after
        [[0], [2]]
    """
    return take_turns(targets, pos)[0]


def cell_dtype(num_cells: int) -> np.dtype:
    """The smallest signed integer dtype that holds every cell index of ``num_cells`` cells.

    Example:
        >>> cell_dtype(100), cell_dtype(1600), cell_dtype(40000)
        (dtype('int8'), dtype('int16'), dtype('int32'))
    """
    return np.min_scalar_type(-int(num_cells))


def take_turns(targets: np.ndarray, pos: np.ndarray, dtype: Any = np.int64) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resolve_in_turn`, also saying who moved: returns the new (K, W) int64 cells and a (K, W) array of
    ``dtype``, 1 where the agent went to its target (a cell other than its own) and 0 where it stayed.

    Written for the batched step, where numpy's per-call cost and the processor's branch predictor, not the
    arithmetic, set the pace:

    - cells are compared in ``dtype``, which must hold every cell: :func:`cell_dtype` gives int8 up to 11×11 and
      int16 up to 181×181, an eighth or a quarter of int64's bytes;
    - an agent's move is added as arithmetic, ``cell += (target - cell) * moved``, not written through a mask:
      ``np.putmask`` and ``np.where`` branch on every element, and on the fresh random mask of every step half those
      branches are mispredicted (the masked loop took twice its micro-benchmark time inside the step).

    Example:
        >>> cells, moved = take_turns(np.array([[1], [1]]), np.array([[0], [2]]), cell_dtype(9))
        >>> cells.tolist(), moved.tolist()  # agent 1 finds cell 1 taken by agent 0, which went first
        ([[1], [2]], [[1], [0]])
    """
    now = np.array(pos, dtype=dtype, order="C")  # a copy, updated agent by agent
    wanted = targets.astype(dtype, copy=False)
    step = wanted - now
    moved = np.empty(now.shape, dtype)
    for i in range(now.shape[0]):
        moved[i] = (now != wanted[i]).all(axis=0)
        now[i] += step[i] * moved[i]
    return now.astype(np.int64), moved


def _selected(worlds: np.ndarray | None) -> np.ndarray | slice:
    """``worlds`` as an index into the per-world arrays, ``slice(None)`` for every world when None: on a few worlds
    basic indexing costs a fraction of an index array's (views instead of copies)."""
    return slice(None) if worlds is None else worlds


def padded_cells(size: int) -> np.ndarray:
    """Return each cell's index on a grid of row stride ``2 * size - 1`` (shared, read-only, (size²,) int64).

    The difference of two padded cells identifies their (Δrow, Δcol) uniquely, since |Δcol| < size; the reward
    table (:func:`relative_rewards`) is indexed by it.

    Example:
        >>> padded_cells(3).tolist()
        [0, 1, 2, 5, 6, 7, 10, 11, 12]
    """
    def build() -> np.ndarray:
        cells = np.arange(size * size)
        return _frozen(cells // size * (size - 1) + cells)

    return _shared(("padded", size), build)


def unmoved_codes(size: int) -> np.ndarray:
    """The shared read-only table of :func:`move_codes` of every (cell, action) with ``moved`` False, indexed by
    ``cell * 5 + action`` (a move that changed cell adds 1).

    Example:
        >>> int(unmoved_codes(3)[4 * 5 + 2]) + 1 == int(move_codes(3, np.array(4), np.array(2), np.array(True)))
        True
    """
    cells, actions = np.arange(size * size)[:, None], np.arange(NUM_ACTIONS)
    return _shared(("unmoved", size), lambda: _frozen(move_codes(size, cells, actions, False).reshape(-1)))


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


def relative_rewards(size: int, rewards: RewardConfig) -> np.ndarray:
    """Tabulate :func:`step_rewards` by move code relative to the goal (shared, read-only float32).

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
    return _shared(("rewards", size, rewards), lambda: _build_relative_rewards(size, rewards))


def _build_relative_rewards(size: int, rewards: RewardConfig) -> np.ndarray:
    span = 2 * size - 1
    delta_row, delta_col, action, moved = np.meshgrid(
        np.arange(span) - (size - 1), np.arange(span) - (size - 1), np.arange(NUM_ACTIONS), [False, True],
        indexing="ij",
    )
    d_before = np.abs(delta_row) + np.abs(delta_col)
    d_after = np.abs(delta_row + moved * MOVES[action, 0]) + np.abs(delta_col + moved * MOVES[action, 1])
    return _frozen(step_rewards(rewards, action, moved, d_before, d_after).reshape(-1))


class _ScalarTables:
    """The move and reward tables as Python lists, read by the single-world path (:meth:`GridWorld.step_one`)."""

    __slots__ = ("__weakref__", "code_base", "moves", "rewards")

    def __init__(self, size: int, rewards: RewardConfig) -> None:
        self.moves = move_table(size).reshape(-1).tolist()
        self.code_base = (padded_cells(size) * _CODES_PER_CELL).tolist()  # the move code of staying, unmoved
        self.rewards = relative_rewards(size, rewards).tolist()


def _scalar_tables(size: int, rewards: RewardConfig) -> _ScalarTables:
    return _shared(("scalar", size, rewards), lambda: _ScalarTables(size, rewards))


def validate_layout(size: int, pos: Any, goal: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check a batch of positions and goals and return them as int64 arrays: the one layout check.

    Args:
        size: side of the square grid (at least 1).
        pos: integer cells ``(..., K)``, distinct along the last axis.
        goal: integer cells of the same shape, distinct along the last axis.

    Returns:
        ``(pos, goal)`` as int64 arrays.

    Raises:
        TypeError: if ``size`` is not an int or the cells are not integers.
        ValueError: if the shapes differ, a cell is outside ``[0, size**2)`` or two agents share a position or a goal.

    Example:
        >>> validate_layout(3, [0, 4], [8, 2])[0].dtype
        dtype('int64')
    """
    size = check_int("size", size, minimum=1)
    pos = check_cells("pos", pos, size)
    goal = check_cells("goal", goal, size)
    if pos.shape != goal.shape:
        raise ValueError(f"pos and goal must have the same shape, got {pos.shape} and {goal.shape}")
    return pos, goal


def check_cells(name: str, cells: Any, size: int) -> np.ndarray:
    """``cells`` as int64 cell indices of a ``size`` grid, distinct along the last axis (TypeError/ValueError naming
    ``name`` otherwise)."""
    array = np.asarray(cells)
    if array.dtype == bool or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"{name} must hold integer cell indices, got dtype {array.dtype}")
    if array.ndim == 0:
        raise ValueError(f"{name} must have an agent axis (..., K), got a scalar")
    outside = (array < 0) | (array >= size * size)
    if outside.any():
        raise ValueError(f"{name} must hold cells in [0, {size * size}) for size {size}, got {array[outside][0]}")
    ordered = np.sort(array, axis=-1)
    repeated = ordered[..., 1:] == ordered[..., :-1]
    if repeated.any():
        raise ValueError(f"{name} must be distinct within a world, got cell {ordered[..., 1:][repeated][0]} twice")
    return array.astype(np.int64)


def available_memory() -> int | None:
    """Bytes of memory the machine can still give (``MemAvailable`` on Linux, else physical memory), or None."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(what: str, nbytes: int) -> None:
    """Refuse at once, with the estimate, a setting that would need more memory than the machine has.

    Raises:
        ValueError: if ``nbytes`` exceeds :func:`available_memory`.

    Example:
        >>> check_memory("a tiny world", 1000)
    """
    available = available_memory()
    if available is not None and nbytes > available:
        raise ValueError(
            f"{what} would need about {nbytes / 2**30:.1f} GiB of memory, but only {available / 2**30:.1f} GiB "
            f"is available; use a smaller grid or fewer worlds"
        )


class JointMoves:
    """:func:`apply_moves` tabulated over every joint position and joint action of K agents on one grid.

    A joint position ``p`` (the K cells as digits in base size², agent 0 most significant) and a joint action ``a``
    (the K actions in base 5) index the entry ``p * 5**K + a``. Iterating yields the three arrays.

    Args:
        outcome: (P·A, 1 + 2K) int64; per entry the next joint position times ``5**K`` (the row of the next step),
            the K cells after the move and every agent's :func:`move_codes`, so that one gather reads all three.
        cell_weights: (K,) int64, a joint position is ``pos @ cell_weights``.
        action_weights: (K,) int64, a joint action is ``actions @ action_weights``.
    """

    __slots__ = ("__weakref__", "action_weights", "cell_weights", "outcome")

    def __init__(self, outcome: np.ndarray, cell_weights: np.ndarray, action_weights: np.ndarray) -> None:
        self.outcome = outcome
        self.cell_weights = cell_weights
        self.action_weights = action_weights

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.outcome, self.cell_weights, self.action_weights))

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


def joint_table_entries(size: int, num_agents: int) -> int:
    """The number of entries of :func:`joint_moves`'s table, ``size**(2K) * 5**K``.

    Example:
        >>> joint_table_entries(10, 2)
        250000
    """
    return (size * size * NUM_ACTIONS) ** num_agents


def joint_moves(size: int, num_agents: int) -> JointMoves:
    """Tabulate :func:`apply_moves` for ``num_agents`` on a ``size`` × ``size`` grid (shared, read-only arrays).

    There are :func:`joint_table_entries` entries; the table pays off when that is small (10×10 and 2 agents:
    250,000). One table per (size, K) is shared by every world (see :func:`_shared`).

    Args:
        size: the side of the grid.
        num_agents: K.

    Example:
        >>> table = joint_moves(3, 2)
        >>> entry = (0 * 9 + 1) * 25 + 2 * 5 + 2  # agents on cells 0 and 1, both move east
        >>> table.next_pos[entry].tolist()
        [0, 2]
    """
    return _shared(("joint", size, num_agents), lambda: _build_joint_moves(size, num_agents))


def _build_joint_moves(size: int, num_agents: int) -> JointMoves:
    cells, actions = size * size, NUM_ACTIONS**num_agents
    cell_weights = cells ** np.arange(num_agents - 1, -1, -1)
    action_weights = NUM_ACTIONS ** np.arange(num_agents - 1, -1, -1)
    pos = np.repeat(np.arange(cells**num_agents)[:, None] // cell_weights % cells, actions, axis=0)
    joint_actions = np.tile(np.arange(actions)[:, None] // action_weights % NUM_ACTIONS, (cells**num_agents, 1))
    next_pos = apply_moves(move_table(size), pos, joint_actions)
    codes = move_codes(size, pos, joint_actions, next_pos != pos)
    outcome = np.concatenate([(next_pos @ cell_weights * actions)[:, None], next_pos, codes], axis=1)
    return JointMoves(*(_frozen(array) for array in (outcome, cell_weights, action_weights)))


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
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, check_real(field.name, getattr(self, field.name)))


REWARD_FIELDS = tuple(field.name for field in dataclasses.fields(RewardConfig))
"""The names of the reward constants, in order: the envs take them as keyword arguments."""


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


_FLOAT32 = struct.Struct("f")  # packing rounds to the nearest float32, as numpy's cast does


def team_reward(agent_rewards: list[float]) -> float:
    """Σ_i r_i as the batched path computes it: summed in float64 (exact for the tables' float32 values, so in any
    order), then rounded once to float32.

    Example:
        >>> team_reward([-0.30000001192092896, -0.4000000059604645])
        -0.7000000476837158
    """
    return _FLOAT32.unpack(_FLOAT32.pack(sum(agent_rewards)))[0]


def check_obstacle_density(obstacle_density: Any) -> float:
    """``obstacle_density`` as a float in [0, :data:`MAX_OBSTACLE_DENSITY`] (TypeError/ValueError naming it).

    Example:
        >>> check_obstacle_density(0.1)
        0.1
    """
    return check_real("obstacle_density", obstacle_density, 0.0, MAX_OBSTACLE_DENSITY)


def check_obs_dtype(obs_dtype: Any) -> np.dtype:
    """``obs_dtype`` (a name of :data:`OBS_DTYPES` or the numpy type) as a numpy dtype.

    Example:
        >>> check_obs_dtype("uint8"), check_obs_dtype(np.bool_)
        (dtype('uint8'), dtype('bool'))
    """
    if (isinstance(obs_dtype, type) and issubclass(obs_dtype, np.generic)) or isinstance(obs_dtype, np.dtype):
        obs_dtype = np.dtype(obs_dtype).name
    return np.dtype(check_choice("obs_dtype", obs_dtype, OBS_DTYPES))


ONE_HOT_CHUNK = 4096
"""Entries per chunk of :func:`move_one_hots`: a chunk's cache lines (~1.4 per entry, ~370 KB) fit the L2 cache."""

DENSE_CLEAR_ENTRIES = 4096
"""A reset of worlds holding at most this many observation entries in all zeroes them whole; larger ones clear only
the entries the old episodes set (finding those costs ~15 µs, zeroing one 10×10 world's 400 entries ~2)."""


def move_one_hots(obs_flat: np.ndarray, old: np.ndarray, new: np.ndarray) -> None:
    """Move one-hot observation entries: clear the flat indices ``old``, then set the same-shaped ``new`` to 1.

    An entry that stays (``old == new``) ends at 1. Beyond one chunk (:data:`ONE_HOT_CHUNK` entries) the writes
    miss the cache, so:

    - only the entries that move are written (finding them costs two passes over the indices, more than the writes
      they save while these hit the cache; beyond, the N = 16384 and K = 8 steps ran 7–11% faster);
    - the two scatters go chunk by chunk, so that the set finds in the cache the lines the clear has just touched (an
      entry's old and new cells mostly share a line): at N = 16384 a clear of every entry evicted them before the set,
      which missed a second time (the step was 10–15% slower).

    Example:
        >>> obs = np.array([1.0, 0.0, 0.0, 1.0])
        >>> move_one_hots(obs, np.array([0, 3]), np.array([1, 3]))
        >>> obs.tolist()
        [0.0, 1.0, 0.0, 1.0]
    """
    chunks = ((old, new),)  # one chunk as given: the common case pays no reshaping or slicing
    if old.size > ONE_HOT_CHUNK:
        old, new = old.reshape(-1), new.reshape(-1)
        moving = np.flatnonzero(old != new)
        old, new = old.take(moving), new.take(moving)
        chunks = [(old[start : start + ONE_HOT_CHUNK], new[start : start + ONE_HOT_CHUNK])
                  for start in range(0, old.size, ONE_HOT_CHUNK)]
    for old_chunk, new_chunk in chunks:
        obs_flat[old_chunk] = 0
        obs_flat[new_chunk] = 1


class _SingleWorld:
    """The state of a one-world :class:`GridWorld` as Python lists, for :meth:`GridWorld.step_one` (plain attributes:
    ``pos``, ``goal``, ``offsets``, ``steps`` and the tables, plus what the task adds)."""


class GridWorld(ABC):
    """B grid worlds of K agents with private goals, stepped together; subclasses add observation planes.

    Args:
        num_worlds: B, the number of worlds stepped together.
        size: the grid is ``size`` × ``size`` cells (≥ 2).
        num_agents: K (≥ 1); K starts and K goals must fit on distinct cells.
        max_cycles: steps after which an episode truncates (≥ 1).
        rewards: the reward constants.
        shared_reward: every agent receives the team sum Σ r_i when True, its own r_i otherwise.
        obs_dtype: the dtype of the observation planes (and of :meth:`state`): "float32" (default), "uint8" or
            "bool"; the planes hold 0 and 1 in each.
        obstacle_density: the fraction of cells that are obstacles, in [0, 0.3] (default 0): ``round(density ·
            size²)`` cells per world, drawn at every reset so that the free cells form one 4-connected region (every
            start reaches every goal). Obstacles block moves like the grid's edge. With a density above 0 every
            observation gains one last plane, the obstacle map, and so does :meth:`state`.

    Subclasses set :attr:`num_planes` and implement :meth:`_obs_entries` (the full observation of some worlds as
    sparse entries), :meth:`_on_place`, :meth:`_write_step_obs` and :meth:`_write_step_obs_one`, writing only the
    observation cells that change into :attr:`obs`, shaped (B, K, C, size, size).
    """

    min_agents: int = 1
    joint_table_limit: int = 1 << 19
    """Worlds whose joint-move table (:func:`joint_moves`) has at most this many entries step by table lookup."""
    rebuilt_on_load: tuple[str, ...] = (
        "_obs_flat", "_obstacles_flat", "_joint", "_row_weights", "_reward_table", "move_table", "_move_flat",
        "_code_base", "_goal_offsets", "_unmoved_codes", "_single_world_constants",
    )
    """Attributes left out of a pickle and rebuilt after it: views, shared tables and cached lists (tasks add
    theirs)."""

    def __init__(
        self,
        num_worlds: int,
        size: int = 10,
        num_agents: int = 2,
        max_cycles: int = 256,
        rewards: RewardConfig | None = None,
        shared_reward: bool = True,
        obs_dtype: Any = "float32",
        obstacle_density: float = 0.0,
    ) -> None:
        self.num_worlds = check_int("num_worlds", num_worlds, minimum=1)
        self.size = check_int("size", size, minimum=2)
        self.num_agents = check_int("num_agents", num_agents, minimum=self.min_agents)
        if 2 * self.num_agents > self.size**2:
            raise ValueError(
                f"num_agents={num_agents} needs {2 * num_agents} distinct start and goal cells, "
                f"but a {size}x{size} grid has only {size * size}"
            )
        self.max_cycles = check_int("max_cycles", max_cycles, minimum=1)
        if rewards is None:
            rewards = RewardConfig()
        if not isinstance(rewards, RewardConfig):
            raise TypeError(f"rewards must be a RewardConfig, got {rewards!r}")
        self.rewards = rewards
        if not isinstance(shared_reward, bool | np.bool_):
            raise TypeError(f"shared_reward must be a bool, got {shared_reward!r}")
        self.shared_reward = bool(shared_reward)
        self.obs_dtype = check_obs_dtype(obs_dtype)
        self.obstacle_density = check_obstacle_density(obstacle_density)
        n_cells = self.size**2
        b, k = self.num_worlds, self.num_agents
        self.num_obstacles = round(self.obstacle_density * n_cells)
        if self.num_obstacles + 2 * k > n_cells:
            raise ValueError(
                f"obstacle_density={obstacle_density} leaves {n_cells - self.num_obstacles} free cells, fewer than "
                f"the {2 * k} distinct start and goal cells of num_agents={k}"
            )
        self.obstacle_planes = int(self.obstacle_density > 0)
        """1 when the observations and the state end with the obstacle map, else 0."""
        # obstacles differ per world, so a world with them steps by the rules, not by the joint table
        self._uses_joint_table = (
            joint_table_entries(self.size, k) <= self.joint_table_limit and not self.obstacle_planes
        )
        check_memory(f"{type(self).__name__}(num_worlds={b}, size={self.size}, num_agents={k})", self.memory_estimate())

        # agent-major (K, B) copies keep the batched step's operations contiguous; without the joint table, pos is
        # the (B, K) view of _pos_t
        self._pos_t = None if self._uses_joint_table else np.zeros((k, b), dtype=np.int64)
        self.pos = np.zeros((b, k), dtype=np.int64) if self._uses_joint_table else self._pos_t.T
        self.goal = np.zeros((b, k), dtype=np.int64)
        self._goal_t = np.zeros((k, b), dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.obs = np.zeros((b, k, self.num_planes, self.size, self.size), dtype=self.obs_dtype)
        self.obs.fill(0)  # commit the pages now: later writes to untouched pages would fault one page at a time
        self.obstacles = np.zeros((b, n_cells), dtype=bool)
        """(B, size²) bool, True on the obstacle cells of each world."""
        self._obstacle_cells = np.zeros((b, self.num_obstacles), dtype=np.int64)
        self._cell_offset = np.arange(b) * n_cells  # a world's first entry in the flat obstacle map
        self._plane_size = n_cells
        self._world_offset = np.arange(b)[:, None] * (k * self.num_planes * n_cells)
        self._observer_offset = (np.arange(k) * (self.num_planes * n_cells))[:, None]
        self._own_plane_base = self._world_offset + self._observer_offset[:, 0]
        # per (agent, world): what turns a move code into the index of the reward table (see relative_rewards)
        self._goal_offset_t = np.zeros((k, b), dtype=np.int64)
        # the joint-move table's row of every world's current and goal positions (when the table is used)
        self._row = np.zeros(b, dtype=np.int64)
        self._goal_row = np.zeros(b, dtype=np.int64)
        # numpy takes 0-d array operands faster than Python scalars; in-place ufuncs on their own input are slower
        # than fresh arrays, so the hot path rebinds its state arrays
        self._one = np.array(1)
        self._max_cycles = np.array(self.max_cycles)
        self._scalar: _SingleWorld | None = None  # the lists of step_one, while it is the path in use
        self._make_views()

    def memory_estimate(self) -> int:
        """Bytes this world set needs: its observation buffers, per-world state and the shared tables it uses."""
        b, k, cells = self.num_worlds, self.num_agents, self.size**2
        offsets = (2 * self.size - 1) ** 2
        per_world = k * self.num_planes * cells * self.obs_dtype.itemsize + 8 * (6 * k + 8 * k * k + 4) + cells
        shared = cells * 8 * (NUM_ACTIONS + 2) + offsets * (_CODES_PER_CELL * 4 + 8)
        if self._uses_joint_table:
            shared += joint_table_entries(self.size, k) * 8 * (4 * k + 2)  # the table and its build's temporaries
        if b == 1:
            shared += cells * NUM_ACTIONS * 40 + offsets * _CODES_PER_CELL * 32  # step_one's lists
        return b * per_world + shared

    def _make_views(self) -> None:
        """Flat views of the state arrays, written through in the hot paths, and the shared tables; rebuilt after
        unpickling."""
        self._obs_flat = self.obs.reshape(-1)
        self._obstacles_flat = self.obstacles.reshape(-1)
        if self._pos_t is not None:
            self.pos = self._pos_t.T
        self._joint = joint_moves(self.size, self.num_agents) if self._uses_joint_table else None
        if self._joint is not None:  # a joint position's row of the joint-move table: cells @ these
            self._row_weights = self._joint.cell_weights * self._joint.num_joint_actions
        self._reward_table = relative_rewards(self.size, self.rewards)
        self.move_table = move_table(self.size)
        self._move_flat = self.move_table.reshape(-1)
        self._code_base = padded_cells(self.size) * _CODES_PER_CELL  # the move code of staying, unmoved
        # per goal cell: a move code plus this is the reward-table entry of the agent's offset from that goal
        self._goal_offsets = _CODES_PER_CELL * ((self.size - 1) * 2 * self.size - padded_cells(self.size))
        self._unmoved_codes = unmoved_codes(self.size)
        self._cell_dtype = cell_dtype(self.size**2)  # what the batched step compares cells in (see take_turns)

    def __getstate__(self) -> dict:
        # pickling a view stores a copy, which would detach it from its array, and the tables are shared and
        # large: drop them, rebuild on load (step_one's lists and memoryviews too: they are rebuilt when next used)
        views = self.rebuilt_on_load if self._pos_t is None else (*self.rebuilt_on_load, "pos")
        state = {key: value for key, value in self.__dict__.items() if key not in views}
        state["_scalar"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._make_views()
        self._after_single_world_steps()  # what the batched step keeps, in case step_one ran last

    @property
    @abstractmethod
    def num_planes(self) -> int:
        """C, the number of observation planes per agent."""

    @abstractmethod
    def _obs_entries(self, worlds: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray | int]:
        """The observation of ``worlds`` as sparse entries, computed from :attr:`pos` and :attr:`goal`.

        ``worlds`` indexes the per-world arrays: world indices, or ``slice(None)`` for every world (as in
        :meth:`_on_place`).

        Returns:
            ``(index, values)``: flat indices into :attr:`obs` (W, ...) of every entry that may be non-zero, and
            their values (broadcastable); every other entry of those worlds is zero.
        """

    @abstractmethod
    def _on_place(self, worlds: np.ndarray | slice) -> None:
        """Update what the task keeps per episode for the freshly placed ``worlds``."""

    @abstractmethod
    def _write_step_obs(self, prev_pos: np.ndarray) -> None:
        """Update the observation cells that the step from ``prev_pos`` to :attr:`pos` changed (every world)."""

    @abstractmethod
    def _write_step_obs_one(self, prev: list[int], pos: list[int], world: _SingleWorld) -> None:
        """The same for the one world of :meth:`step_one`, from its cells before and after as lists."""

    @abstractmethod
    def _single_world_state(self, world: _SingleWorld) -> None:
        """Add the task's per-episode lists to ``world`` (the state :meth:`step_one` reads)."""

    def obs_index(self, plane: np.ndarray, cell: np.ndarray, worlds: np.ndarray | None = None) -> np.ndarray:
        """Flat indices into :attr:`obs` of (world, observer, plane, cell), broadcast as (W, K, ...).

        Args:
            plane: planes, shaped (K, M) (observer, slot) or broadcastable to ``cell``.
            cell: cells, shaped (W, K, M).
            worlds: the W world indices, or a slice of the worlds (all worlds when None).
        """
        offset = self._world_offset if worlds is None else self._world_offset[worlds]
        return offset[..., None] + self._observer_offset + plane * self._plane_size + cell

    def reset(self, rng: np.random.Generator, worlds: np.ndarray | None = None) -> None:
        """Draw new starts and goals for ``worlds`` (all when None) from ``rng`` and write their observations.

        Starts are distinct; goals are distinct and on no start cell: the 2K cells are uniform over the distinct
        tuples, drawn in O(K) per world (rejection of the rare draws with a repeated cell) unless the grid is so
        crowded that repeats are common, where a random order of all cells is used.

        Args:
            rng: the generator to draw from.
            worlds: indices of the worlds to reset.
        """
        k, m = self.num_agents, self.num_obstacles
        cells = draw_layouts(rng, self.num_worlds if worlds is None else len(worlds), self.size, k, m)
        self._place(cells[:, :k], cells[:, k : 2 * k], _selected(worlds), cells[:, 2 * k :])

    def place(self, pos: Any, goal: Any, worlds: np.ndarray | None = None, obstacles: Any = None) -> None:
        """Start ``worlds`` (all when None) from given cells: for scripted scenarios and tests.

        Args:
            pos: (W, K) distinct start cells per world (flat ``row * size + col``).
            goal: (W, K) distinct goal cells per world.
            worlds: the W world indices.
            obstacles: (W, num_obstacles) distinct obstacle cells per world, on no start or goal; None keeps the
                worlds' obstacles (there must be none on the new cells).

        Example:
            >>> from commgrid.tasks import HiddenGoalWorld
            >>> world = HiddenGoalWorld(num_worlds=1, size=3)
            >>> world.place([[0, 1]], [[8, 7]])
            >>> world.positions().tolist()
            [[[0, 0], [0, 1]]]
        """
        shape = (self.num_worlds if worlds is None else len(worlds), self.num_agents)
        worlds = _selected(worlds)
        pos, goal = validate_layout(self.size, pos, goal)
        if pos.shape != shape:
            raise ValueError(f"pos and goal must be integer cells shaped {shape}, got {pos.shape}")
        if obstacles is None:
            obstacles = self._obstacle_cells[worlds]
        obstacles = check_cells("obstacles", obstacles, self.size)
        if obstacles.shape != (shape[0], self.num_obstacles):
            expected = (shape[0], self.num_obstacles)
            raise ValueError(f"obstacles must be cells shaped {expected}, got {obstacles.shape}")
        for name, cells in (("pos", pos), ("goal", goal)):
            if (cells[:, :, None] == obstacles[:, None, :]).any():
                raise ValueError(f"{name} cells must not be obstacles, got {cells.tolist()}")
        self._place(pos, goal, worlds, obstacles)

    def _place(self, pos: np.ndarray, goal: np.ndarray, worlds: np.ndarray | slice, obstacles: np.ndarray) -> None:
        # write only what changes: clear the entries the old episode set (a few worlds' planes: all of them, which
        # costs less than finding those entries), then set the new episode's
        if len(pos) * self.obs[0].size <= DENSE_CLEAR_ENTRIES:
            self.obs[worlds] = 0
        else:
            for old_index in self._all_obs_entries(worlds)[0]:
                self._obs_flat[old_index] = 0
        if self.num_obstacles:
            self.obstacles[worlds] = False
            self._obstacle_cells[worlds] = obstacles
            self.obstacles[np.arange(self.num_worlds)[worlds][:, None], obstacles] = True
        self.pos[worlds] = pos
        self.goal[worlds] = goal
        self._goal_t[:, worlds] = goal.T
        self.steps[worlds] = 0
        self._goal_offset_t[:, worlds] = self._goal_offsets[goal.T]
        if self._scalar is not None:
            self._scalar = None
            if not isinstance(worlds, slice):  # placing every world rewrites all of it
                self._after_single_world_steps()
        if self._joint is not None:
            self._row[worlds] = pos @ self._row_weights
            self._goal_row[worlds] = goal @ self._row_weights
        self._on_place(worlds)
        for index, values in zip(*self._all_obs_entries(worlds)):
            self._obs_flat[index] = values

    def _all_obs_entries(self, worlds: np.ndarray | slice) -> tuple[list[np.ndarray], list[np.ndarray | int]]:
        """The task's :meth:`_obs_entries` and, with obstacles, every observer's last plane (the obstacle map)."""
        index, values = self._obs_entries(worlds)
        if not self.obstacle_planes:
            return [index], [values]
        plane = np.full((self.num_agents, 1), self.num_planes - 1)
        obstacle_index = self.obs_index(plane, self._obstacle_cells[worlds][:, None, :], worlds)
        return [index, obstacle_index], [values, 1]

    def step(self, actions: np.ndarray) -> StepResult:
        """Move every agent in agent order, then score, terminate and truncate.

        Args:
            actions: (B, K) integer actions in [0, 5); validated by the faces.

        Returns:
            The step's rewards, terminations, truncations and move codes.
        """
        if self._scalar is not None:
            self._scalar = None
            self._after_single_world_steps()
        joint = self._joint
        actions_t = actions.T
        if joint is not None:
            prev_pos = self.pos
            joint_action = actions_t[0]
            for agent_actions in actions_t[1:]:  # base-5 digits, agent 0 first (integer dot products are slow)
                joint_action = joint_action * NUM_ACTIONS + agent_actions
            outcome = joint.outcome.take(joint_action + self._row, axis=0)
            k = self.num_agents
            self._row = row = outcome[:, 0]
            self.pos = outcome[:, 1 : 1 + k]
            codes_t = outcome[:, 1 + k :].T
            terminated = row == self._goal_row
        else:
            prev_t = self._pos_t
            prev_pos = prev_t.T
            index_t = prev_t * NUM_ACTIONS + actions_t  # (cell, action), the row of both tables
            targets = self._move_flat.take(index_t)
            if self.num_obstacles:  # an obstacle blocks like the grid's edge: the target is the agent's own cell
                targets = np.where(self._obstacles_flat.take(targets + self._cell_offset), prev_t, targets)
            pos_t, moved_t = take_turns(targets, prev_t, self._cell_dtype)
            self._pos_t, self.pos = pos_t, pos_t.T
            codes_t = self._unmoved_codes.take(index_t) + moved_t
            terminated = (pos_t == self._goal_t).all(axis=0)
        rewards_t = self._reward_table.take(codes_t + self._goal_offset_t)
        self.steps = steps = self.steps + self._one
        truncated = (steps >= self._max_cycles) > terminated  # on bools, a > b is a & ~b in one operation
        self._write_step_obs(prev_pos)
        # the team sum as team_reward computes it: exactly in float64 (any order), rounded once to float32
        team_rewards = np.add.reduce(rewards_t, axis=0, dtype=np.float64).astype(np.float32)
        return StepResult(rewards_t.T, team_rewards, self.shared_reward, terminated, truncated, actions, codes_t.T)

    def step_one(self, actions: list[int]) -> tuple[list[float], float, bool, bool]:
        """:meth:`step` for a world set of one world, in scalar Python over the same tables.

        At B = 1 numpy's per-call cost dominates, so this reads the move and reward tables as lists (the movement
        rule as in :func:`apply_moves`, one agent at a time, blocked by any agent's cell at its turn) and writes only
        the observation entries that change. Tests hold it equal to :meth:`step`.

        Args:
            actions: the K actions as Python ints in [0, 5), validated by the face.

        Returns:
            ``(agent_rewards, team_reward, terminated, truncated)``: Python floats and bools.
        """
        world = self._scalar
        if world is None:
            world = self._scalar = self._single_world()
        pos, pos_view = world.pos, world.pos_view
        prev = pos.copy()
        tables, obstacles = world.tables, world.obstacles
        moves, table, base = tables.moves, tables.rewards, tables.code_base
        offsets, agent_rewards = world.offsets, []
        # an agent's cell is final after its own turn, so its reward and position are written there; a loop over
        # indices, as enumerate(zip(...)) costs more than the K = 2 lookups it saves
        for i in range(len(pos)):
            action, here = actions[i], pos[i]
            target = moves[here * NUM_ACTIONS + action]
            moved = target != here and target not in pos and target not in obstacles
            if moved:
                pos[i] = pos_view[i] = target
            agent_rewards.append(table[base[here] + action + action + moved + offsets[i]])
        world.steps = steps = world.steps + 1
        world.steps_view[0] = steps
        terminated = pos == world.goal
        truncated = steps >= self.max_cycles and not terminated
        self._write_step_obs_one(prev, pos, world)
        return agent_rewards, team_reward(agent_rewards), terminated, truncated

    def _single_world(self) -> _SingleWorld:
        if self.num_worlds != 1:
            raise ValueError(f"step_one steps a world set of one world, this one has {self.num_worlds}")
        world = _SingleWorld()
        world.tables, world.one, world.zero = self._single_world_constants
        # memoryviews of the arrays: item writes through them cost a fraction of numpy's scalar assignment
        if self._pos_t is None:
            self.pos = np.ascontiguousarray(self.pos)  # the joint table's step leaves a strided view
            world.pos_view = memoryview(self.pos.reshape(-1))
        else:
            world.pos_view = memoryview(self._pos_t.reshape(-1))
        self.steps = np.ascontiguousarray(self.steps)
        world.steps_view = memoryview(self.steps)
        world.obs_view = memoryview(self._obs_flat)
        world.pos = self.pos[0].tolist()
        world.obstacles = frozenset(self._obstacle_cells[0].tolist())
        world.goal = self.goal[0].tolist()
        world.offsets = self._goal_offset_t[:, 0].tolist()
        world.steps = int(self.steps[0])
        self._single_world_state(world)
        return world

    @functools.cached_property
    def _single_world_constants(self) -> tuple[_ScalarTables, Any, Any]:
        """What every :meth:`_single_world` shares: the scalar tables and the observations' one and zero as Python
        scalars (built on the first one-world step, not for batched worlds)."""
        return _scalar_tables(self.size, self.rewards), self.obs_dtype.type(1).item(), self.obs_dtype.type(0).item()

    def _after_single_world_steps(self) -> None:
        """Rebuild what the batched step keeps between steps after :meth:`step_one` has moved the agents (tasks
        extend it). It rebuilds only state that a placement rewrites for the worlds it places (:meth:`_place`,
        :meth:`_on_place`), so a placement of every world skips it."""
        if self._joint is not None:
            self._row = self.pos @ self._row_weights

    def state(self, worlds: np.ndarray | None = None) -> np.ndarray:
        """Return the global state: for every agent in order its position plane then its goal plane (then the
        obstacle map, with obstacles).

        Args:
            worlds: indices of the worlds (all when None).

        Returns:
            (W, 2K (+1), size, size) of the observation dtype.
        """
        num_worlds = self.num_worlds if worlds is None else len(worlds)
        return filled_zeros((num_worlds, *self.state_shape), self.obs_dtype, self.state_entries(worlds))

    @property
    def state_shape(self) -> tuple[int, int, int]:
        """The shape (2K (+1), size, size) of one world's global state."""
        return 2 * self.num_agents + self.obstacle_planes, self.size, self.size

    def state_entries(self, worlds: np.ndarray | None = None) -> list[np.ndarray]:
        """The ones of :meth:`state` as flat indices into a (W, 2K (+1), size, size) array; every other entry is 0.

        Args:
            worlds: indices of the worlds (all when None).
        """
        pos = self.pos if worlds is None else self.pos[worlds]
        goal = self.goal if worlds is None else self.goal[worlds]
        w, k = pos.shape
        cells = self._plane_size
        world_base = np.arange(w)[:, None] * (self.state_shape[0] * cells)
        base = world_base + np.arange(0, 2 * k * cells, 2 * cells)
        entries = [base + pos, base + cells + goal]
        if self.num_obstacles:
            obstacles = self._obstacle_cells if worlds is None else self._obstacle_cells[worlds]
            entries.append(world_base + 2 * k * cells + obstacles)
        return entries

    def observations(self, worlds: np.ndarray) -> np.ndarray:
        """A new array of the current observations of ``worlds`` (W, K, C, size, size), written from their sparse
        entries into fresh zeros (cheaper than copying the dense planes of large grids; equal to ``obs[worlds]``).

        Args:
            worlds: the W world indices.
        """
        return filled_zeros((len(worlds), *self.obs.shape[1:]), self.obs_dtype, *self.observation_entries(worlds))

    def observation_entries(self, worlds: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray | int]]:
        """The non-zero entries of :meth:`observations` as flat indices into a (W, K, C, size, size) array and
        their values (broadcastable); every other entry is 0.

        Args:
            worlds: the W world indices.
        """
        world_size = self.obs[0].size
        shift = (np.arange(len(worlds)) * world_size)[:, None, None] - self._world_offset[worlds][..., None]
        indices, values = self._all_obs_entries(worlds)
        return [index + shift for index in indices], values

    def positions(self) -> np.ndarray:
        """Return the (B, K, 2) int64 (row, col) of every agent."""
        return np.stack(np.divmod(self.pos, self.size), axis=-1)

    def goals(self) -> np.ndarray:
        """Return the (B, K, 2) int64 (row, col) of every agent's goal."""
        return np.stack(np.divmod(self.goal, self.size), axis=-1)


def filled_zeros(
    shape: tuple[int, ...], dtype: np.dtype, indices: list[np.ndarray], values: list[np.ndarray | int] | None = None
) -> np.ndarray:
    """A new array of zeros with ``values`` (ones when None) at the flat ``indices``, one value array per index array.

    Example:
        >>> filled_zeros((2, 3), np.float32, [np.array([1, 5])]).tolist()
        [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    out = np.zeros(shape, dtype=dtype)
    put_entries(out.reshape(-1), indices, values)
    return out


def put_entries(flat: np.ndarray, indices: list[np.ndarray], values: list[np.ndarray | int] | None = None) -> None:
    """Write ``values`` (ones when None) at the ``indices`` of ``flat``, one value array per index array."""
    for index, value in zip(indices, values or [1] * len(indices)):
        flat[index] = value


def distinct_cells(rng: np.random.Generator, num_worlds: int, cells: int, count: int) -> np.ndarray:
    """Draw ``count`` distinct cells of ``cells`` for each of ``num_worlds`` worlds, uniform over ordered tuples.

    Rows with a repeated cell are redrawn (rejection sampling is exact: an accepted row is uniform over the tuples
    of distinct cells), which costs O(count) per world while repeats are rare; on crowded grids, where most rows
    would repeat a cell, the cells come from a random order of all cells instead.

    Args:
        rng: the generator.
        num_worlds: W.
        cells: the number of cells to draw from.
        count: cells per world (at most ``cells``).

    Returns:
        (W, count) int64.

    Example:
        >>> cells = distinct_cells(np.random.default_rng(0), 1000, 100, 4)
        >>> cells.shape, bool((np.sort(cells, axis=1)[:, 1:] != np.sort(cells, axis=1)[:, :-1]).all())
        ((1000, 4), True)
    """
    if count * (count - 1) > cells:  # P(no repeat) ~ exp(-count²/2cells) would drop below ~0.6
        return rng.random((num_worlds, cells)).argsort(axis=1)[:, :count]
    draws = rng.integers(0, cells, (num_worlds, count))
    if num_worlds == 1:  # a single world's reset: the same draws, each row checked as a Python set
        while len(set(draws[0].tolist())) < count:
            draws = rng.integers(0, cells, (1, count))
        return draws
    redraw = np.arange(num_worlds)
    while redraw.size:
        ordered = np.sort(draws[redraw], axis=1)
        redraw = redraw[(ordered[:, 1:] == ordered[:, :-1]).any(axis=1)]
        if redraw.size:
            draws[redraw] = rng.integers(0, cells, (redraw.size, count))
    return draws


def draw_layouts(
    rng: np.random.Generator, num_worlds: int, size: int, num_agents: int, num_obstacles: int
) -> np.ndarray:
    """Draw every world's layout as the tasks' resets do: K starts, K goals and the obstacles, all distinct cells;
    with obstacles, layouts that are not :func:`well_formed` are redrawn.

    Returns:
        (W, 2K + num_obstacles) int64: the starts, then the goals, then the obstacle cells.

    Raises:
        RuntimeError: if no connected layout turned up in 1000 draws (a density far above the allowed range).

    Example:
        >>> draw_layouts(np.random.default_rng(0), 3, 5, 2, 4).shape
        (3, 8)
    """
    count = 2 * num_agents + num_obstacles
    cells = distinct_cells(rng, num_worlds, size * size, count)
    if num_obstacles:
        for _ in range(1000):
            goals, obstacles = cells[:, num_agents : 2 * num_agents], cells[:, 2 * num_agents :]
            redraw = np.flatnonzero(~well_formed(size, obstacles, goals))
            if not redraw.size:
                break
            cells[redraw] = distinct_cells(rng, redraw.size, size * size, count)
        else:
            raise RuntimeError(f"no connected layout of {num_obstacles} obstacles found in 1000 draws")
    return cells


def well_formed(size: int, obstacles: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Whether every agent can reach its goal even with every other agent parked on its own, per world ((W,) bool).

    The free cells that are no goal form one 4-connected region, and every goal borders it: then each start (never a
    goal) reaches each goal without crossing an obstacle or another goal, and no parked agent walls anyone off (the
    "well-formed" instances of multi-agent path finding).

    Args:
        size: the side of the grid.
        obstacles: (W, M) obstacle cells.
        goals: (W, K) goal cells.

    Example:
        >>> well_formed(3, np.array([[1, 4], [2, 6]]), np.array([[3, 8], [0, 8]])).tolist()  # goal 3 cuts off cell 0
        [False, True]
    """
    blocked = np.concatenate([obstacles, goals], axis=1)
    connected = free_cells_connected(size, blocked)
    open_cells = ~obstacle_map(size, blocked)
    rows, cols = np.divmod(goals, size)
    borders = np.zeros(goals.shape, dtype=bool)
    world = np.arange(len(goals))[:, None]
    for d_row, d_col in MOVES[1:]:
        r, c = rows + d_row, cols + d_col
        inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
        borders |= inside & open_cells[world, np.where(inside, r * size + c, 0)]
    return connected & borders.all(axis=1)


def obstacle_map(size: int, cells: np.ndarray) -> np.ndarray:
    """The (W, size²) bool maps of obstacle ``cells`` (W, M).

    Example:
        >>> obstacle_map(2, np.array([[3]])).tolist()
        [[False, False, False, True]]
    """
    maps = np.zeros((len(cells), size * size), dtype=bool)
    maps[np.arange(len(cells))[:, None], cells] = True
    return maps


def free_cells_connected(size: int, obstacles: np.ndarray) -> np.ndarray:
    """Whether the cells that are not ``obstacles`` (W, M) form one 4-connected region, per world ((W,) bool).

    A flood fill from one free cell, vectorised over worlds (at most size² rounds of four shifts).

    Example:
        >>> free_cells_connected(3, np.array([[1, 4, 7], [0, 1, 2]])).tolist()  # a wall down the middle, the top row
        [False, True]
    """
    w, cells = len(obstacles), size * size
    free = np.ones((w, cells), dtype=bool)
    free[np.arange(w)[:, None], obstacles] = False
    reached = np.zeros_like(free)
    reached[np.arange(w), free.argmax(axis=1)] = True
    free, reached = free.reshape(w, size, size), reached.reshape(w, size, size)
    for _ in range(cells):
        grown = reached.copy()
        grown[:, 1:] |= reached[:, :-1]
        grown[:, :-1] |= reached[:, 1:]
        grown[:, :, 1:] |= reached[:, :, :-1]
        grown[:, :, :-1] |= reached[:, :, 1:]
        grown &= free
        if np.array_equal(grown, reached):
            break
        reached = grown
    return (reached == free).all(axis=(1, 2))


def make_world(world_class: type[GridWorld], num_worlds: int, **kwargs: Any) -> GridWorld:
    """Build ``world_class`` from the flat keyword arguments the envs take (reward constants by name).

    Args:
        world_class: the task's :class:`GridWorld` subclass.
        num_worlds: B.
        **kwargs: ``size``, ``num_agents``, ``max_cycles``, ``shared_reward``, ``obs_dtype``, the reward constants
            of :class:`RewardConfig` and the task's own arguments.

    Example:
        >>> from commgrid.tasks import HiddenGoalWorld
        >>> make_world(HiddenGoalWorld, 2, size=4, idle_penalty=-1.0).rewards.idle_penalty
        -1.0
    """
    reward_kwargs = {name: kwargs.pop(name) for name in REWARD_FIELDS if name in kwargs}
    return world_class(num_worlds, rewards=RewardConfig(**reward_kwargs), **kwargs)
