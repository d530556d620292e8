"""The centralised shortest-path reference policy: an oracle that sees every position and goal.

It gives the episode length a team reaches with no communication problem, so learning curves have a ceiling to
compare against. Cells are flat indices ``row * size + col``; actions are 0 stay, 1 north (row − 1), 2 east
(col + 1), 3 south (row + 1), 4 west (col − 1); moves resolve one agent at a time in agent order, and a move off the
grid or into an occupied cell is blocked (:func:`resolve_moves`).

The policy decides agent by agent in agent order, simulating the moves of the agents before it (agent ``i`` sees
where agents ``< i`` will be and where agents ``> i`` are now):

1. An agent off its goal takes a free first move of a shortest path to its goal around the agents parked on their own
   goals (in an open grid nearly always a Manhattan-improving move), the axis with more distance left first; on a tie
   the parity of ``row + col + agent`` picks the axis, so paths are staircases.
2. If those moves are blocked, it waits when the blocker moves later this step and will leave (it is off its goal
   with a free move, or it yields), or when the two meet head-on and only the other can step aside; otherwise it
   side-steps perpendicular to its preferred direction (parity picks the side, cells that are nobody's goal first),
   else steps back, else stays.
3. If parked agents wall its goal off completely, it asks the adjacent parked agent that can best get out of the way
   to yield, and waits for it (or moves into the cell it frees).
4. A parked agent stays unless asked; asked, it steps to a free neighbour, preferring cells outside the rectangle
   between the asker and its goal, then cells that are nobody's goal, then cells far from the asker's goal (never the
   asker's goal itself), and comes back later by rule 1.

Measured over 100,000 random layouts per setting (:func:`sample_layouts`, ``max_cycles=256``): every episode
terminates with 2 or 3 agents on every grid from 2×2 to 10×10, with 4 agents from 6×6 up, with 6 agents on 8×8 and
with 5, 6 or 8 agents on 10×10. The rules are local, so crowded grids can still cycle: 4.5% of episodes with 4 agents
on 3×3, 0.08% on 4×4, 0.006% on 5×5, 0.001% with 5 agents on 8×8. :func:`run_oracle` reports those episodes as not
terminated.
"""

from __future__ import annotations

import numpy as np

from commgrid.core import (
    MOVES,
    apply_moves,
    check_cells,
    check_obstacle_density,
    distinct_cells,
    draw_layouts,
    move_table,
    obstacle_map,
    read_only,
    validate_layout,
)
from wrappers._checks import check_int

__all__ = [
    "MOVES",
    "OraclePolicy",
    "manhattan_lower_bound",
    "oracle_actions",
    "resolve_moves",
    "run_oracle",
    "sample_layouts",
    "simulate_oracle",
    "validate_layout",
]

_REVERSE = read_only([0, 3, 4, 1, 2])
_PERPENDICULAR = read_only([[0, 0], [2, 4], [1, 3], [2, 4], [1, 3]])


def _check_size(size: int) -> int:
    return check_int("size", size, minimum=1)


def _neighbours(
    size: int, obstacles: np.ndarray | None, cells: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Target cells of ``actions`` taken from ``cells`` (world axis first) and whether they lie on the grid and off
    the ``obstacles`` (B, size²) of their world (same shapes)."""
    rows = cells // size + MOVES[actions, 0]
    cols = cells % size + MOVES[actions, 1]
    on_grid = (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
    targets = rows * size + cols
    if obstacles is not None:
        world = np.arange(len(obstacles)).reshape(-1, *([1] * (targets.ndim - 1)))
        on_grid &= ~obstacles[world, np.where(on_grid, targets, 0)]
    return targets, on_grid


def _distance(size: int, cells: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Manhattan distance between cells (broadcasting)."""
    return np.abs(cells // size - others // size) + np.abs(cells % size - others % size)


def _occupant(occupied: np.ndarray, targets: np.ndarray, on_grid: np.ndarray) -> np.ndarray:
    """Index of the agent standing on each target (``-1`` if none or off the grid); targets ``(B, C)``."""
    hits = occupied[:, None, :] == targets[:, :, None]
    found = hits.any(axis=2) & on_grid
    return np.where(found, hits.argmax(axis=2), -1)


def _preference(size: int, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Every agent's four moves ``(..., K, 4)``, most preferred first.

    The Manhattan-improving moves come first, the axis with more distance left before the other (parity of
    ``row + col + agent`` on a tie); an agent aligned with its goal then lists its two sides (parity picks which
    first), then back; otherwise the reverses of the improving moves follow.
    """
    d_row = goal // size - pos // size
    d_col = goal % size - pos % size
    vertical = np.where(d_row > 0, 3, np.where(d_row < 0, 1, 0))
    horizontal = np.where(d_col > 0, 2, np.where(d_col < 0, 4, 0))
    parity = (pos // size + pos % size + np.arange(pos.shape[-1])) % 2
    vertical_first = (np.abs(d_row) > np.abs(d_col)) | ((np.abs(d_row) == np.abs(d_col)) & (parity == 0))
    first = np.where(vertical_first, vertical, horizontal)
    second = np.where(vertical_first, horizontal, vertical)
    first = np.where(first > 0, first, 1 + 2 * parity)
    sides = _PERPENDICULAR[first]
    sides = np.where((parity == 1)[..., None], sides[..., ::-1], sides)
    aligned = np.concatenate([first[..., None], sides, _REVERSE[first][..., None]], axis=-1)
    diagonal = np.stack([first, second, _REVERSE[second], _REVERSE[first]], axis=-1)
    return np.where((second > 0)[..., None], diagonal, aligned)


def _distance_fields(size: int, goal: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    """Shortest-path distances ``(M, size**2)`` to each of ``goal`` ``(M,)`` avoiding ``blocked`` cells
    ``(M, size**2)``; ``size**2`` where a cell cannot reach its goal."""
    unreachable = size * size
    field = np.full(blocked.shape, unreachable, dtype=np.int64)
    field[np.arange(len(goal)), goal] = 0
    grid = field.reshape(-1, size, size)
    walls = blocked.reshape(-1, size, size)
    for _ in range(size * size):
        neighbours = np.full_like(grid, unreachable)
        np.minimum(neighbours[:, 1:], grid[:, :-1] + 1, out=neighbours[:, 1:])
        np.minimum(neighbours[:, :-1], grid[:, 1:] + 1, out=neighbours[:, :-1])
        np.minimum(neighbours[:, :, 1:], grid[:, :, :-1] + 1, out=neighbours[:, :, 1:])
        np.minimum(neighbours[:, :, :-1], grid[:, :, 1:] + 1, out=neighbours[:, :, :-1])
        relaxed = np.where(walls, unreachable, np.minimum(grid, neighbours))
        if np.array_equal(relaxed, grid):
            break
        grid = relaxed
    return grid.reshape(blocked.shape)


def _improving_moves(
    size: int, obstacles: np.ndarray | None, pos: np.ndarray, goal: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every agent's moves toward its goal, each ``(B, K, 2)``, preferred first and 0-padded, and where it is walled in.

    Returns ``(shortest, manhattan, walled)``. ``manhattan`` holds the moves that shorten the Manhattan distance (with
    ``obstacles``, the shortest-path distance around them). ``shortest`` holds the first moves of shortest paths
    around the agents standing on their own goals (and the obstacles); where those leave the rectangle between the
    agent and its goal clear (nearly always, without obstacles) they are the Manhattan moves. Where they wall the goal
    off completely (``walled``, ``(B, K)`` bool) ``shortest`` falls back to the Manhattan moves and the walls are
    asked to yield.
    """
    num_agents = pos.shape[1]
    preference = _preference(size, pos, goal)
    targets, on_grid = _neighbours(size, obstacles, pos[..., None], preference)
    manhattan = on_grid & (_distance(size, targets, goal[..., None]) < _distance(size, pos, goal)[..., None])

    rows, cols = pos // size, pos % size
    row_low = np.minimum(rows, goal // size)[:, :, None]
    row_high = np.maximum(rows, goal // size)[:, :, None]
    col_low = np.minimum(cols, goal % size)[:, :, None]
    col_high = np.maximum(cols, goal % size)[:, :, None]
    parked = (pos == goal)[:, None, :] & ~np.eye(num_agents, dtype=bool)
    inside = (rows[:, None, :] >= row_low) & (rows[:, None, :] <= row_high)
    inside &= (cols[:, None, :] >= col_low) & (cols[:, None, :] <= col_high)
    if obstacles is None:
        world, agent = np.nonzero((parked & inside).any(axis=2) & (pos != goal))
    else:
        world, agent = np.nonzero(pos != goal)
    shortest = manhattan.copy()
    walled = np.zeros(pos.shape, dtype=bool)
    if world.size:
        blocked = np.zeros((world.size, size * size), dtype=bool) if obstacles is None else obstacles[world]
        safe_targets = np.where(on_grid[world, agent], targets[world, agent], 0)

        def first_steps(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            own = field[np.arange(world.size), pos[world, agent]]
            ahead = np.take_along_axis(field, safe_targets, axis=1)
            return own < size * size, on_grid[world, agent] & (ahead == own[:, None] - 1)

        if obstacles is not None:  # shortest paths around the obstacles take the place of the Manhattan moves
            manhattan[world, agent] = first_steps(_distance_fields(size, goal[world, agent], blocked))[1]
            blocked = blocked.copy()
        walls = np.nonzero(parked[world, agent])
        blocked[walls[0], pos[world[walls[0]], walls[1]]] = True
        reachable, along = first_steps(_distance_fields(size, goal[world, agent], blocked))
        shortest[world, agent] = np.where(reachable[:, None], along, manhattan[world, agent])
        walled[world, agent] = ~reachable

    def first_two(allowed: np.ndarray) -> np.ndarray:
        rank = np.where(allowed, np.arange(4), 4)
        order = np.argsort(rank, axis=-1, kind="stable")[..., :2]
        return np.where(np.take_along_axis(rank, order, axis=-1) < 4, np.take_along_axis(preference, order, -1), 0)

    return first_two(shortest), first_two(manhattan), walled


def _first_free(
    size: int, obstacles: np.ndarray | None, occupied: np.ndarray, cell: np.ndarray, options: np.ndarray
) -> np.ndarray:
    """The first action of ``options`` ``(B, C)`` whose target from ``cell`` ``(B,)`` is free; 0 if none is."""
    targets, on_grid = _neighbours(size, obstacles, cell[:, None], options)
    free = on_grid & (options > 0) & (_occupant(occupied, targets, on_grid) < 0)
    return np.where(free.any(axis=1), options[np.arange(len(cell)), free.argmax(axis=1)], 0)


def _side_steps(preferred: np.ndarray, parity: np.ndarray) -> np.ndarray:
    """Fallback moves ``(B, 3)`` off a blocked ``preferred`` direction: its two sides (parity picks which first),
    then back."""
    sides = _PERPENDICULAR[preferred]
    sides = np.where(parity[:, None] == 1, sides[:, ::-1], sides)
    return np.concatenate([sides, _REVERSE[preferred][:, None]], axis=1)


def _fallback_move(
    size: int,
    obstacles: np.ndarray | None, occupied: np.ndarray, goal: np.ndarray, cell: np.ndarray, options: np.ndarray
) -> np.ndarray:
    """The first free move of ``options`` ``(B, C)`` from ``cell`` ``(B,)`` whose target is nobody's goal, else the
    first free one; 0 if none is free."""
    targets, on_grid = _neighbours(size, obstacles, cell[:, None], options)
    free = on_grid & (options > 0) & (_occupant(occupied, targets, on_grid) < 0)
    off_goals = (targets[:, :, None] != goal[:, None, :]).all(axis=2)
    score = np.where(free, 2 * options.shape[1] * off_goals - np.arange(options.shape[1]), -options.shape[1])
    return np.where(free.any(axis=1), options[np.arange(len(cell)), score.argmax(axis=1)], 0)


def _yield_scores(
    size: int,
    obstacles: np.ndarray | None,
    occupied: np.ndarray,
    goal: np.ndarray,
    cells: np.ndarray,
    parity: np.ndarray,
    requester_cell: np.ndarray,
    requester_goal: np.ndarray,
) -> np.ndarray:
    """How good each move ``1..4`` is for an agent at each of ``cells`` ``(B, C)`` getting out of a requester's way;
    ``(B, C, 4)``, -1 where the target is taken, off the grid or the requester's goal.

    Better first: a target outside the rectangle between the requester and its goal, then one on nobody's goal, then
    one farther from the requester's goal, then parity order. ``score // (8 * size)`` is the level of the first two.
    """
    options = np.arange(1, 5)
    targets, on_grid = _neighbours(size, obstacles, cells[:, :, None], options)
    flat_targets = targets.reshape(len(cells), -1)
    taken = _occupant(occupied, flat_targets, on_grid.reshape(len(cells), -1)).reshape(targets.shape) >= 0
    start, end = requester_cell[:, None, None], requester_goal[:, None, None]
    outside = (targets // size < np.minimum(start // size, end // size)) | (
        targets // size > np.maximum(start // size, end // size)
    )
    outside |= (targets % size < np.minimum(start % size, end % size)) | (
        targets % size > np.maximum(start % size, end % size)
    )
    off_goals = (targets[:, :, :, None] != goal[:, None, None, :]).all(axis=3)
    order = np.where(parity[:, :, None] == 1, 4 - options, options - 1)
    level = 2 * outside + off_goals
    score = (level * 2 * size + _distance(size, targets, end)) * 4 + order
    return np.where(on_grid & ~taken & (targets != end), score, -1)


def _wall_levels(
    size: int,
    obstacles: np.ndarray | None,
    occupied: np.ndarray,
    goal: np.ndarray,
    parity: np.ndarray,
    walls: np.ndarray,
    requester_cell: np.ndarray,
    requester_goal: np.ndarray,
) -> np.ndarray:
    """For each of ``walls`` ``(B, C)`` (agent indices, -1 for none) standing on its goal, how well it can get out of
    the requester's way (the best level of :func:`_yield_scores`); -1 where it is absent, off its goal or stuck."""
    rows = np.arange(len(walls))[:, None]
    cells = occupied[rows, walls]
    scores = _yield_scores(size, obstacles, occupied, goal, cells, parity[rows, walls], requester_cell, requester_goal)
    parked = (walls >= 0) & (cells == goal[rows, walls])
    return np.where(parked, scores.max(axis=2) // (8 * size), -1)


def _best_wall(levels: np.ndarray) -> np.ndarray:
    """Row-wise slot of the highest level, the first slot on a tie."""
    return np.argmax(levels * levels.shape[1] - np.arange(levels.shape[1]), axis=1)


def _blockers(
    size: int, obstacles: np.ndarray | None, occupied: np.ndarray, cell: np.ndarray, moves: np.ndarray
) -> np.ndarray:
    """Who stands on each target ``(B, C)`` of ``moves`` from ``cell``; -1 for a free target or an absent move.

    Callers index agent arrays with the result directly (-1 picks the last agent) and mask with ``>= 0``."""
    targets, on_grid = _neighbours(size, obstacles, cell[:, None], moves)
    return np.where(moves > 0, _occupant(occupied, targets, on_grid), -1)


def oracle_actions(size: int, pos: np.ndarray, goal: np.ndarray, obstacles: np.ndarray | None = None) -> np.ndarray:
    """The oracle's joint action in every world (see the module docstring for the rules).

    Args:
        size: side of the square grid.
        pos: integer cells ``(B, K)`` (or ``(K,)`` for one world), distinct within a world.
        goal: integer cells of the same shape, distinct within a world.
        obstacles: optional bool obstacle maps ``(B, size²)`` (``(size²,)`` for one world): the oracle plans its
            paths around them (shortest paths on the free cells take the place of the Manhattan moves).

    Returns:
        int64 actions of the same shape as ``pos``, in ``0..4``.

    Raises:
        TypeError, ValueError: as :func:`validate_layout`.

    Example:
        >>> oracle_actions(3, np.array([[0, 8]]), np.array([[2, 6]]))
        array([[2, 4]])
    """
    pos, goal = validate_layout(size, pos, goal)
    if pos.ndim > 2:
        raise ValueError(f"pos must have shape (B, K) or (K,), got {pos.shape}")
    if pos.ndim == 1:
        maps = None if obstacles is None else np.asarray(obstacles)[None]
        return oracle_actions(size, pos[None], goal[None], maps)[0]
    obstacles = _check_obstacles(size, obstacles, pos)
    num_worlds, num_agents = pos.shape
    world = np.arange(num_worlds)
    rows = world[:, None]
    shortest, manhattan, walled = _improving_moves(size, obstacles, pos, goal)
    parity = (pos // size + pos % size + np.arange(num_agents)) % 2
    on_goal = pos == goal

    free_ahead = np.zeros_like(on_goal)
    free_side = np.zeros_like(on_goal)
    for agent in range(num_agents):
        free_ahead[:, agent] = _first_free(size, obstacles, pos, pos[:, agent], shortest[:, agent]) > 0
        sides = _side_steps(shortest[:, agent, 0], parity[:, agent])[:, :2]
        free_side[:, agent] = _first_free(size, obstacles, pos, pos[:, agent], sides) > 0

    requests = np.full_like(pos, -1)
    for agent in range(num_agents):
        walls = _blockers(size, obstacles, pos, pos[:, agent], manhattan[:, agent])
        levels = _wall_levels(size, obstacles, pos, goal, parity, walls, pos[:, agent], goal[:, agent])
        best = walls[world, _best_wall(levels)]
        asks = walled[:, agent] & (levels >= 0).any(axis=1) & (best < agent)
        requests[world[asks], best[asks]] = agent

    occupied = pos.copy()
    actions = np.zeros_like(pos)
    for agent in range(num_agents):
        cell = occupied[:, agent]
        before = _blockers(size, obstacles, pos, cell, manhattan[:, agent])
        invited = np.where((before >= 0) & (requests[rows, before] == agent), manhattan[:, agent], 0)
        ahead = _first_free(size, obstacles, occupied, cell, np.concatenate([shortest[:, agent], invited], axis=1))
        fallback = _side_steps(shortest[:, agent, 0], parity[:, agent])

        blockers = _blockers(size, obstacles, occupied, cell, shortest[:, agent])
        blocker_cells = occupied[rows, blockers]
        blocker_parked = (blockers >= 0) & (blocker_cells == goal[rows, blockers])
        later = blockers > agent
        leaving = later & ((requests[rows, blockers] >= 0) | (~blocker_parked & free_ahead[rows, blockers]))
        blocker_targets = _neighbours(size, obstacles, blocker_cells[:, :, None], shortest[rows, blockers])[0]
        head_on = later & ~blocker_parked & (blocker_targets == cell[:, None, None]).any(axis=2)
        cornered = _first_free(size, obstacles, occupied, cell, fallback[:, :2]) == 0
        gives_way = head_on & free_side[rows, blockers] & cornered[:, None]

        walls = _blockers(size, obstacles, occupied, cell, manhattan[:, agent])
        levels = _wall_levels(size, obstacles, occupied, goal, parity, walls, cell, goal[:, agent])
        asks = walled[:, agent, None] & (levels >= 0)
        waits = (leaving | gives_way | asks).any(axis=1)
        fallback_move = _fallback_move(size, obstacles, occupied, goal, cell, fallback)
        step = np.where(ahead > 0, ahead, np.where(waits, 0, fallback_move))
        invited_move = _first_free(size, obstacles, occupied, cell, invited)
        step = np.where(walled[:, agent] & asks.any(axis=1), invited_move, step)

        requester = requests[:, agent]
        asker_cell, asker_goal = occupied[world, requester], goal[world, requester]
        scores = _yield_scores(
            size, obstacles, occupied, goal, cell[:, None], parity[:, agent, None], asker_cell, asker_goal
        )
        scores = scores[:, 0]
        yielding = np.where((requester >= 0) & (scores.max(axis=1) >= 0), scores.argmax(axis=1) + 1, 0)
        actions[:, agent] = np.where(on_goal[:, agent], yielding, step)

        best = walls[world, _best_wall(levels)]
        registers = ~on_goal[:, agent] & (step == 0) & asks.any(axis=1) & (best > agent)
        requests[world[registers], best[registers]] = agent
        occupied[:, agent] = _neighbours(size, obstacles, cell, actions[:, agent])[0]
    return actions


def _check_obstacles(size: int, obstacles: np.ndarray | None, pos: np.ndarray) -> np.ndarray | None:
    if obstacles is None:
        return None
    maps = np.asarray(obstacles)
    if maps.dtype != bool or maps.shape != (pos.shape[0], size * size):
        expected = (pos.shape[0], size * size)
        raise ValueError(f"obstacles must be bool maps shaped {expected}, got {maps.dtype} {maps.shape}")
    return maps


def resolve_moves(size: int, pos: np.ndarray, actions: np.ndarray, obstacles: np.ndarray | None = None) -> np.ndarray:
    """Apply one joint action with the sequential move rules (agent order; off-grid or occupied targets block).

    Args:
        size: side of the square grid.
        pos: integer cells ``(B, K)``, distinct within a world.
        actions: integer actions ``(B, K)`` in ``0..4``.

    Returns:
        The new int64 positions ``(B, K)``.

    Raises:
        TypeError, ValueError: as :func:`validate_layout`, or if an action is outside ``0..4`` or the shapes differ.

    Example:
        >>> resolve_moves(3, np.array([[0, 1]]), np.array([[2, 2]]))
        array([[0, 2]])
    """
    pos = check_cells("pos", pos, _check_size(size))
    actions = np.asarray(actions)
    if actions.dtype == bool or not np.issubdtype(actions.dtype, np.integer):
        raise TypeError(f"actions must be integers, got dtype {actions.dtype}")
    if actions.shape != pos.shape or pos.ndim != 2:
        raise ValueError(f"pos and actions must both have shape (B, K), got {pos.shape} and {actions.shape}")
    if ((actions < 0) | (actions > 4)).any():
        raise ValueError(f"actions must be in 0..4, got {actions[(actions < 0) | (actions > 4)][0]}")
    return apply_moves(move_table(size), pos.astype(np.int64), actions, _check_obstacles(size, obstacles, pos))


def run_oracle(
    size: int, pos: np.ndarray, goal: np.ndarray, max_cycles: int = 256, obstacles: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Play the oracle from given starts until every world terminates or ``max_cycles`` steps have passed.

    Args:
        size: side of the square grid.
        pos: start cells ``(B, K)``, distinct within a world.
        goal: goal cells ``(B, K)``, distinct within a world.
        max_cycles: step limit (at least 1).

    Returns:
        ``(lengths, terminated)``: int64 ``(B,)`` steps until every agent stood on its goal (``max_cycles`` for a
        world that did not terminate; 0 for one that starts solved), and bool ``(B,)`` whether it terminated.

    Raises:
        TypeError, ValueError: as :func:`validate_layout`, or if ``max_cycles`` is not a positive int.

    Example:
        >>> run_oracle(3, np.array([[0, 8]]), np.array([[2, 6]]))
        (array([2]), array([ True]))
    """
    pos, goal = validate_layout(size, pos, goal)
    if pos.ndim != 2:
        raise ValueError(f"pos must have shape (B, K), got {pos.shape}")
    max_cycles = check_int("max_cycles", max_cycles, minimum=1)
    obstacles = _check_obstacles(size, obstacles, pos)
    done = (pos == goal).all(axis=1)
    lengths = np.where(done, 0, max_cycles).astype(np.int64)
    for step in range(1, max_cycles + 1):
        active = np.flatnonzero(~done)
        if active.size == 0:
            break
        maps = None if obstacles is None else obstacles[active]
        pos[active] = resolve_moves(size, pos[active], oracle_actions(size, pos[active], goal[active], maps), maps)
        finished = active[(pos[active] == goal[active]).all(axis=1)]
        lengths[finished] = step
        done[finished] = True
    return lengths, done


def sample_layouts(
    size: int, num_agents: int, num_worlds: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Draw start and goal cells as the tasks do: distinct starts, distinct goals, no goal on any start cell.

    Args:
        size: side of the square grid.
        num_agents: agents per world ``K`` (``2K <= size**2``).
        num_worlds: number of worlds ``B`` (at least 0).
        rng: the generator to draw from.

    Returns:
        ``(pos, goal)``, int64 arrays ``(B, K)``: ``2K`` distinct cells per world, uniform over
        such tuples (:func:`commgrid.core.distinct_cells`, as the tasks' resets draw them).

    Raises:
        TypeError: if ``rng`` is not a ``np.random.Generator`` or a count is not an int.
        ValueError: if a count is negative or ``2K`` exceeds the number of cells.

    Example:
        >>> pos, goal = sample_layouts(5, 2, 3, np.random.default_rng(0))
        >>> pos.shape, bool(np.isin(goal[0], pos[0]).any())
        ((3, 2), False)
    """
    size = _check_size(size)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    num_worlds = check_int("num_worlds", num_worlds, minimum=0)
    num_agents = check_int("num_agents", num_agents, minimum=1, maximum=size * size // 2)
    cells = distinct_cells(rng, num_worlds, size * size, 2 * num_agents)
    return cells[:, :num_agents].astype(np.int64), cells[:, num_agents:].astype(np.int64)


def manhattan_lower_bound(size: int, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The fewest steps any policy needs: the largest Manhattan distance from an agent to its goal.

    Args:
        size: side of the square grid.
        pos: start cells ``(..., K)``.
        goal: goal cells of the same shape.

    Returns:
        int64 array ``pos.shape[:-1]``.

    Raises:
        TypeError, ValueError: as :func:`validate_layout`.

    Example:
        >>> manhattan_lower_bound(3, np.array([[0, 8]]), np.array([[2, 7]]))
        array([2])
    """
    pos, goal = validate_layout(size, pos, goal)
    distance = np.abs(pos // size - goal // size) + np.abs(pos % size - goal % size)
    return distance.max(axis=-1)


def simulate_oracle(
    size: int, num_agents: int, episodes: int, seed: int, max_cycles: int = 256, obstacle_density: float = 0.0
) -> np.ndarray:
    """Episode lengths of the oracle on random layouts, simulated here without the environment.

    Layouts come from :func:`sample_layouts` with ``np.random.default_rng(seed)``; with an ``obstacle_density`` from
    :func:`commgrid.core.draw_layouts`, as the tasks draw them, and the oracle plans around the obstacles.

    Args:
        size: side of the square grid.
        num_agents: agents per world.
        episodes: number of episodes (each its own world, all run together).
        seed: seed of the layout generator.
        max_cycles: step limit per episode.

    Returns:
        int64 ``(episodes,)``: steps until termination, ``max_cycles`` for an episode that did not terminate (use
        :func:`run_oracle` to tell those apart).

    Raises:
        TypeError, ValueError: as :func:`sample_layouts` and :func:`run_oracle`.

    Example:
        >>> lengths = simulate_oracle(5, 2, 100, seed=0)
        >>> bool((lengths > 0).all() and (lengths < 256).all())
        True
    """
    density = check_obstacle_density(obstacle_density)
    if not density:
        pos, goal = sample_layouts(size, num_agents, episodes, np.random.default_rng(seed))
        return run_oracle(size, pos, goal, max_cycles)[0]
    size = _check_size(size)
    num_obstacles = round(density * size * size)
    cells = draw_layouts(np.random.default_rng(seed), check_int("episodes", episodes, minimum=0), size,
                         check_int("num_agents", num_agents, minimum=1), num_obstacles)
    k = num_agents
    return run_oracle(size, cells[:, :k], cells[:, k : 2 * k], max_cycles, obstacle_map(size, cells[:, 2 * k :]))[0]


class OraclePolicy:
    """The oracle as a callable policy over a batch of worlds of one grid size.

    Args:
        size: side of the square grid.

    Example:
        >>> policy = OraclePolicy(3)
        >>> policy(np.array([[0, 8]]), np.array([[2, 6]]))
        array([[2, 4]])
    """

    def __init__(self, size: int) -> None:
        self.size = _check_size(size)

    def __call__(self, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The joint action for positions and goals ``(B, K)`` or ``(K,)``; see :func:`oracle_actions`.

        Args:
            pos: integer cells, distinct within a world.
            goal: integer cells of the same shape, distinct within a world.

        Returns:
            int64 actions of the same shape.

        Example:
            >>> OraclePolicy(3)(np.array([0, 8]), np.array([2, 6]))
            array([2, 4])
        """
        return oracle_actions(self.size, pos, goal)

    def __repr__(self) -> str:
        return f"OraclePolicy(size={self.size})"
