"""A private copy of the global generators SB3 draws from, swapped in around SB3's calls and out after.

Stable-baselines3 draws from the global generators: weights are initialised and actions sampled from torch's default
generator, and PPO (and RecurrentPPO) shuffle their minibatches with ``np.random``; given a seed, its
``set_random_seed`` also reseeds python's ``random``, ``np.random`` and torch. RCL never gives SB3 a seed (it seeds the
env itself), so python's ``random`` is never touched, and :class:`PrivateRandomness` holds RCL's own states of the
other two: :meth:`PrivateRandomness.active` installs them for a block and, on leaving it, keeps what the block drew and
puts the caller's states back, so an RCL neither draws from nor changes the global generators. (Only the states are
read and written here; nothing is drawn.)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

__all__ = ["PrivateRandomness"]


class PrivateRandomness:
    """RCL's own numpy (the legacy global ``RandomState``) and torch (CPU default generator) states.

    Args:
        seed: the seed (an int in [0, 2⁶⁴ − 1]), or None for fresh OS entropy. Both states are derived from it
            through ``np.random.SeedSequence``.

    Example:
        >>> before = torch.get_rng_state()
        >>> with PrivateRandomness(0).active():
        ...     first = torch.empty(3).uniform_()  # what SB3 does when it initialises weights
        >>> with PrivateRandomness(0).active():
        ...     again = torch.empty(3).uniform_()
        >>> torch.equal(first, again), torch.equal(torch.get_rng_state(), before)
        (True, True)
    """

    def __init__(self, seed: int | None) -> None:
        numpy_seed, torch_seed = np.random.SeedSequence(seed).generate_state(2, dtype=np.uint64).tolist()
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
        saved = (np.random.get_state(), torch.get_rng_state())
        np.random.set_state(self.numpy_state)
        torch.set_rng_state(self.torch_state)
        self._depth = 1
        try:
            yield
        finally:
            self._depth = 0
            self.numpy_state, self.torch_state = np.random.get_state(), torch.get_rng_state()
            np.random.set_state(saved[0])
            torch.set_rng_state(saved[1])

    def current(self) -> tuple[Any, torch.Tensor]:
        """The private numpy and torch states as they are now (inside :meth:`active`, the live global ones)."""
        if self._depth:
            return np.random.get_state(), torch.get_rng_state()
        return self.numpy_state, self.torch_state

    def to_json(self) -> tuple[dict[str, Any], torch.Tensor]:
        """The current states (see :meth:`current`): numpy's as JSON data, torch's as a tensor."""
        numpy_state, torch_state = self.current()
        name, keys, position, has_gauss, cached = numpy_state
        return {"numpy": [name, keys.tolist(), int(position), int(has_gauss), float(cached)]}, torch_state.clone()

    def load(self, data: dict[str, Any], torch_state: torch.Tensor) -> None:
        """Restore states saved by :meth:`to_json` and :attr:`torch_state`.

        Raises:
            ValueError: for data that is not such a state.
        """
        try:
            name, keys, position, has_gauss, cached = data["numpy"]
            numpy_state = (str(name), np.asarray(keys, dtype=np.uint32), int(position), int(has_gauss), float(cached))
            np.random.RandomState().set_state(numpy_state)
            torch.Generator().set_state(torch_state)
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise ValueError(f"not a saved generator state ({type(error).__name__}: {error})") from None
        self.numpy_state, self.torch_state = numpy_state, torch_state.clone()
