"""Tests of commgrid.rendering: RGB frames, the message strip, text grids and GIF files."""

from __future__ import annotations

import numpy as np
import pytest

from commgrid.rendering import (
    BACKGROUND,
    BASE_PALETTE,
    BIT_OFF,
    BIT_ON,
    GRID_LINE,
    SENSOR_ALPHA,
    STRIP_BACKGROUND,
    agent_colors,
    message_strip_width,
    render_ansi,
    render_rgb,
    write_gif,
)

CELL = 24
SIZE = 5
POS = np.array([0, 12, 24])
GOAL = np.array([4, 20, 24])


def centre(cell: int, cell_px: int = CELL, size: int = SIZE) -> tuple[int, int]:
    row, col = divmod(cell, size)
    return row * cell_px + cell_px // 2, col * cell_px + cell_px // 2


def ring_pixel(cell: int, cell_px: int = CELL, size: int = SIZE) -> tuple[int, int]:
    row, col = divmod(cell, size)
    return row * cell_px + 1, col * cell_px + cell_px // 2


def plain_pixel(cell: int, cell_px: int = CELL, size: int = SIZE) -> tuple[int, int]:
    """A pixel of the cell that neither a goal ring nor an agent disc covers."""
    row, col = divmod(cell, size)
    inset = max(1, cell_px // 8) + 1
    return row * cell_px + inset, col * cell_px + inset


def test_frame_shape_dtype_and_grid_lines():
    frame = render_rgb(SIZE, POS, GOAL, cell_px=CELL)
    assert frame.shape == (SIZE * CELL + 1, SIZE * CELL + 1, 3) and frame.dtype == np.uint8
    lines = np.arange(0, SIZE * CELL + 1, CELL)
    assert (frame[lines, :] == GRID_LINE).all() and (frame[:, lines] == GRID_LINE).all()
    assert frame[plain_pixel(7)].tolist() == BACKGROUND.tolist()


def test_agents_fill_their_cell_centre_and_goals_their_border():
    frame = render_rgb(SIZE, POS, GOAL, cell_px=CELL)
    colors = agent_colors(3)
    for agent in range(3):
        assert frame[centre(POS[agent])].tolist() == colors[agent].tolist()
        assert frame[ring_pixel(GOAL[agent])].tolist() == colors[agent].tolist()
    assert frame[centre(GOAL[0])].tolist() == BACKGROUND.tolist()
    assert frame[ring_pixel(POS[0])].tolist() == BACKGROUND.tolist()


def test_frame_geometry_holds_for_other_cell_sizes():
    for cell_px in (8, 13, 40):
        frame = render_rgb(3, np.array([4]), np.array([8]), cell_px=cell_px)
        color = agent_colors(1)[0].tolist()
        assert frame.shape[:2] == (3 * cell_px + 1, 3 * cell_px + 1)
        assert frame[centre(4, cell_px, 3)].tolist() == color
        assert frame[ring_pixel(8, cell_px, 3)].tolist() == color
        assert frame[plain_pixel(4, cell_px, 3)].tolist() == BACKGROUND.tolist()


def test_sensor_range_tints_the_chebyshev_block_only():
    frame = render_rgb(SIZE, np.array([12]), np.array([0]), sensor_range=1, cell_px=CELL)
    expected = np.round((1 - SENSOR_ALPHA) * 255 + SENSOR_ALPHA * agent_colors(1)[0].astype(float)).tolist()
    inside = [6, 7, 8, 11, 13, 16, 17, 18]
    for cell in inside:
        assert frame[plain_pixel(cell)].tolist() == expected
    for cell in set(range(1, 25)) - set(inside) - {12}:
        assert frame[plain_pixel(cell)].tolist() == BACKGROUND.tolist()
    untinted = render_rgb(SIZE, np.array([12]), np.array([0]), cell_px=CELL)
    assert frame[centre(12)].tolist() == untinted[centre(12)].tolist()


def test_sensor_tint_of_overlapping_ranges_mixes_the_colours():
    frame = render_rgb(SIZE, np.array([10, 12]), np.array([0, 4]), sensor_range=1, cell_px=CELL)
    colors = agent_colors(2).astype(float)
    expected = np.round((1 - SENSOR_ALPHA) * 255 + SENSOR_ALPHA * colors.mean(axis=0)).tolist()
    assert frame[plain_pixel(11)].tolist() == expected


def test_message_strip_grows_with_agents_and_shows_the_bits():
    rng = np.random.default_rng(0)
    pitch, margin = CELL // 3, CELL // 6
    heights = []
    for num_agents in (2, 3, 4):
        bits = rng.random((num_agents, 40)) < 0.5
        pos, goal = np.arange(num_agents), np.arange(num_agents) + 10
        frame = render_rgb(SIZE, pos, goal, messages=bits, cell_px=CELL)
        heights.append(frame.shape[0])
        grid = SIZE * CELL + 1
        assert frame.shape[1] == message_strip_width(40, CELL) > grid
        assert frame[grid, 0].tolist() == STRIP_BACKGROUND.tolist()
        square = np.arange(num_agents)[:, None] * pitch + grid + margin + (pitch - 1) // 2
        columns = np.arange(41)[None, :] * pitch + margin + (pitch - 1) // 2
        shown = frame[square, columns]
        np.testing.assert_array_equal(shown[:, 0], agent_colors(num_agents))
        np.testing.assert_array_equal(shown[:, 1:], np.where(bits[:, :, None], BIT_ON, BIT_OFF))
    assert np.diff(heights).tolist() == [pitch, pitch]
    assert heights[0] == SIZE * CELL + 1 + 2 * pitch + 2 * margin


def test_short_messages_keep_the_grid_width():
    frame = render_rgb(SIZE, POS, GOAL, messages=np.array([[1, 0], [0, 0], [1, 1]]), cell_px=CELL)
    assert frame.shape[1] == SIZE * CELL + 1
    np.testing.assert_array_equal(frame[: SIZE * CELL + 1], render_rgb(SIZE, POS, GOAL, cell_px=CELL))


def test_render_rgb_rejects_bad_input():
    with pytest.raises(ValueError, match="distinct"):
        render_rgb(SIZE, np.array([1, 1]), np.array([2, 3]))
    with pytest.raises(ValueError, match="messages"):
        render_rgb(SIZE, POS, GOAL, messages=np.zeros((2, 4), dtype=bool))
    with pytest.raises(ValueError, match="0/1"):
        render_rgb(SIZE, POS, GOAL, messages=np.full((3, 4), 2))
    with pytest.raises(ValueError, match="cell_px"):
        render_rgb(SIZE, POS, GOAL, cell_px=4)
    with pytest.raises(ValueError, match="sensor_range"):
        render_rgb(SIZE, POS, GOAL, sensor_range=-1)
    with pytest.raises(ValueError, match=r"\(K,\)"):
        render_rgb(SIZE, POS[None], GOAL[None])


def test_agent_colors_are_fixed_distinct_and_never_background_colours():
    np.testing.assert_array_equal(agent_colors(10), BASE_PALETTE)
    many = agent_colors(1000)
    np.testing.assert_array_equal(agent_colors(37), many[:37])
    assert many.dtype == np.uint8 and len(np.unique(many, axis=0)) == 1000
    chroma = many.astype(int).max(axis=1) - many.astype(int).min(axis=1)
    assert chroma.min() > 60
    assert agent_colors(0).shape == (0, 3)
    with pytest.raises(ValueError, match="num_agents"):
        agent_colors(-1)


def test_render_ansi_matches_the_expected_text():
    text = render_ansi(SIZE, POS, GOAL)
    assert text == "0...a\n.....\n..1..\n.....\nb...*\n"
    assert render_ansi(3, np.array([8, 2]), np.array([2, 5])) == "..1\n..b\n..0\n"


def test_render_ansi_names_agents_beyond_nine_with_capitals():
    pos = np.arange(11)
    goal = np.arange(11) + 20
    lines = render_ansi(6, pos, goal).splitlines()
    assert lines[0] == "012345" and lines[1] == "6789A."
    assert lines[3] == "..abcd" and lines[4] == "efghij" and lines[5] == "k....."
    with pytest.raises(ValueError, match="26"):
        render_ansi(8, np.arange(27), np.arange(27) + 30)


def test_gif_round_trip(tmp_path):
    from PIL import Image

    frames = [render_rgb(SIZE, np.array([shift, 12, 24]), GOAL, cell_px=CELL) for shift in range(3)]
    path = write_gif(frames, tmp_path / "episode.gif", fps=5)
    assert path == tmp_path / "episode.gif" and path.exists()
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (SIZE * CELL + 1, SIZE * CELL + 1)
        for index, frame in enumerate(frames):
            gif.seek(index)
            assert gif.info["duration"] == 200
            np.testing.assert_array_equal(np.asarray(gif.convert("RGB")), frame)


def test_gif_merges_identical_consecutive_frames_keeping_their_time(tmp_path):
    from PIL import Image

    still = render_rgb(SIZE, POS, GOAL)
    moved = render_rgb(SIZE, np.array([1, 12, 24]), GOAL)
    path = write_gif([still, still, moved], tmp_path / "run.gif", fps=4)
    with Image.open(path) as gif:
        durations = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations.append(gif.info["duration"])
    assert durations == [500, 250]


def test_write_gif_rejects_bad_frames(tmp_path):
    frame = render_rgb(SIZE, POS, GOAL)
    with pytest.raises(ValueError, match="at least one"):
        write_gif([], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="frame 1 has shape"):
        write_gif([frame, frame[:-1]], tmp_path / "a.gif")
    with pytest.raises(TypeError, match="uint8"):
        write_gif([frame.astype(float)], tmp_path / "a.gif")
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        write_gif([frame[:, :, 0]], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="fps"):
        write_gif([frame], tmp_path / "a.gif", fps=0)
    assert not (tmp_path / "a.gif").exists()


def test_obstacles_are_drawn_in_both_modes():
    from commgrid.rendering import OBSTACLE, render_ansi, render_rgb

    frame = render_rgb(3, np.array([0, 8]), np.array([2, 6]), cell_px=10, obstacles=np.array([4]))
    assert frame[15, 15].tolist() == OBSTACLE.tolist() and frame[25, 5].tolist() != OBSTACLE.tolist()
    mask = np.zeros(9, dtype=bool)
    mask[4] = True
    np.testing.assert_array_equal(render_rgb(3, np.array([0, 8]), np.array([2, 6]), cell_px=10, obstacles=mask), frame)
    assert render_ansi(3, np.array([0, 8]), np.array([2, 6]), np.array([4, 3])) == "0.a\n##.\nb.1\n"
