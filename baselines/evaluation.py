"""Evaluate any trained model on the batched comm face: episode length, team reward and success rate.

:func:`noise_sweep` evaluates one model over several channels (trained on one, evaluated on the others): the
discrete estimators read bits, so any noise model of :mod:`wrappers.noise` applies at evaluation.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import commgrid
from commgrid._io import atomic_open
from wrappers._checks import check_seed, positive_int
from wrappers.noise import BitFlip, ChannelNoise, MessageDrop
from wrappers.vector import VectorCommChannel

__all__ = ["EvaluationResult", "Predictor", "SweepPoint", "add_sweep_arguments", "evaluate", "noise_sweep",
           "parse_sweep", "plot_sweep", "run_sweep", "sweep_table"]


class Predictor(Protocol):
    """What :func:`evaluate` needs: the trainers' decentralised ``predict`` over the batched comm face."""

    def predict(
        self, obs: dict[str, np.ndarray], state: Any = None, episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[dict[str, np.ndarray], Any]: ...


@dataclass(frozen=True)
class EvaluationResult:
    """Statistics over the evaluated episodes.

    Args:
        lengths: every episode's length.
        rewards: every episode's team reward (Σ over steps of Σ_i r_i).
        successes: whether every episode ended with all agents on their goals.
    """

    lengths: np.ndarray
    rewards: np.ndarray
    successes: np.ndarray

    @property
    def mean_length(self) -> float:
        """Mean episode length."""
        return float(self.lengths.mean())

    @property
    def std_length(self) -> float:
        """Standard deviation of the episode length."""
        return float(self.lengths.std())

    @property
    def mean_reward(self) -> float:
        """Mean team reward per episode."""
        return float(self.rewards.mean())

    @property
    def std_reward(self) -> float:
        """Standard deviation of the team reward per episode."""
        return float(self.rewards.std())

    @property
    def se_length(self) -> float:
        """Standard error of the mean episode length."""
        return float(self.lengths.std(ddof=1) / math.sqrt(len(self.lengths))) if len(self.lengths) > 1 else math.nan

    @property
    def success_rate(self) -> float:
        """Fraction of episodes that ended with every agent on its goal."""
        return float(self.successes.mean())

    def as_dict(self) -> dict[str, float]:
        """The summary as plain floats (for logs and tables)."""
        return {
            "mean_length": self.mean_length,
            "std_length": self.std_length,
            "mean_reward": self.mean_reward,
            "std_reward": self.std_reward,
            "success_rate": self.success_rate,
            "episodes": float(len(self.lengths)),
        }


def evaluate(
    model: Predictor,
    env: str | VectorCommChannel,
    n_episodes: int = 100,
    deterministic: bool = False,
    seed: int = 0,
    n_envs: int = 32,
    **env_kwargs: Any,
) -> EvaluationResult:
    """Run ``model`` decentralised for ``n_episodes`` episodes: the first ⌈n/N⌉ episodes of every world.

    Args:
        model: a trained model with the trainers' ``predict`` (``DiffComm``, ``RCL``).
        env: a comm env id (built with ``n_envs`` worlds and ``env_kwargs``) or a VectorCommChannel.
        n_episodes: episodes to collect (≥ 1).
        deterministic: act greedily.
        seed: seeds the env and its channel.
        n_envs: worlds run together when ``env`` is an id.
        **env_kwargs: the env's arguments when ``env`` is an id.

    Returns:
        The per-episode lengths, team rewards and successes.
    """
    positive_int("n_episodes", n_episodes)
    check_seed("seed", seed)
    if isinstance(env, str):
        env = commgrid.make_vector(env, n_envs, **env_kwargs)
    if not isinstance(env, VectorCommChannel):
        raise TypeError(f"env must be a comm env id or a wrappers.VectorCommChannel, got {type(env).__name__}")
    per_world = -(-n_episodes // env.num_envs)
    counts = np.zeros(env.num_envs, dtype=np.int64)
    lengths, rewards, successes = (np.zeros((env.num_envs, per_world)) for _ in range(3))
    obs, _ = env.reset(seed=seed)
    state, episode_start = None, np.ones(env.num_envs, dtype=bool)
    while counts.min() < per_world:
        action, state = model.predict(obs, state, episode_start, deterministic)
        obs, _, terminated, truncated, info = env.step(action["action"], action["message"])
        episode_start = terminated | truncated
        if "episode" in info:
            worlds = info["final_index"]
            keep = counts[worlds] < per_world
            worlds, slots = worlds[keep], counts[worlds][keep]
            lengths[worlds, slots] = info["episode"]["length"][keep]
            rewards[worlds, slots] = info["episode"]["team_return"][keep]
            successes[worlds, slots] = info["episode"]["success"][keep]
            counts[worlds] += 1
    # every world's first episodes (so short episodes are not favoured), in episode-major order across worlds
    return EvaluationResult(
        lengths.T.reshape(-1)[:n_episodes],
        rewards.T.reshape(-1)[:n_episodes],
        successes.T.reshape(-1)[:n_episodes].astype(bool),
    )


# ---------------------------------------------------------------------------------------------------------------
# robustness sweep
# ---------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepPoint:
    """One channel of a :func:`noise_sweep`: the noise model (None: noise-free) and the evaluation on it."""

    noise: ChannelNoise | None
    result: EvaluationResult

    @property
    def label(self) -> str:
        """The channel as the sweep specs write it (``none``, ``bitflip:0.1``, ``bitflip:0.1,0.05``, ...)."""
        return noise_label(self.noise)


def noise_label(noise: ChannelNoise | None) -> str:
    """A short name of a channel: ``none``, ``bitflip:P`` (symmetric), ``bitflip:P01,P10``, ``drop:P``, or repr.

    Example:
        >>> noise_label(BitFlip(0.1, 0.05)), noise_label(BitFlip(0.2)), noise_label(None)
        ('bitflip:0.1,0.05', 'bitflip:0.2', 'none')
    """
    if noise is None:
        return "none"
    if type(noise) is BitFlip:
        return f"bitflip:{noise.p01:g}" if noise.symmetric else f"bitflip:{noise.p01:g},{noise.p10:g}"
    if type(noise) is MessageDrop:
        return f"drop:{noise.p:g}"
    return repr(noise)


def _generator_state(model: Any) -> Any:
    generator = getattr(model, "execution_generator", None)
    return generator.get_state() if hasattr(generator, "get_state") else None


def noise_sweep(
    model: Predictor,
    env_id: str,
    noises: Sequence[ChannelNoise | None],
    n_episodes: int = 200,
    seed: int = 0,
    deterministic: bool = False,
    n_envs: int = 32,
    **env_kwargs: Any,
) -> list[SweepPoint]:
    """Evaluate ``model`` on ``env_id`` once per channel in ``noises``, in order: how it degrades with the channel.

    Every evaluation uses the same ``seed`` (the same worlds and, for a noise-free comparison, the same channel
    draws) and starts the model's own sampling stream (``execution_generator``, when it has one) from where it was
    when the sweep began: common random numbers, so differences between channels are not sampling noise of the
    policy. The model's stream is left where the last evaluation ended.

    Args:
        model: a trained model with the trainers' ``predict``.
        env_id: a comm env id.
        noises: the channels: :class:`wrappers.noise.ChannelNoise` models, or None for a noise-free channel.
        n_episodes: episodes per channel.
        seed: the evaluation seed of every channel.
        deterministic: act greedily.
        n_envs: worlds run together.
        **env_kwargs: the env's arguments (``noise`` is set by the sweep).

    Returns:
        One :class:`SweepPoint` per channel, in the order of ``noises``.

    Raises:
        TypeError: for a channel that is not a noise model or None, or an env that is not an id.
        ValueError: for an empty sweep, or ``noise`` among ``env_kwargs``.

    Example:
        >>> from baselines import DiffComm
        >>> model = DiffComm("commgrid/HiddenGoalComm-v0", n_envs=4, network="tiny", seed=0, env_kwargs={"size": 3})
        >>> points = noise_sweep(model, "commgrid/HiddenGoalComm-v0", [None, BitFlip(0.3)], n_episodes=4, size=3,
        ...                      message_bits=40)
        >>> [point.label for point in points]
        ['none', 'bitflip:0.3']
    """
    if not isinstance(env_id, str):
        raise TypeError(f"env_id must be a comm env id, got {env_id!r}")
    noises = list(noises)
    if not noises:
        raise ValueError("noises must hold at least one channel, got none")
    for noise in noises:
        if noise is not None and not isinstance(noise, ChannelNoise):
            raise TypeError(f"noises must hold wrappers.noise.ChannelNoise models or None, got {noise!r}")
    if "noise" in env_kwargs:
        raise ValueError(f"the sweep sets the channel's noise; do not pass noise={env_kwargs['noise']!r}")
    positive_int("n_episodes", n_episodes)
    check_seed("seed", seed)
    start = _generator_state(model)
    points = []
    for noise in noises:
        if start is not None:
            model.execution_generator.set_state(start)
        result = evaluate(model, env_id, n_episodes=n_episodes, deterministic=deterministic, seed=seed,
                          n_envs=n_envs, noise=noise, **env_kwargs)
        points.append(SweepPoint(noise, result))
    return points


def sweep_table(points: Sequence[SweepPoint]) -> str:
    """A markdown table of a sweep: channel, mean episode length ± standard error, team reward, success.

    Example:
        >>> result = EvaluationResult(np.array([8.0, 10.0]), np.array([-3.0, -4.0]), np.array([True, True]))
        >>> print(sweep_table([SweepPoint(None, result)]))
        | channel | mean episode length | mean team reward | success |
        |---|---:|---:|---:|
        | none | 9.00 ± 1.00 | -3.50 | 100% |
    """
    lines = ["| channel | mean episode length | mean team reward | success |", "|---|---:|---:|---:|"]
    for point in points:
        r = point.result
        lines.append(f"| {point.label} | {r.mean_length:.2f} ± {r.se_length:.2f} | {r.mean_reward:.2f} | "
                     f"{r.success_rate:.0%} |")
    return "\n".join(lines)


def _flip_probability(noise: ChannelNoise | None) -> float | None:
    if noise is None:
        return 0.0
    if type(noise) is BitFlip and noise.symmetric:
        return noise.p01
    return None


def plot_sweep(curves: dict[str, Sequence[SweepPoint]], path: str | Path, title: str = "",
               oracle_length: float | None = None) -> Path:
    """Plot mean episode length (± standard error) against the channel for one or more models' sweeps.

    The x axis is the flip probability when every channel is noise-free or a symmetric BitFlip, else the channels
    in order, labelled.

    Args:
        curves: label → the model's sweep.
        path: the PNG to write (atomically).
        title: the figure's title.
        oracle_length: draw the oracle's mean episode length dashed.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    labels: list[str] = []
    numeric = True
    for points in curves.values():
        flips = [_flip_probability(point.noise) for point in points]
        numeric = numeric and None not in flips
        labels = labels if len(labels) >= len(points) else [point.label for point in points]
    for label, points in curves.items():
        x = [_flip_probability(point.noise) for point in points] if numeric else list(range(len(points)))
        ax.errorbar(x, [p.result.mean_length for p in points], yerr=[p.result.se_length for p in points],
                    marker="o", capsize=3, label=label)
    if oracle_length is not None:
        ax.axhline(oracle_length, color="0.4", linestyle="--", label="oracle")
    if numeric:
        ax.set_xlabel("bit-flip probability at evaluation (symmetric)")
    else:
        ax.set_xticks(range(len(labels)), labels, rotation=20)
        ax.set_xlabel("channel at evaluation")
    ax.set_ylabel("mean episode length")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)
    return path


def parse_sweep(spec: str) -> list[ChannelNoise | None]:
    """Parse a sweep: ``bitflip:0,0.05,0.1`` (symmetric flips at each probability; 0 is the noise-free channel),
    ``drop:0,0.1`` (message drops), or channels of :func:`baselines.experiment.parse_noise` separated by ``;``
    (``none;bitflip:0.1,0.05;drop:0.1+bitflip:0.05``).

    Example:
        >>> parse_sweep("bitflip:0,0.1")
        [None, BitFlip(p01=0.1, p10=0.1)]
        >>> parse_sweep("none;bitflip:0.1,0.05")
        [None, BitFlip(p01=0.1, p10=0.05)]
    """
    if not isinstance(spec, str):
        raise TypeError(f"a sweep spec is a str, got {spec!r}")
    name, _, values = spec.partition(":")
    if ";" not in spec and "+" not in spec and name in ("bitflip", "drop") and values:
        try:
            probabilities = [float(value) for value in values.split(",")]
        except ValueError as error:
            raise ValueError(f"sweep {spec!r}: the probabilities must be numbers") from error
        model = BitFlip if name == "bitflip" else MessageDrop
        return [None if p == 0 else model(p) for p in probabilities]
    from baselines.experiment import parse_noise

    channels = []
    for part in spec.split(";"):
        noise = parse_noise(part.strip())
        if isinstance(noise, str):
            raise ValueError(f"sweep {spec!r}: 'paper' is not a channel here; write it out, e.g. bitflip:0.1,0.05")
        channels.append(noise)
    return channels


def add_sweep_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--sweep`` and ``--sweep-out`` to ``commgrid evaluate``'s parser (the command then calls :func:`run_sweep`
    when ``--sweep`` is given).

    Args:
        parser: the ``evaluate`` subparser (it already has the model, env, episodes, seed and deterministic options).

    Returns:
        The parser.
    """
    parser.add_argument("--sweep", metavar="SPEC",
                        help="evaluate over several channels: bitflip:0,0.05,0.1,0.2,0.3 (symmetric flips), "
                             "drop:0,0.1, or channels separated by ';' (none;bitflip:0.1,0.05)")
    parser.add_argument("--sweep-out", default="sweep.png",
                        help="with --sweep: the plot of mean episode length against the channel (default "
                             "%(default)s); a markdown table is written beside it (.md)")
    return parser


def run_sweep(args: argparse.Namespace) -> int:
    """``commgrid evaluate MODEL --sweep SPEC``: print the sweep's table and write its plot and table."""
    from baselines.cli import load_model_and_env

    noises = parse_sweep(args.sweep)
    if getattr(args, "noise", "paper") != "paper":
        raise ValueError(f"--sweep sets the channel; drop --noise {args.noise}")
    model, env_id, kwargs = load_model_and_env(args)
    kwargs.pop("noise", None)
    points = noise_sweep(model, env_id, noises, n_episodes=args.episodes, seed=args.seed,
                         deterministic=args.deterministic, **kwargs)
    table = sweep_table(points)
    print(table)
    out = Path(args.sweep_out)
    plot_sweep({Path(args.model).name: points}, out, title=f"{Path(args.model).name} on {env_id}")
    with atomic_open(out.with_suffix(".md"), "w") as handle:
        handle.write(table + "\n")
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0
