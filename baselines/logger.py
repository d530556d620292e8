"""The trainers' logging without stable-baselines3 at import: a silent logger, a stdout table, SB3's only when asked.

Every logger has SB3's ``Logger`` interface as the trainers use it: ``record(key, value)`` and ``dump(step)``. CSV and
tensorboard output go through stable-baselines3's logger, imported only when a log folder is given.
"""

from __future__ import annotations

import sys
from typing import IO, Any, Protocol

__all__ = ["NullLogger", "StdoutLogger", "TrainingLogger", "make_logger"]


class TrainingLogger(Protocol):
    """What the trainers call on a logger (stable-baselines3's ``Logger`` is one)."""

    def record(self, key: str, value: Any, exclude: Any = None) -> None: ...

    def dump(self, step: int = 0) -> None: ...


class NullLogger:
    """A logger that keeps the last values and writes nothing.

    Example:
        >>> logger = NullLogger()
        >>> logger.record("train/loss", 1.5)
        >>> logger.dump(10)
        >>> logger.name_to_value
        {}
    """

    def __init__(self) -> None:
        self.name_to_value: dict[str, Any] = {}

    def record(self, key: str, value: Any, exclude: Any = None) -> None:
        """Keep ``value`` under ``key`` until the next dump."""
        self.name_to_value[key] = value

    def dump(self, step: int = 0) -> None:
        """Forget the recorded values."""
        self.name_to_value.clear()


class StdoutLogger(NullLogger):
    """Print the recorded values as a two-column table at each dump, as stable-baselines3's stdout format does.

    Args:
        stream: where to write (standard output by default).

    Example:
        >>> import io
        >>> stream = io.StringIO()
        >>> logger = StdoutLogger(stream)
        >>> logger.record("time/episodes", 12)
        >>> logger.dump(100)
        >>> "time/episodes" in stream.getvalue()
        True
    """

    def __init__(self, stream: IO[str] | None = None) -> None:
        super().__init__()
        self.stream = stream

    def dump(self, step: int = 0) -> None:
        """Write the table and forget the values."""
        if not self.name_to_value:
            return
        rows = [(key, f"{value:.4g}" if isinstance(value, float) else str(value))
                for key, value in sorted(self.name_to_value.items())]
        width_key = max(len(key) for key, _ in rows)
        width_value = max(len(value) for _, value in rows)
        line = "-" * (width_key + width_value + 7)
        body = "\n".join(f"| {key:<{width_key}} | {value:>{width_value}} |" for key, value in rows)
        stream = self.stream if self.stream is not None else sys.stdout
        stream.write(f"{line}\n{body}\n{line}\n")
        stream.flush()
        super().dump(step)


def make_logger(folder: str | None, verbose: int) -> TrainingLogger:
    """The logger for a trainer: SB3's csv + tensorboard (+ stdout) for a folder, else a stdout table or nothing.

    Args:
        folder: the log folder, or None.
        verbose: 0 silent, 1 print to stdout.

    Example:
        >>> type(make_logger(None, 0)).__name__
        'NullLogger'
    """
    if folder is None:
        return StdoutLogger() if verbose else NullLogger()
    from stable_baselines3.common.logger import configure  # only here: the import costs seconds

    return configure(folder, (["stdout"] if verbose else []) + ["csv", "tensorboard"])
