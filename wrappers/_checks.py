"""Argument checks for every commgrid package: each returns the checked value or raises the error that names it.

The one convention: ``check_x(name, value, ...)``; a value of the wrong type raises ``TypeError``, a value of the
right type outside its range raises ``ValueError``; both messages name the argument, the value and what was expected.
Bools are refused wherever a number is expected. ``wrappers`` depends on nothing of commgrid's, so ``commgrid`` and
``baselines`` import their checks from here.
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Iterable

import numpy as np

__all__ = [
    "MAX_SEED", "check_bool", "check_choice", "check_int", "check_real", "check_seed", "positive_int", "probability",
]

MAX_SEED = 2**64 - 1


def check_int(name: str, value: object, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as a Python int, if it is an integer (numpy integers included) in ``[minimum, maximum]``.

    Args:
        name: the argument's name, for the error.
        value: what was passed.
        minimum: the smallest allowed value, or None.
        maximum: the largest allowed value, or None.

    Raises:
        TypeError: if ``value`` is not an integer (bools, floats, strings and arrays are refused).
        ValueError: if it is outside the range.

    Example:
        >>> check_int("size", 10, minimum=2)
        10
    """
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an int, got {value!r} of type bool")
    try:
        integer = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an int, got {value!r} of type {type(value).__name__}") from None
    if minimum is not None and integer < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {integer!r}")
    if maximum is not None and integer > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {integer!r}")
    return integer


def positive_int(name: str, value: object) -> int:
    """``value`` as an int, if it is an integer of at least 1 (:func:`check_int` with ``minimum=1``).

    Example:
        >>> positive_int("message_bits", 40)
        40
    """
    return check_int(name, value, minimum=1)


def check_real(
    name: str,
    value: object,
    minimum: float | None = None,
    maximum: float | None = None,
    *,
    exclusive_minimum: bool = False,
) -> float:
    """``value`` as a finite float, if it is a real number in its range.

    Args:
        name: the argument's name, for the error.
        value: what was passed.
        minimum: the smallest allowed value (or the bound it must exceed, with ``exclusive_minimum``), or None.
        maximum: the largest allowed value, or None.
        exclusive_minimum: require ``value > minimum`` rather than ``>=``.

    Raises:
        TypeError: if ``value`` is not a real number (bools and strings are refused).
        ValueError: if it is NaN, infinite or outside the range.

    Example:
        >>> check_real("learning_rate", 1e-3, minimum=0.0, exclusive_minimum=True)
        0.001
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r} of type {type(value).__name__}")
    real = float(value)
    if not math.isfinite(real):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum is not None and (real <= minimum if exclusive_minimum else real < minimum):
        raise ValueError(f"{name} must be {'>' if exclusive_minimum else '>='} {minimum}, got {value!r}")
    if maximum is not None and real > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value!r}")
    return real


def probability(name: str, value: object) -> float:
    """``value`` as a float, if it is a real number in [0, 1].

    Raises:
        TypeError: if ``value`` is not a real number (bools are refused).
        ValueError: if it is outside [0, 1].

    Example:
        >>> probability("p", 0.25)
        0.25
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number in [0, 1], got {value!r} of type {type(value).__name__}")
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


def check_seed(name: str, value: object) -> int | None:
    """``value`` as a seed: None, or an integer in [0, 2⁶⁴ − 1] (Python or numpy integer scalars).

    Args:
        name: the argument's name, for the error.
        value: what was passed.

    Raises:
        TypeError: for bools, floats, strings, arrays (0-d included) and anything else that is not an integer.
        ValueError: for a negative seed or one beyond 2⁶⁴ − 1.

    Example:
        >>> check_seed("seed", 3), check_seed("seed", None)
        (3, None)
    """
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        raise TypeError(f"{name} must be None or an int, got the array {value!r}")
    return check_int(name, value, minimum=0, maximum=MAX_SEED)


def check_bool(name: str, value: object) -> bool:
    """``value``, if it is a bool (numpy bools included, returned as a Python bool).

    Raises:
        TypeError: for anything else (ints 0 and 1 included).

    Example:
        >>> check_bool("count_corrupted", True)
        True
    """
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be a bool, got {value!r} of type {type(value).__name__}")
    return bool(value)


def check_choice(name: str, value: object, choices: Iterable[str]) -> str:
    """``value``, if it is one of the strings ``choices``.

    Raises:
        TypeError: if ``value`` is not a string.
        ValueError: if it is not one of ``choices``.

    Example:
        >>> check_choice("message_space", "multibinary", ("multibinary", "multidiscrete"))
        'multibinary'
    """
    options = tuple(choices)
    if not isinstance(value, str):
        raise TypeError(f"{name} must be one of {', '.join(map(repr, options))}, got {value!r}")
    if value not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}, got {value!r}")
    return value
