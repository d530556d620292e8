"""Pictures of one grid world drawn with numpy: RGB frames, text grids and GIF files.

Cells are flat indices ``row * size + col``. Agent ``k`` and its goal share the colour ``agent_colors(K)[k]``.

Frame geometry (``render_rgb``), with ``c = cell_px``: the grid is a ``(size * c + 1)``-pixel square whose grid lines
are the pixel rows and columns at multiples of ``c``; cell ``(row, col)`` spans pixels ``row * c .. (row + 1) * c``
and its centre pixel is ``(row * c + c // 2, col * c + c // 2)``. A goal is a hollow square ``max(1, c // 8)`` pixels
thick just inside its cell's grid lines; an agent is a disc of radius ``0.3 * c`` about the cell centre, so a goal
and an agent on the same cell both show. With messages, a strip follows below the grid (see :func:`render_rgb`).
"""

from __future__ import annotations

import functools
import os
import pathlib
from collections.abc import Sequence

import numpy as np

from commgrid.core import check_cells, read_only, validate_layout
from wrappers._checks import check_int

BASE_PALETTE = read_only(
    [
        [31, 119, 180],
        [214, 39, 40],
        [44, 160, 44],
        [255, 127, 14],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [23, 190, 207],
        [188, 189, 34],
        [0, 0, 128],
    ], np.uint8)
"""The colours of agents 0..9."""

BACKGROUND = read_only([255, 255, 255], np.uint8)
GRID_LINE = read_only([170, 170, 170], np.uint8)
STRIP_BACKGROUND = read_only([225, 225, 225], np.uint8)
BIT_ON = read_only([0, 0, 0], np.uint8)
BIT_OFF = read_only([255, 255, 255], np.uint8)
OBSTACLE = read_only([64, 64, 64], np.uint8)
"""The colour of an obstacle cell."""
SENSOR_ALPHA = 0.25
"""Opacity of the sensor-range tint over the white background."""

_GOLDEN_RATIO_CONJUGATE = 0.6180339887498949
MIN_CELL_PX = 8


def _hsv_to_rgb(hue: np.ndarray, saturation: np.ndarray, value: np.ndarray) -> np.ndarray:
    sector = np.floor(hue * 6.0).astype(np.int64) % 6
    fraction = hue * 6.0 - np.floor(hue * 6.0)
    low = value * (1.0 - saturation)
    falling = value * (1.0 - fraction * saturation)
    rising = value * (1.0 - (1.0 - fraction) * saturation)
    channels = np.stack(
        [
            np.choose(sector, [value, falling, low, low, rising, value]),
            np.choose(sector, [rising, value, value, falling, low, low]),
            np.choose(sector, [low, low, rising, value, value, falling]),
        ],
        axis=-1,
    )
    return np.round(channels * 255.0).astype(np.uint8)


def agent_colors(num_agents: int) -> np.ndarray:
    """Distinct colours for ``num_agents`` agents: a fixed palette, then golden-ratio hues.

    Agents 0..9 get :data:`BASE_PALETTE`; agent ``k >= 10`` gets the hue ``frac(0.05 + (k - 10) * 0.618…)`` with
    saturation and value cycling through a few high levels, so no colour is near white, black or grey. The colours
    are pairwise distinct for at least the first 1000 agents.

    Args:
        num_agents: number of agents (at least 0).

    Returns:
        A new uint8 array ``(num_agents, 3)`` of RGB colours; agent ``k`` always gets the same colour.

    Raises:
        TypeError: if ``num_agents`` is not an int.
        ValueError: if ``num_agents`` is negative.

    Example:
        >>> agent_colors(2)
        array([[ 31, 119, 180],
               [214,  39,  40]], dtype=uint8)
    """
    num_agents = check_int("num_agents", num_agents, minimum=0)
    extra = np.arange(max(num_agents - len(BASE_PALETTE), 0))
    hue = (0.05 + extra * _GOLDEN_RATIO_CONJUGATE) % 1.0
    saturation = np.array([0.9, 0.6])[extra % 2]
    value = np.array([0.85, 0.65, 0.95])[(extra // 2) % 3]
    extended = _hsv_to_rgb(hue, saturation, value)
    return np.concatenate([BASE_PALETTE, extended])[:num_agents].copy()


def _one_world(size: int, pos: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos, goal = validate_layout(size, pos, goal)
    if pos.ndim != 1:
        raise ValueError(f"pos and goal must have shape (K,) for one world, got {pos.shape}")
    return pos, goal


def _check_messages(messages: np.ndarray, num_agents: int) -> np.ndarray:
    bits = np.asarray(messages)
    if bits.ndim != 2 or bits.shape[0] != num_agents or bits.shape[1] < 1:
        raise ValueError(f"messages must have shape (K, bits) = ({num_agents}, bits >= 1), got {bits.shape}")
    if bits.dtype != bool:
        if not np.issubdtype(bits.dtype, np.number) or not np.isin(bits, (0, 1)).all():
            raise ValueError(f"messages must be bool or 0/1 values, got dtype {bits.dtype}")
        bits = bits.astype(bool)
    return bits


@functools.lru_cache(maxsize=32)
def _grid_geometry(size: int, cell_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel of a grid frame: its flat cell, whether it is on a grid line, and the goal-ring and agent-disc
    masks (both already restricted to the pixel's own cell). Read-only arrays ``(side, side)``."""
    side = size * cell_px + 1
    cell_of = np.minimum(np.arange(side) // cell_px, size - 1)
    local = np.arange(side) - cell_of * cell_px
    on_line = (local == 0) | (local == cell_px)
    cells = cell_of[:, None] * size + cell_of[None, :]
    line = on_line[:, None] | on_line[None, :]

    band = ~on_line & (np.minimum(local - 1, cell_px - 1 - local) < max(1, cell_px // 8))
    ring = ~line & (band[:, None] | band[None, :])
    offset = local - cell_px / 2.0
    disc = offset[:, None] ** 2 + offset[None, :] ** 2 <= (0.3 * cell_px) ** 2
    for array in (cells, line, ring, disc):
        array.setflags(write=False)
    return cells, line, ring, disc


def _obstacle_cells(size: int, obstacles: np.ndarray | None) -> np.ndarray:
    if obstacles is None:
        return np.zeros(0, dtype=np.int64)
    array = np.asarray(obstacles)
    if array.dtype == bool:  # a (size²,) or (size, size) map
        if array.size != size * size:
            raise ValueError(f"an obstacle map must have {size * size} cells, got shape {array.shape}")
        return np.flatnonzero(array)
    return check_cells("obstacles", array.reshape(-1), size)


def _draw_grid(
    size: int, pos: np.ndarray, goal: np.ndarray, sensor_range: int | None, cell_px: int, obstacles: np.ndarray
) -> np.ndarray:
    num_agents = len(pos)
    colors = agent_colors(num_agents)
    cells, line, ring, disc = _grid_geometry(size, cell_px)

    cell_colors = np.broadcast_to(BACKGROUND.astype(np.float64), (size * size, 3))
    if sensor_range is not None:
        grid_rows, grid_cols = np.divmod(np.arange(size * size), size)
        covered = (np.abs(grid_rows[None, :] - (pos // size)[:, None]) <= sensor_range) & (
            np.abs(grid_cols[None, :] - (pos % size)[:, None]) <= sensor_range
        )
        count = covered.sum(axis=0)[:, None]
        mixed = covered.T.astype(np.float64) @ colors.astype(np.float64) / np.maximum(count, 1)
        tinted = (1.0 - SENSOR_ALPHA) * cell_colors + SENSOR_ALPHA * mixed
        cell_colors = np.where(count > 0, tinted, cell_colors)
    cell_colors = np.array(cell_colors)
    cell_colors[obstacles] = OBSTACLE
    image = np.round(cell_colors).astype(np.uint8)[cells]
    image[line] = GRID_LINE

    for shape, cells_of_agents in ((ring, goal), (disc, pos)):
        owner = np.full(size * size, -1)
        owner[cells_of_agents] = np.arange(num_agents)
        pixel_owner = owner[cells]
        drawn = shape & (pixel_owner >= 0)
        image[drawn] = colors[pixel_owner[drawn]]
    return image


def _message_strip(messages: np.ndarray, width: int, cell_px: int) -> np.ndarray:
    num_agents, num_bits = messages.shape
    pitch = max(4, cell_px // 3)
    pad = pitch // 2
    strip = np.empty((num_agents * pitch + 2 * pad, width, 3), dtype=np.uint8)
    strip[:] = STRIP_BACKGROUND
    row_offset = np.arange(strip.shape[0]) - pad
    col_offset = np.arange(width) - pad
    agent_of_row = row_offset // pitch
    slot_of_col = col_offset // pitch
    in_row = (row_offset >= 0) & (row_offset % pitch < pitch - 1) & (agent_of_row < num_agents)
    in_col = (col_offset >= 0) & (col_offset % pitch < pitch - 1) & (slot_of_col <= num_bits)
    squares = np.empty((num_agents, num_bits + 1, 3), dtype=np.uint8)
    squares[:, 0] = agent_colors(num_agents)
    squares[:, 1:] = np.where(messages[:, :, None], BIT_ON, BIT_OFF)
    pixel_rows, pixel_cols = np.nonzero(in_row[:, None] & in_col[None, :])
    strip[pixel_rows, pixel_cols] = squares[agent_of_row[pixel_rows], slot_of_col[pixel_cols]]
    return strip


def message_strip_width(num_bits: int, cell_px: int = 24) -> int:
    """Pixel width the message strip of :func:`render_rgb` needs for ``num_bits`` bits per agent.

    Args:
        num_bits: bits per agent (at least 1).
        cell_px: the ``cell_px`` given to :func:`render_rgb`.

    Returns:
        ``2 * (p // 2) + (num_bits + 1) * p`` with the square pitch ``p = max(4, cell_px // 3)``.

    Raises:
        TypeError, ValueError: if an argument is not an int or is too small.

    Example:
        >>> message_strip_width(40)
        336
    """
    num_bits = check_int("num_bits", num_bits, minimum=1)
    pitch = max(4, check_int("cell_px", cell_px, minimum=MIN_CELL_PX) // 3)
    return 2 * (pitch // 2) + (num_bits + 1) * pitch


def render_rgb(
    size: int,
    pos: np.ndarray,
    goal: np.ndarray,
    sensor_range: int | None = None,
    messages: np.ndarray | None = None,
    cell_px: int = 24,
    obstacles: np.ndarray | None = None,
) -> np.ndarray:
    """Draw one world as an RGB frame (geometry in the module docstring).

    White background, grey grid lines, obstacle cells filled dark grey (:data:`OBSTACLE`), each goal a hollow square
    and each agent a filled disc in the agent's colour.
    With ``sensor_range`` every cell within that Chebyshev distance of an agent is tinted with the agent's colour at
    opacity :data:`SENSOR_ALPHA` (cells in several agents' ranges get the mean of their colours). With ``messages``
    a grey strip follows below the grid: with pitch ``p = max(4, cell_px // 3)`` and margin ``m = p // 2`` it is
    ``K * p + 2 * m`` pixels high, and agent ``k``'s row holds ``(p - 1)``-pixel squares whose top-left corners are at
    strip row ``m + k * p`` and columns ``m + j * p``: square 0 in the agent's colour, then one per bit, black for 1
    and white for 0. The frame is widened with white (grid at the left) when the strip is wider than the grid.

    Args:
        size: side of the square grid.
        pos: the agents' cells ``(K,)``, distinct.
        goal: the goals' cells ``(K,)``, distinct (an agent may stand on any goal).
        sensor_range: Chebyshev radius to tint around each agent, or None for no tint.
        messages: bits ``(K, bits)`` (bool or 0/1) to show under the grid, or None for no strip.
        cell_px: pixels per cell (at least 8).
        obstacles: the obstacle cells (integer indices) or a bool map of ``size²`` cells, or None.

    Returns:
        A new uint8 array ``(H, W, 3)``: ``H = W = size * cell_px + 1`` without messages.

    Raises:
        TypeError: if ``size``, ``cell_px`` or ``sensor_range`` is not an int or the cells are not integers.
        ValueError: if a cell is outside the grid, cells repeat, ``cell_px < 8``, ``sensor_range < 0`` or
            ``messages`` is not ``(K, bits)`` of 0/1 values.

    Example:
        >>> frame = render_rgb(3, np.array([0, 4]), np.array([8, 2]), cell_px=10)
        >>> frame.shape, frame.dtype
        ((31, 31, 3), dtype('uint8'))
        >>> frame[5, 5].tolist() == agent_colors(2)[0].tolist()
        True
    """
    pos, goal = _one_world(size, pos, goal)
    cell_px = check_int("cell_px", cell_px, minimum=MIN_CELL_PX)
    if sensor_range is not None:
        sensor_range = check_int("sensor_range", sensor_range, minimum=0)
    grid = _draw_grid(int(size), pos, goal, sensor_range, cell_px, _obstacle_cells(int(size), obstacles))
    if messages is None:
        return grid
    bits = _check_messages(messages, len(pos))
    width = max(grid.shape[1], message_strip_width(bits.shape[1], cell_px))
    top = np.empty((grid.shape[0], width, 3), dtype=np.uint8)
    top[:] = BACKGROUND
    top[:, : grid.shape[1]] = grid
    return np.concatenate([top, _message_strip(bits, width, cell_px)], axis=0)


_AGENT_SYMBOLS = "0123456789ABCDEFGHIJKLMNOP"
_GOAL_SYMBOLS = "abcdefghijklmnopqrstuvwxyz"


def render_ansi(size: int, pos: np.ndarray, goal: np.ndarray, obstacles: np.ndarray | None = None) -> str:
    """Draw one world as text, one line per grid row.

    ``.`` an empty cell, ``#`` an obstacle; agent ``k`` is the digit ``k`` for ``k < 10`` and an upper-case letter
    beyond (``A`` is agent 10); the goal of agent ``k`` is the ``k``-th lower-case letter (``a`` for agent 0); an
    agent standing on its own goal is ``*``; an agent standing on another agent's goal hides that goal. At most 26
    agents.

    Args:
        size: side of the square grid.
        pos: the agents' cells ``(K,)``, distinct.
        goal: the goals' cells ``(K,)``, distinct.
        obstacles: as for :func:`render_rgb`.

    Returns:
        ``size`` lines of ``size`` characters, each ending in a newline.

    Raises:
        TypeError, ValueError: as :func:`render_rgb`, or if there are more than 26 agents.

    Example:
        >>> print(render_ansi(3, np.array([0, 4]), np.array([8, 2])), end="")
        0.b
        .1.
        ..a
    """
    pos, goal = _one_world(size, pos, goal)
    if len(pos) > len(_GOAL_SYMBOLS):
        raise ValueError(f"render_ansi draws at most {len(_GOAL_SYMBOLS)} agents, got {len(pos)}")
    cells = np.full(size * size, ".", dtype="<U1")
    cells[_obstacle_cells(int(size), obstacles)] = "#"
    cells[goal] = list(_GOAL_SYMBOLS[: len(goal)])
    cells[pos] = list(_AGENT_SYMBOLS[: len(pos)])
    cells[pos[pos == goal]] = "*"
    return "".join("".join(row) + "\n" for row in cells.reshape(size, size))


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 4) -> pathlib.Path:
    """Write RGB frames to an animated GIF that loops forever (needs Pillow).

    Each frame lasts ``round(1000 / fps)`` ms (GIF stores hundredths of a second). Pillow stores a run of identical
    consecutive frames once, with the run's total duration, so a reader may count fewer frames than were written.

    Args:
        frames: uint8 arrays ``(H, W, 3)``, all of one shape, e.g. from :func:`render_rgb`.
        path: file to write (its folder must exist).
        fps: frames per second (positive).

    Returns:
        ``path`` as a :class:`pathlib.Path`.

    Raises:
        ValueError: if ``frames`` is empty, a frame is not ``(H, W, 3)``, the shapes differ or ``fps`` is not
            positive.
        TypeError: if a frame is not a uint8 array or ``fps`` is not a number.

    Example:
        >>> import tempfile
        >>> frame = render_rgb(3, np.array([0]), np.array([8]), cell_px=8)
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     write_gif([frame, frame[::-1]], pathlib.Path(folder) / "episode.gif").name
        'episode.gif'
    """
    frames = list(frames)
    if not frames:
        raise ValueError("frames must hold at least one frame, got none")
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)):
        raise TypeError(f"fps must be a number, got {fps!r}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    for index, frame in enumerate(frames):
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
            kind = f"dtype {frame.dtype}" if isinstance(frame, np.ndarray) else type(frame).__name__
            raise TypeError(f"frame {index} must be a uint8 numpy array, got {kind}")
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"frame {index} must have shape (H, W, 3), got {frame.shape}")
        if frame.shape != frames[0].shape:
            raise ValueError(f"frame {index} has shape {frame.shape}, frame 0 has {frames[0].shape}")

    from PIL import Image

    path = pathlib.Path(path)
    images = [Image.fromarray(np.ascontiguousarray(frame)) for frame in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return path
