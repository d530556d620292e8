"""One experiment = one method on one env with one seed: build it, train it while recording a learning curve.

The CLI (``commgrid train``) and the reproduction scripts in ``examples/`` both run experiments through this module,
so every method is trained, recorded and evaluated the same way.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.diffcomm import DiffComm
from baselines.evaluation import EvaluationResult, evaluate
from wrappers import BitFlip, ChannelNoise, Compose, DistanceBitFlip, GilbertElliott, MessageDrop

__all__ = ["CURVE_FIELDS", "Experiment", "load_model", "model_env", "parse_noise", "read_curve",
           "training_statistics"]

CURVE_FIELDS = ("env_steps", "episodes", "wall_time", "ep_len_mean", "ep_rew_mean", "success_rate")
METHODS = ("diffcomm", "rcl")
EPISODE_BUDGET_CHUNK = 256  # the fewest env-steps trained between checks of an episode budget

NOISE_MODELS = {
    "bitflip": (BitFlip, "p01[,p10]"),
    "drop": (MessageDrop, "p"),
    "gilbert": (GilbertElliott, "p_good_to_bad,p_bad_to_good[,flip_good,flip_bad]"),
    "distance": (DistanceBitFlip, "p_near,p_far,radius"),
}


def parse_noise(spec: str | None) -> ChannelNoise | str | None:
    """Parse a noise spec: ``none``, ``paper`` (the id's own), ``bitflip:0.1,0.05``, ``drop:0.2``,
    ``gilbert:0.05,0.25,0,0.5``, ``distance:0.01,0.2,3``, or several joined by ``+`` (applied in order).

    Args:
        spec: the text, or None (same as ``paper``).

    Returns:
        A noise model, None for a noise-free channel, or the string ``"paper"``.

    Example:
        >>> parse_noise("drop:0.1+bitflip:0.1,0.05")
        Compose(MessageDrop(p=0.1), BitFlip(p01=0.1, p10=0.05))
    """
    if spec is None or spec == "paper":
        return "paper"
    if spec == "none":
        return None
    models = []
    for part in spec.split("+"):
        name, _, arguments = part.partition(":")
        if name not in NOISE_MODELS:
            raise ValueError(f"unknown noise model {name!r} in {spec!r}; expected none, paper or one of "
                             + ", ".join(f"{key}:{usage}" for key, (_, usage) in NOISE_MODELS.items()))
        try:
            values = [float(value) for value in arguments.split(",")] if arguments else []
        except ValueError as error:
            raise ValueError(f"noise {part!r}: arguments must be numbers, {NOISE_MODELS[name][1]}") from error
        models.append(NOISE_MODELS[name][0](*values))
    return models[0] if len(models) == 1 else Compose(*models)


@dataclass
class Experiment:
    """A training run: method, env, channel, budget and seed, with a learning curve recorded as it trains.

    Args:
        method: "diffcomm" (the differentiable trainer) or "rcl" (reinforced communication learning on SB3).
        env_id: a comm id, e.g. ``commgrid/HiddenGoalComm-v0``.
        estimator: the diffcomm estimator ("dither", "noisy_dither", "real", "none", ...); for rcl, "none" means
            the no-communication baseline and anything else RCL proper.
        message_length: L, message elements (diffcomm).
        levels: |M|, symbols per element (diffcomm).
        noise: noise spec for :func:`parse_noise`; "paper" keeps the id's.
        env_kwargs: task arguments (``size``, ``max_cycles``, ...).
        timesteps: env-steps of training.
        episodes: when set, train until this many training episodes have finished instead (``timesteps`` unused).
        seed: the run's seed.
        curve_points: how many points the learning curve records.
        model_kwargs: further arguments to the trainer (``n_envs``, ``learning_rate``, ``algo`` for rcl, ...).

    Example:
        >>> run = Experiment("diffcomm", "commgrid/HiddenGoalComm-v0", timesteps=64, curve_points=2,
        ...                  env_kwargs={"size": 3}, model_kwargs={"n_envs": 4, "n_steps": 4, "network": "tiny"})
        >>> [row["env_steps"] for row in run.train()]
        [32, 64]
    """

    method: str
    env_id: str
    estimator: str = "dither"
    message_length: int = 10
    levels: int = 16
    noise: str = "paper"
    env_kwargs: dict = field(default_factory=dict)
    timesteps: int = 100_000
    episodes: int | None = None
    seed: int = 0
    curve_points: int = 50
    model_kwargs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        for name in ("timesteps", "curve_points") + (("episodes",) if self.episodes is not None else ()):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        self.model: Any = None
        self.curve: list[dict[str, float]] = []

    def env_arguments(self) -> dict[str, Any]:
        """The env's keyword arguments, with the channel's noise resolved."""
        kwargs = dict(self.env_kwargs)
        noise = parse_noise(self.noise)
        if noise != "paper":
            kwargs["noise"] = noise
        return kwargs

    def build(self) -> Any:
        """Build the model (not trained)."""
        if self.method == "diffcomm":
            self.model = DiffComm(self.env_id, estimator=self.estimator, message_length=self.message_length,
                                  levels=self.levels, seed=self.seed, env_kwargs=self.env_arguments(),
                                  **self.model_kwargs)
        else:
            from baselines.rcl import RCL

            self.model = RCL(self.env_id, seed=self.seed, no_comm=self.estimator == "none",
                             env_kwargs=self.env_arguments(), **self.model_kwargs)
        return self.model

    def train(self, progress_bar: bool = False) -> list[dict[str, float]]:
        """Train for the budget, recording :attr:`curve_points` evenly spaced points; returns the curve.

        The budget is :attr:`episodes` finished training episodes when set, else :attr:`timesteps` env-steps. An
        episode budget is approached in chunks sized from the env-steps per episode so far (at least
        :data:`EPISODE_BUDGET_CHUNK`), so it is overshot by the episodes that end within the last chunk.
        """
        if self.model is None:
            self.build()
        by_episodes = self.episodes is not None
        budget = self.episodes if by_episodes else self.timesteps
        start, done = time.perf_counter(), 0
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=budget, unit="episode" if by_episodes else "step",
                       desc=f"{self.method}[{self.estimator}] seed {self.seed}")
        for point in range(1, self.curve_points + 1):
            milestone = math.ceil(budget * point / self.curve_points)
            before = self._progress(done)
            while self._progress(done) < milestone:
                step = self._steps_towards(milestone, done) if by_episodes else milestone - done
                self._learn_more(step)
                done += step
            if bar is not None:
                bar.update(self._progress(done) - before)
            if not self.curve or self.curve[-1]["env_steps"] < done:
                self.curve.append({"env_steps": done, "wall_time": time.perf_counter() - start,
                                   **training_statistics(self.model)})
        if bar is not None:
            bar.close()
        return self.curve

    def _steps_towards(self, milestone: int, done: int) -> int:
        episodes = int(self.model.num_episodes)
        if episodes == 0:
            return EPISODE_BUDGET_CHUNK
        return max(EPISODE_BUDGET_CHUNK, math.ceil((milestone - episodes) * done / episodes))

    def _progress(self, env_steps: int) -> int:
        return int(self.model.num_episodes) if self.episodes is not None else env_steps

    def _learn_more(self, timesteps: int) -> None:
        if isinstance(self.model, DiffComm):
            self.model.learn(timesteps, reset_num_timesteps=False)
        else:
            self.model.learn(timesteps)

    def evaluate(self, n_episodes: int = 200, seed: int = 12345) -> EvaluationResult:
        """Evaluate the trained model decentralised on fresh episodes of the same env."""
        env_id, kwargs = model_env(self.model)
        return evaluate(self.model, env_id, n_episodes=n_episodes, seed=seed, **kwargs)

    def write_curve(self, path: str | Path) -> Path:
        """Write the learning curve as CSV (columns :data:`CURVE_FIELDS`)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=CURVE_FIELDS)
            writer.writeheader()
            for row in self.curve:
                writer.writerow({key: row[key] for key in CURVE_FIELDS})
        return path


def training_statistics(model: Any) -> dict[str, float]:
    """Episodes so far and the mean length, team reward and success of the last 100 training episodes.

    Args:
        model: a :class:`DiffComm` or an :class:`~baselines.rcl.RCL`.
    """
    if isinstance(model, DiffComm):
        stats = model.episode_statistics()
        return {"episodes": model.num_episodes, "ep_len_mean": stats["rollout/ep_len_mean"],
                "ep_rew_mean": stats["rollout/ep_rew_mean"], "success_rate": stats["rollout/success_rate"]}
    buffer, successes = list(model.model.ep_info_buffer), list(model.model.ep_success_buffer)
    return {
        "episodes": int(model.num_episodes),
        "ep_len_mean": float(np.mean([info["l"] for info in buffer])) if buffer else math.nan,
        "ep_rew_mean": float(np.mean([info["r"] for info in buffer])) if buffer else math.nan,
        "success_rate": float(np.mean(successes)) if successes else math.nan,
    }


def model_env(model: Any) -> tuple[str | None, dict[str, Any]]:
    """The env id a model was trained on and the arguments (channel width included) that rebuild its env."""
    if isinstance(model, DiffComm):
        return model.env_id, {**model.env_kwargs, "message_bits": model.env.message_bits}
    return model.config["env_id"], {**model.config["env_kwargs"], "message_bits": model.message_bits}


def read_curve(path: str | Path) -> dict[str, np.ndarray]:
    """Read a curve CSV written by :meth:`Experiment.write_curve` into column arrays."""
    with Path(path).open() as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        raise ValueError(f"{path} holds no curve rows")
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def load_model(path: str | Path, env: Any = None) -> Any:
    """Load a saved DiffComm (``.pt``) or RCL (``.zip``) model."""
    path = Path(path)
    if path.suffix == ".zip":
        from baselines.rcl import RCL

        return RCL.load(path, env=env)
    if path.suffix == ".pt":
        return DiffComm.load(path, env=env)
    raise ValueError(f"model files are .pt (DiffComm) or .zip (RCL), got {path}")
