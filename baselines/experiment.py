"""One experiment = one method on one env with one seed: build it, train it while recording a learning curve.

The CLI (``commgrid train``) and the reproduction scripts in ``examples/`` both run experiments through this module,
so every method is trained, recorded and evaluated the same way.
"""

from __future__ import annotations

import csv
import hashlib
import inspect
import json
import math
import pickle
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.checkpoint import CheckpointError
from baselines.diffcomm import DiffComm
from baselines.evaluation import EvaluationResult, evaluate
from commgrid._io import atomic_open, atomic_write_text
from wrappers import ChannelNoise, Compose
from wrappers._checks import check_choice, check_seed, positive_int
from wrappers.noise import NOISE_MODELS, noise_to_config

__all__ = [
    "CURVE_FIELDS",
    "Experiment",
    "Interrupted",
    "ParentGone",
    "Run",
    "StopWhenFlat",
    "config_hash",
    "env_arguments",
    "load_model",
    "model_env",
    "model_suffix",
    "parse_noise",
    "read_curve",
    "training_statistics",
]

CURVE_FIELDS = ("env_steps", "episodes", "wall_time", "ep_len_mean", "ep_rew_mean", "success_rate")
METHODS = ("diffcomm", "rcl")
EPISODE_BUDGET_CHUNK = 256  # the fewest env-steps trained between checks of an episode budget



def _spec_usage(model: type[ChannelNoise]) -> str:
    """``p01[,p10]``: a model's fields as a noise spec takes them, the optional ones in brackets."""
    parameters = list(inspect.signature(model.__init__).parameters.values())[1:]
    required = [p.name for p in parameters if p.default is inspect.Parameter.empty]
    optional = [p.name for p in parameters if p.default is not inspect.Parameter.empty]
    return ",".join(required) + (f"[,{','.join(optional)}]" if optional else "")


# the noise specs' names and arguments, read from the models themselves (wrappers.noise declares them once)
NOISE_SPECS = {model.spec_name: (model, _spec_usage(model)) for model in NOISE_MODELS}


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
        if name not in NOISE_SPECS:
            raise ValueError(f"unknown noise model {name!r} in {spec!r}; expected none, paper or one of "
                             + ", ".join(f"{key}:{usage}" for key, (_, usage) in NOISE_SPECS.items()))
        try:
            values = [float(value) for value in arguments.split(",")] if arguments else []
        except ValueError as error:
            raise ValueError(f"noise {part!r}: arguments must be numbers, {NOISE_SPECS[name][1]}") from error
        models.append(NOISE_SPECS[name][0](*values))
    return models[0] if len(models) == 1 else Compose(*models)


@dataclass(frozen=True)
class StopWhenFlat:
    """Stop an episode-budgeted run early once its learning curve has been flat for a while (issue 12.2's rule for
    RCL: a curve flat over its last 5·10⁴ episodes may stop at 10⁵).

    Args:
        min_episodes: never stop before this many training episodes.
        window: the curve is flat when no point of the last ``window`` episodes improves the mean episode length on
            the point at the window's start by more than ``tolerance`` (relative).
        tolerance: relative improvement that still counts as flat.
    """

    min_episodes: int = 100_000
    window: int = 50_000
    tolerance: float = 0.02

    def is_flat(self, curve: list[dict[str, float]]) -> bool:
        """Whether ``curve`` (rows with ``episodes`` and ``ep_len_mean``) is flat by this rule at its last point."""
        if not curve or curve[-1]["episodes"] < self.min_episodes:
            return False
        start = curve[-1]["episodes"] - self.window
        before = [row for row in curve if row["episodes"] <= start]
        if not before or not math.isfinite(before[-1]["ep_len_mean"]):
            return False
        reference = before[-1]["ep_len_mean"]
        inside = [row["ep_len_mean"] for row in curve if row["episodes"] > start and math.isfinite(row["ep_len_mean"])]
        return bool(inside) and reference - min(inside) <= self.tolerance * reference

    def describe(self) -> str:
        return f"flat (within {self.tolerance:.0%}) over its last {self.window:,} episodes"


@dataclass
class Experiment:
    """A training run: method, env, channel, budget and seed, with a learning curve recorded as it trains.

    Args:
        method: "diffcomm" (the differentiable trainer) or "rcl" (reinforced communication learning on SB3).
        env_id: a comm id, e.g. ``commgrid/HiddenGoalComm-v0``.
        estimator: the diffcomm estimator ("dither", "noisy_dither", "real", "none", "reinforce", ...); for rcl,
            "none" means the no-communication baseline and anything else RCL proper.
        message_length: L, message elements (diffcomm).
        levels: |M|, symbols per element (diffcomm).
        noise: noise spec for :func:`parse_noise`; "paper" keeps the id's.
        env_kwargs: task arguments (``size``, ``max_cycles``, ...).
        timesteps: env-steps of training.
        episodes: when set, train until this many training episodes have finished instead (``timesteps`` unused).
        seed: the run's seed.
        curve_points: how many points the learning curve records.
        model_kwargs: further arguments to the trainer (``n_envs``, ``learning_rate``, ``algo`` for rcl, ...).
        stop_when_flat: with an episode budget, stop early when the curve is flat by this rule.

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
    stop_when_flat: StopWhenFlat | None = None

    def __post_init__(self) -> None:
        check_choice("method", self.method, METHODS)
        for name in ("timesteps", "curve_points") + (("episodes",) if self.episodes is not None else ()):
            positive_int(name, getattr(self, name))
        check_seed("seed", self.seed)
        self.model: Any = None
        self.curve: list[dict[str, float]] = []
        self.env_steps = 0
        self.train_seconds = 0.0
        self.train_cpu_seconds = 0.0
        self.next_point = 1
        self.stopped_early = False
        self._should_stop: Callable[[], bool] | None = None
        self._stop_requested = False

    # ------------------------------------------------------------------------------------------------ identity
    @classmethod
    def from_config(cls, config: dict[str, Any], budget: dict[str, int]) -> Experiment:
        """Rebuild an experiment from its :meth:`config` and :meth:`budget` (e.g. read from a checkpoint)."""
        config = dict(config)
        stop = config.pop("stop_when_flat", None)
        if set(budget) not in ({"episodes"}, {"timesteps"}):
            raise ValueError(f"a budget is {{'episodes': N}} or {{'timesteps': N}}, got {budget!r}")
        return cls(**config, **budget, stop_when_flat=None if stop is None else StopWhenFlat(**stop))

    def config(self) -> dict[str, Any]:
        """Everything that defines the run except its budget, as plain JSON values."""
        return {"method": self.method, "env_id": self.env_id, "estimator": self.estimator,
                "message_length": self.message_length, "levels": self.levels, "noise": self.noise,
                "env_kwargs": dict(self.env_kwargs), "seed": self.seed, "curve_points": self.curve_points,
                "model_kwargs": dict(self.model_kwargs),
                "stop_when_flat": None if self.stop_when_flat is None else asdict(self.stop_when_flat)}

    def budget(self) -> dict[str, int]:
        """The budget: ``{"episodes": N}`` or ``{"timesteps": N}``."""
        return {"episodes": self.episodes} if self.episodes is not None else {"timesteps": self.timesteps}

    def config_hash(self) -> str:
        """A short digest of :meth:`config` and :meth:`budget`: two runs with equal hashes train the same way."""
        return config_hash({**self.config(), "budget": self.budget()})

    def env_arguments(self) -> dict[str, Any]:
        """The env's keyword arguments, with the channel's noise resolved."""
        kwargs = dict(self.env_kwargs)
        noise = parse_noise(self.noise)
        if noise != "paper":
            kwargs["noise"] = noise
        return kwargs

    def channel(self) -> dict[str, Any]:
        """The channel the model trains on: bits per agent per step and the noise model (as plain values)."""
        if self.model is None:
            self.build()
        env = self.model.env if isinstance(self.model, DiffComm) else None
        if env is None:
            noise = parse_noise(self.noise)
            return {"message_bits": getattr(self.model, "message_bits", None),
                    "noise": self.noise if noise == "paper" else noise_to_config(noise)}
        return {"message_bits": int(env.message_bits), "noise": noise_to_config(env.noise)}

    # ------------------------------------------------------------------------------------------------ training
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

    @property
    def finished(self) -> bool:
        """Whether the budget is spent (or the run stopped early)."""
        return self.stopped_early or self.next_point > self.curve_points

    def train(self, progress_bar: bool = False, on_chunk: Callable[[Experiment], None] | None = None,
              should_stop: Callable[[], bool] | None = None) -> list[dict[str, float]]:
        """Train for the budget (or what is left of it), recording :attr:`curve_points` evenly spaced points.

        The budget is :attr:`episodes` finished training episodes when set, else :attr:`timesteps` env-steps. DiffComm
        trains to each curve point with ``learn(total_episodes=...)`` (overshooting by at most one rollout's
        episodes); SB3's RCL approaches it in chunks of env-steps sized from the steps per episode so far (at least
        :data:`EPISODE_BUDGET_CHUNK`).

        Args:
            progress_bar: show a tqdm bar.
            on_chunk: called as ``on_chunk(self)`` after every chunk of training (e.g. to checkpoint); the
                experiment's :meth:`state` is then consistent with its model.
            should_stop: polled after every update (DiffComm) or chunk; when it returns True training stops at once
                with :class:`Interrupted`, the experiment's state consistent with its model.

        Returns:
            The curve.

        Raises:
            Interrupted: when ``should_stop`` asked to stop.
        """
        self._should_stop, self._stop_requested = should_stop, False
        if self.model is None:
            self.build()
        budget = self.episodes if self.episodes is not None else self.timesteps
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=budget, initial=self._progress(), unit="episode" if self.episodes else "step",
                       desc=f"{self.method}[{self.estimator}] seed {self.seed}")
        while not self.finished:
            milestone = math.ceil(budget * self.next_point / self.curve_points)
            while self._progress() < milestone:
                before, tick, cpu = self._progress(), time.perf_counter(), time.process_time()
                self._learn_more(milestone - before)
                self.train_seconds += time.perf_counter() - tick
                self.train_cpu_seconds += time.process_time() - cpu
                if bar is not None:
                    bar.update(self._progress() - before)
                if self._stop_asked():
                    raise Interrupted(f"stopped at {self.env_steps:,} env-steps")
                if on_chunk is not None and self._progress() < milestone:
                    on_chunk(self)
            if not self.curve or self.curve[-1]["env_steps"] < self.env_steps:
                self.curve.append({"env_steps": self.env_steps, "wall_time": self.train_seconds,
                                   **training_statistics(self.model)})
            self.next_point += 1
            if self.episodes is not None and self.stop_when_flat is not None:
                self.stopped_early = self.stop_when_flat.is_flat(self.curve) and not self.finished
            if on_chunk is not None:
                on_chunk(self)
        if bar is not None:
            bar.close()
        return self.curve

    def _progress(self) -> int:
        return int(self.model.num_episodes) if self.episodes is not None else self.env_steps

    def _stop_asked(self) -> bool:
        """Poll ``should_stop``; once it has said stop, the answer stays yes."""
        if not self._stop_requested and self._should_stop is not None and self._should_stop():
            self._stop_requested = True
        return self._stop_requested

    def _learn_more(self, amount: int) -> None:
        """Train ``amount`` more episodes (episode budget) or env-steps."""
        by_episodes = self.episodes is not None
        if isinstance(self.model, DiffComm):
            callback = None if getattr(self, "_should_stop", None) is None else (lambda _: not self._stop_asked())
            budget = {"total_episodes": amount} if by_episodes else {"total_timesteps": amount}
            self.model.learn(reset_num_timesteps=False, callback=callback, **budget)
            self.env_steps = int(self.model.num_timesteps)
            return
        if not by_episodes:
            self.model.learn(amount)
            self.env_steps += amount
            return
        # SB3's RCL counts env-steps only: approach the episode milestone in chunks sized from the steps per episode
        episodes = int(self.model.num_episodes)
        steps = EPISODE_BUDGET_CHUNK if episodes == 0 else max(EPISODE_BUDGET_CHUNK,
                                                                 math.ceil(amount * self.env_steps / episodes))
        self.model.learn(steps)
        self.env_steps += steps

    # ------------------------------------------------------------------------------------------------ state
    def state(self) -> dict[str, Any]:
        """The run's progress beside its model (JSON): curve so far, counters, time, next curve point."""
        return {"curve": [dict(row) for row in self.curve], "env_steps": self.env_steps,
                "train_seconds": self.train_seconds, "train_cpu_seconds": self.train_cpu_seconds,
                "next_point": self.next_point,
                "stopped_early": self.stopped_early}

    def restore(self, model: Any, state: dict[str, Any]) -> None:
        """Continue from a model and the :meth:`state` saved beside it."""
        self.model = model
        self.curve = [dict(row) for row in state["curve"]]
        self.env_steps = int(state["env_steps"])
        self.train_seconds = float(state["train_seconds"])
        self.train_cpu_seconds = float(state.get("train_cpu_seconds", 0.0))
        self.next_point = int(state["next_point"])
        self.stopped_early = bool(state["stopped_early"])

    # ------------------------------------------------------------------------------------------------ results
    def evaluate(self, n_episodes: int = 200, seed: int = 12345) -> EvaluationResult:
        """Evaluate the trained model decentralised on fresh episodes of the same env."""
        env_id, kwargs = model_env(self.model)
        return evaluate(self.model, env_id, n_episodes=n_episodes, seed=seed, **kwargs)

    def write_curve(self, path: str | Path) -> Path:
        """Write the learning curve as CSV (columns :data:`CURVE_FIELDS`), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=CURVE_FIELDS)
            writer.writeheader()
            for row in self.curve:
                writer.writerow({key: row[key] for key in CURVE_FIELDS})
        return path


class Interrupted(Exception):
    """Training was asked to stop (e.g. Ctrl-C) and stopped between two updates."""


class ParentGone(RuntimeError):
    """The process that started a run has died: the run writes nothing more."""


class Run:
    """An :class:`Experiment` trained in a folder of its own: checkpointed every few minutes, resumed, summarised.

    The folder holds ``curve.csv`` (the curve so far, rewritten at every checkpoint), ``checkpoint.json`` (the
    experiment's progress, its config hash and budget, and the model file it goes with), that ``model-<n>.pt``, and
    at the end ``summary.json``. Every file is written atomically; ``checkpoint.json`` is written after the model file
    it names, so a kill at any moment leaves a consistent checkpoint. The run is :attr:`finished` only when
    ``summary.json`` is whole, says ``"status": "finished"`` and records this experiment's config hash and budget; a
    checkpoint of another config or budget is ignored (and replaced), so nothing old is taken for new.

    Args:
        experiment: the run to train.
        folder: its folder.
        eval_episodes: episodes of the final decentralised evaluation.
        eval_seed: seed of those episodes.
        checkpoint_seconds: training time between checkpoints.
        alive: called before every write; when it returns False the run raises :class:`ParentGone` instead of
            writing (a worker whose parent died must not write results).
        extra: more fields for ``summary.json`` (a label, ...).
    """

    def __init__(self, experiment: Experiment, folder: str | Path, eval_episodes: int = 200, eval_seed: int = 12345,
                 checkpoint_seconds: float = 180.0, alive: Callable[[], bool] | None = None,
                 extra: dict[str, Any] | None = None) -> None:
        self.experiment = experiment
        self.folder = Path(folder)
        self.eval_episodes = positive_int("eval_episodes", eval_episodes)
        self.eval_seed = eval_seed
        self.checkpoint_seconds = float(checkpoint_seconds)
        self.alive = alive
        self.extra = dict(extra or {})
        self._last_checkpoint = 0.0
        self.resume_note: str | None = None

    @property
    def summary_path(self) -> Path:
        return self.folder / "summary.json"

    @property
    def checkpoint_path(self) -> Path:
        return self.folder / "checkpoint.json"

    def _matches(self, record: dict[str, Any]) -> bool:
        experiment = self.experiment
        return record.get("config_hash") == experiment.config_hash() and record.get("budget") == experiment.budget()

    def finished_summary(self) -> dict[str, Any] | None:
        """The summary on disk if it is whole and records this run finished with the same config and budget."""
        summary = _read_json(self.summary_path)
        if summary is None or summary.get("status") != "finished" or not self._matches(summary):
            return None
        return summary

    @property
    def finished(self) -> bool:
        return self.finished_summary() is not None

    def resume(self) -> bool:
        """Load the last checkpoint of this config and budget into the experiment; False when there is none."""
        record = _read_json(self.checkpoint_path)
        if record is None or not self._matches(record):
            return False
        path = self.folder / record["model_file"]
        try:
            model = load_model(path)
        except Exception as error:  # e.g. an env whose saved state no longer fits the code: keep what can be kept
            if path.suffix != ".pt":
                raise
            try:
                model = DiffComm.load(path, resume=False)
            except Exception:
                warnings.warn(f"{path}: cannot be loaded ({error}); the run starts again", stacklevel=2)
                return False
            warnings.warn(f"{path}: the run's env state cannot be restored ({error}); continuing from its weights, "
                          "optimiser and counters with a fresh env (not bit for bit)", stacklevel=2)
            self.resume_note = f"resumed at {record['state']['env_steps']:,} env-steps with a fresh env"
        self.experiment.restore(model, record["state"])
        return True

    def _check_alive(self) -> None:
        if self.alive is not None and not self.alive():
            raise ParentGone(f"{self.folder}: the parent process is gone; not writing")

    def checkpoint(self, force: bool = False) -> None:
        """Save the model, the curve so far and the progress (when :attr:`checkpoint_seconds` have passed)."""
        experiment = self.experiment
        if not force and experiment.train_seconds - self._last_checkpoint < self.checkpoint_seconds:
            return
        self._check_alive()
        self._last_checkpoint = experiment.train_seconds
        self.folder.mkdir(parents=True, exist_ok=True)
        model_file = f"model-{experiment.env_steps}{model_suffix(experiment.model)}"
        experiment.model.save(self.folder / model_file)
        experiment.write_curve(self.folder / "curve.csv")
        record = {"config_hash": experiment.config_hash(), "budget": experiment.budget(),
                  "config": experiment.config(), "model_file": model_file, "state": experiment.state(),
                  **self.extra}
        atomic_write_text(self.checkpoint_path, json.dumps(record, indent=1) + "\n")
        for stale in self.folder.glob("model-*.*"):
            if stale.name != model_file:
                stale.unlink(missing_ok=True)

    def execute(self, progress_bar: bool = False, should_stop: Callable[[], bool] | None = None,
                ) -> tuple[str, dict[str, Any]]:
        """Train (resuming when a checkpoint of this run exists), evaluate and write the summary.

        When ``should_stop`` returns True (polled between updates), the run checkpoints, writes a summary marked
        ``"interrupted"`` (training statistics, no evaluation) and raises :class:`Interrupted`; :meth:`execute`
        later resumes it.

        Returns:
            ``(what, summary)``, ``what`` one of ``"kept"`` (already finished), ``"resumed"`` or ``"trained"``.
        """
        summary = self.finished_summary()
        if summary is not None:
            return "kept", summary
        what = "resumed" if self.resume() else "trained"
        self._check_alive()
        self.folder.mkdir(parents=True, exist_ok=True)
        # nothing of an older run (another config or budget) stays beside the new one
        stale = [self.summary_path] + ([] if what == "resumed" else
                                       [self.checkpoint_path, self.folder / "curve.csv",
                                        *self.folder.glob("model-*.*")])
        for path in stale:
            path.unlink(missing_ok=True)
        self._last_checkpoint = self.experiment.train_seconds
        try:
            self.experiment.train(progress_bar=progress_bar, on_chunk=lambda _: self.checkpoint(),
                                  should_stop=should_stop)
        except Interrupted:
            self.checkpoint(force=True)
            atomic_write_text(self.summary_path, json.dumps(self.summarise(None, "interrupted"), indent=2) + "\n")
            raise
        self.checkpoint(force=True)
        summary = self.summarise(self.experiment.evaluate(n_episodes=self.eval_episodes, seed=self.eval_seed))
        self._check_alive()
        atomic_write_text(self.summary_path, json.dumps(summary, indent=2) + "\n")
        return what, summary

    def summarise(self, result: EvaluationResult | None, status: str = "finished") -> dict[str, Any]:
        """The summary's fields: identity, budget, what was trained, the channel and every env argument, and the
        evaluation (or, for an unfinished run, the training statistics so far)."""
        experiment = self.experiment
        statistics = training_statistics(experiment.model)
        summary = {**self.extra, "status": status, "config_hash": experiment.config_hash(),
                   "budget": experiment.budget(), "config": experiment.config(), "env_id": experiment.env_id,
                   "env_arguments": env_arguments(experiment.model), "channel": experiment.channel(),
                   "seed": experiment.seed, "episodes_trained": int(statistics["episodes"]),
                   "env_steps_trained": int(experiment.env_steps), "train_seconds": round(experiment.train_seconds, 1),
                   "train_cpu_seconds": round(experiment.train_cpu_seconds, 1),
                   "stopped_early": experiment.stop_when_flat.describe() if experiment.stopped_early else None}
        if self.resume_note is not None:
            summary["resume_note"] = self.resume_note
        if result is None:
            return {**summary, "training": {key: statistics[key] for key in ("ep_len_mean", "ep_rew_mean",
                                                                             "success_rate")}}
        return {**summary, "eval_seed": self.eval_seed, **result.as_dict()}


def _read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from ``path``, or None when it is missing, truncated or not an object."""
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def config_hash(config: dict[str, Any]) -> str:
    """16 hex digits of the SHA-256 of ``config`` as canonical JSON.

    Example:
        >>> config_hash({"b": 1, "a": [2]}) == config_hash({"a": [2], "b": 1})
        True
    """
    canonical = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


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


def model_suffix(model: Any) -> str:
    """The file suffix a model saves to: ``.pt`` (DiffComm) or ``.zip`` (RCL)."""
    return ".pt" if isinstance(model, DiffComm) else ".zip"


def env_arguments(model: Any) -> dict[str, Any]:
    """Every argument of the task a model trains on, defaults included (size, agents, limits, rewards, ...)."""
    venv = getattr(getattr(model, "env", None), "venv", None)
    world = getattr(venv, "world", None)
    if world is None:
        _, kwargs = model_env(model)
        return {key: value for key, value in kwargs.items() if key != "noise"}
    arguments = {"size": world.size, "num_agents": world.num_agents, "max_cycles": world.max_cycles,
                 "shared_reward": world.shared_reward, **asdict(world.rewards)}
    if hasattr(world, "sensor_range"):
        arguments["sensor_range"] = world.sensor_range
    return arguments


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
    if path.suffix not in (".pt", ".zip"):
        raise ValueError(f"model files are .pt (DiffComm) or .zip (RCL), got {path}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        if path.suffix == ".zip":
            from baselines.rcl import RCL

            return RCL.load(path, env=env)
        return DiffComm.load(path, env=env)
    except CheckpointError:
        raise
    except (pickle.UnpicklingError, EOFError, KeyError, RuntimeError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path}: not a model this version can load ({type(error).__name__})") from None
