"""Argument checks shared by the channel modules: they raise the error that names the bad value."""

from __future__ import annotations

import numbers


def probability(name: str, value: float) -> float:
    """``value`` as a float, if it is a real number in [0, 1].

    Raises:
        TypeError: if ``value`` is not a real number (bools are refused).
        ValueError: if it is outside [0, 1].

    Example:
        >>> probability("p", 0.25)
        0.25
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number in [0, 1], got {value!r}")
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


def positive_int(name: str, value: int) -> int:
    """``value`` as an int, if it is an integer of at least 1.

    Raises:
        TypeError: if ``value`` is not an integer (bools are refused).
        ValueError: if it is below 1.

    Example:
        >>> positive_int("message_bits", 40)
        40
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {value!r}")
    if value < 1:
        raise ValueError(f"{name} must be at least 1, got {value!r}")
    return int(value)
