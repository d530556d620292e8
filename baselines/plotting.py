"""Learning-curve figures laid out as the paper's (length above, reward below; mean ± std over seeds) and GIFs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.experiment import model_env, read_curve
from commgrid._io import atomic_open

__all__ = ["mean_curve", "plot_curves", "record_episode"]


def mean_curve(paths: Sequence[str | Path], x: str = "episodes", column: str = "ep_len_mean",
               points: int = 100) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over runs of ``column`` against ``x``, each run interpolated onto a common grid.

    The grid runs from the largest first x to the largest last x; at every grid point the mean and std are over the
    runs that reach it, so no run is extrapolated and a run still in progress only shortens nothing.

    Args:
        paths: curve CSVs of the runs (seeds) of one method.
        x: the x column ("episodes", "env_steps" or "wall_time").
        column: the y column.
        points: grid points.

    Returns:
        (grid, mean, std).
    """
    curves = [read_curve(path) for path in paths]
    valid = [(c[x][np.isfinite(c[column])], c[column][np.isfinite(c[column])]) for c in curves]
    valid = [(xs, ys) for xs, ys in valid if len(xs)]
    if not valid:
        raise ValueError(f"no finite {column!r} values in {list(map(str, paths))}")
    low, high = max(xs[0] for xs, _ in valid), max(xs[-1] for xs, _ in valid)
    grid = np.linspace(low, high, points) if high > low else np.array([low])
    values = np.stack([np.where(grid <= xs[-1], np.interp(grid, xs, ys), np.nan) for xs, ys in valid])
    return grid, np.nanmean(values, axis=0), np.nanstd(values, axis=0)


def plot_curves(
    groups: Mapping[str, Sequence[str | Path]],
    out: str | Path,
    x: str = "episodes",
    oracle_length: float | None = None,
    title: str = "",
    references: Mapping[str, float] | None = None,
    count_runs: bool = True,
) -> Path:
    """Plot mean episode length (top) and mean episode reward (bottom) of every labelled group of runs.

    Args:
        groups: label → curve CSVs of that method's seeds.
        out: PNG path.
        x: x axis column.
        oracle_length: draw the oracle's mean episode length as a dashed line.
        title: figure title.
        references: more reference levels (label → mean episode length), each a dashed line of its own style.
        count_runs: append the number of runs to every label.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (length_axis, reward_axis) = plt.subplots(2, 1, figsize=(6.4, 7.2), sharex=True)
    for label, paths in groups.items():
        for axis, column in ((length_axis, "ep_len_mean"), (reward_axis, "ep_rew_mean")):
            grid, mean, std = mean_curve(paths, x=x, column=column)
            count = f" ({len(paths)} {'run' if len(paths) == 1 else 'runs'})" if count_runs else ""
            (line,) = axis.plot(grid, mean, label=label + count)
            axis.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    levels = dict(references or {})
    if oracle_length is not None:
        levels = {"oracle": oracle_length, **levels}
    for (name, value), style in zip(levels.items(), ("--", ":", "-.", (0, (5, 5))), strict=False):
        length_axis.axhline(value, color="black", linestyle=style, linewidth=1, label=f"{name}: {value:.1f}")
    length_axis.set_ylabel("mean episode length (lower is better)")
    reward_axis.set_ylabel("mean episode reward (higher is better)")
    reward_axis.set_xlabel({"episodes": "# episodes", "env_steps": "env-steps", "wall_time": "seconds"}[x])
    length_axis.legend(fontsize=8)
    if title:
        length_axis.set_title(title)
    for axis in (length_axis, reward_axis):
        axis.grid(alpha=0.3)
    figure.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out, "wb") as handle:
        figure.savefig(handle, format="png", dpi=120)
    plt.close(figure)
    return out


def record_episode(model: Any, seed: int = 0, max_steps: int = 64, deterministic: bool = False,
                   cell_px: int = 24) -> list[np.ndarray]:
    """Run one episode of ``model`` decentralised and draw every step with the bits each agent sent.

    Args:
        model: a trained DiffComm or RCL.
        seed: the episode's seed.
        max_steps: frames at most.
        deterministic: greedy actions.
        cell_px: pixels per grid cell.

    Returns:
        RGB frames (H, W, 3) uint8, the first before any step.
    """
    import commgrid
    from commgrid.rendering import render_rgb

    env_id, kwargs = model_env(model)
    if env_id is None:
        raise ValueError("the model does not name its env id; record_episode needs one")
    env = commgrid.make_vector(env_id, 1, **kwargs)
    world = env.venv.world
    sensor_range = getattr(world, "sensor_range", None)
    obs, _ = env.reset(seed=seed)
    sent = np.zeros((world.num_agents, env.message_bits), dtype=bool)
    frames = [render_rgb(world.size, world.pos[0], world.goal[0], sensor_range, sent, cell_px)]
    state, start = None, np.ones(1, dtype=bool)
    for _ in range(max_steps):
        action, state = model.predict(obs, state, start, deterministic)
        start = np.zeros(1, dtype=bool)
        goals = world.goal[0].copy()
        obs, _, terminated, truncated, info = env.step(action["action"], action["message"])
        if terminated[0] or truncated[0]:  # the world has already reset: draw its final state
            positions = info["final_state"][0, 0::2].reshape(world.num_agents, -1).argmax(axis=1)
            frames.append(render_rgb(world.size, positions, goals, sensor_range, action["message"][0], cell_px))
            break
        frames.append(render_rgb(world.size, world.pos[0], world.goal[0], sensor_range, action["message"][0],
                                 cell_px))
    return frames
