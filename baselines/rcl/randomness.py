"""A private copy of the global generators SB3 draws from, swapped in around SB3's calls and out after.

Stable-baselines3 draws from the global generators: weights are initialised and actions sampled from torch's default
generator, PPO shuffles its minibatches with ``np.random``, and ``set_random_seed`` reseeds python's ``random``,
``np.random`` and torch. :class:`PrivateRandomness` holds RCL's own states of those three generators;
:meth:`PrivateRandomness.active` installs them for a block and, on leaving it, keeps what the block drew and puts the
caller's global states back, so an RCL neither reads nor changes the global generators.
"""

from __future__ import annotations

import contextlib
import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

__all__ = ["PrivateRandomness"]


class PrivateRandomness:
    """RCL's own python, numpy (legacy global) and torch (CPU) generator states.

    Args:
        seed: the seed (an int in [0, 2⁶⁴ − 1]), or None for fresh OS entropy. The three states are derived from it
            through ``np.random.SeedSequence``.

    Example:
        >>> before = np.random.get_state()[1].copy()
        >>> private = PrivateRandomness(0)
        >>> with private.active():
        ...     first = np.random.random()
        >>> with PrivateRandomness(0).active():
        ...     again = np.random.random()
        >>> first == again, bool((np.random.get_state()[1] == before).all())
        (True, True)
    """

    def __init__(self, seed: int | None) -> None:
        python_seed, numpy_seed, torch_seed = np.random.SeedSequence(seed).generate_state(3, dtype=np.uint64).tolist()
        self.python_state: Any = random.Random(python_seed).getstate()
        self.numpy_state: Any = np.random.RandomState(numpy_seed % 2**32).get_state()
        self.torch_state = torch.Generator().manual_seed(torch_seed).get_state()
        self._depth = 0

    @contextlib.contextmanager
    def active(self) -> Iterator[None]:
        """Run the block on the private states (re-entrant: a nested block shares the outer one's states)."""
        if self._depth:
            self._depth += 1
            try:
                yield
            finally:
                self._depth -= 1
            return
        saved = (random.getstate(), np.random.get_state(), torch.get_rng_state())
        random.setstate(self.python_state)
        np.random.set_state(self.numpy_state)
        torch.set_rng_state(self.torch_state)
        self._depth = 1
        try:
            yield
        finally:
            self._depth = 0
            self.python_state, self.numpy_state, self.torch_state = (
                random.getstate(),
                np.random.get_state(),
                torch.get_rng_state(),
            )
            random.setstate(saved[0])
            np.random.set_state(saved[1])
            torch.set_rng_state(saved[2])

    def to_json(self) -> dict[str, Any]:
        """The python and numpy states as JSON data (the torch state is a tensor: :attr:`torch_state`)."""
        version, internal, gauss = self.python_state
        name, keys, position, has_gauss, cached = self.numpy_state
        return {
            "python": [version, list(internal), gauss],
            "numpy": [name, keys.tolist(), int(position), int(has_gauss), float(cached)],
        }

    def load(self, data: dict[str, Any], torch_state: torch.Tensor) -> None:
        """Restore states saved by :meth:`to_json` and :attr:`torch_state`.

        Raises:
            ValueError: for data that is not such a state.
        """
        try:
            version, internal, gauss = data["python"]
            name, keys, position, has_gauss, cached = data["numpy"]
            python_state = (int(version), tuple(int(value) for value in internal), gauss)
            numpy_state = (str(name), np.asarray(keys, dtype=np.uint32), int(position), int(has_gauss), float(cached))
            random.Random().setstate(python_state)
            np.random.RandomState().set_state(numpy_state)
            torch.Generator().set_state(torch_state)
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise ValueError(f"not a saved generator state ({type(error).__name__}: {error})") from None
        self.python_state, self.numpy_state, self.torch_state = python_state, numpy_state, torch_state.clone()
