"""Callbacks for the trainers' ``learn``: plain callables and stable-baselines3-style callback objects alike.

A callback is called once per update (after each rollout and gradient step) and stops training by returning False:

- a callable ``callback(model) -> bool | None``;
- an object with ``on_step()`` (e.g. an SB3 ``BaseCallback``: it is given the model with ``init_callback(model)``,
  then ``on_training_start``, ``update_locals``/``on_step`` per update and ``on_training_end``, as SB3 calls them)
  or only ``_on_step()``;
- a list or tuple of these, called in order (training stops when any returns False).

stable-baselines3 is never imported here: objects are recognised by their methods.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

__all__ = ["PeriodicCheckpoint", "TrainingCallback", "as_callback"]


class TrainingCallback:
    """One callback as the trainers drive it: ``start(model, locals)``, ``step(model, locals) -> bool``, ``end()``.

    Args:
        callback: a callable, a callback object, or a list of them (see the module docstring).

    Example:
        >>> calls = []
        >>> callback = TrainingCallback(lambda model: calls.append(model) or len(calls) < 2)
        >>> callback.start("model", {})
        >>> [callback.step("model", {}) for _ in range(2)]
        [True, False]
    """

    def __init__(self, callback: Any) -> None:
        if isinstance(callback, list | tuple):
            self.parts = [TrainingCallback(part) for part in callback]
        elif hasattr(callback, "on_step") or hasattr(callback, "_on_step") or callable(callback):
            self.parts = None
        else:
            raise TypeError(f"callback must be a callable, an object with on_step() or a list, got {callback!r}")
        self.callback = callback

    def start(self, model: Any, local_vars: dict) -> None:
        """Hand the model to SB3-style callbacks and tell them training starts."""
        if self.parts is not None:
            for part in self.parts:
                part.start(model, local_vars)
            return
        if hasattr(self.callback, "init_callback"):
            self.callback.init_callback(model)
        if hasattr(self.callback, "on_training_start"):
            self.callback.on_training_start(local_vars, globals())

    def step(self, model: Any, local_vars: dict) -> bool:
        """Call the callback after an update; False means stop."""
        if self.parts is not None:
            return all([part.step(model, local_vars) for part in self.parts])
        callback = self.callback
        if hasattr(callback, "update_locals"):
            callback.update_locals(local_vars)
        if hasattr(callback, "on_step"):
            result = callback.on_step()
        elif hasattr(callback, "_on_step"):
            result = callback._on_step()
        else:
            result = callback(model)
        return result is not False

    def end(self) -> None:
        """Tell SB3-style callbacks that training ended."""
        for part in self.parts or ():
            part.end()
        if self.parts is None and hasattr(self.callback, "on_training_end"):
            self.callback.on_training_end()


def as_callback(callback: Any) -> TrainingCallback | None:
    """Wrap ``callback`` for a trainer (None stays None).

    Example:
        >>> as_callback(None) is None
        True
    """
    return None if callback is None else TrainingCallback(callback)


class PeriodicCheckpoint:
    """A callback that saves the model (``model.save(path)``, atomic) every ``every_seconds`` of training.

    A run killed at any moment resumes from its last checkpoint exactly: ``DiffComm.load(path)`` then ``learn`` with
    the budget that was left (``reset_num_timesteps=False``) gives the run that was never interrupted.

    Args:
        path: the checkpoint file, replaced at each save.
        every_seconds: wall-clock seconds between saves (0 saves after every update).
        clock: the clock to read (for tests).

    Example:
        >>> import tempfile
        >>> from baselines import DiffComm
        >>> model = DiffComm("commgrid/HiddenGoalComm-v0", n_envs=2, n_steps=2, network="tiny", seed=0,
        ...                  env_kwargs={"size": 3})
        >>> saver = PeriodicCheckpoint(Path(tempfile.mkdtemp()) / "model.pt", every_seconds=0)
        >>> _ = model.learn(8, callback=saver)
        >>> saver.saves
        2
    """

    def __init__(self, path: str | os.PathLike, every_seconds: float = 300.0, clock: Any = time.monotonic) -> None:
        from wrappers._checks import check_real

        self.path = Path(path)
        self.every_seconds = check_real("every_seconds", every_seconds, minimum=0.0)
        self.clock = clock
        self.saves = 0
        self._last: float | None = None
        self.model: Any = None

    def init_callback(self, model: Any) -> None:
        """Remember the model and start the clock."""
        self.model = model
        self._last = self.clock()

    def on_step(self) -> bool:
        """Save when the interval has passed; never stops training."""
        now = self.clock()
        if self._last is None or now - self._last >= self.every_seconds:
            self.model.save(self.path)
            self.saves += 1
            self._last = now
        return True
