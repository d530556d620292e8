"""The shared key: a stateless counter-based generator that sender and receiver both hold (DESIGN §5).

Every draw is a hash of ``(seed, stream, episode, step, sender, element, ...)`` (a SplitMix64-style mixer), so the
dither, the permutation and the Gumbel noise of any message can be recomputed on either side of the channel from
the counters alone: nothing but the bits crosses it, and no generator state has to be kept in step.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from wrappers._checks import check_int, check_seed

__all__ = ["DITHER_STREAM", "GUMBEL_STREAM", "PERMUTATION_STREAM", "SharedKey"]

DITHER_STREAM = 1
PERMUTATION_STREAM = 2
GUMBEL_STREAM = 3

_GOLDEN_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX_MULTIPLIER_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_MULTIPLIER_2 = np.uint64(0x94D049BB133111EB)


def _mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser: a bijection of uint64 that spreads every input bit over the output (wraps mod 2**64)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _MIX_MULTIPLIER_1
    x = x ^ (x >> np.uint64(27))
    x = x * _MIX_MULTIPLIER_2
    return x ^ (x >> np.uint64(31))


def _counter_array(value: object, name: str) -> np.ndarray:
    """Convert a non-negative integer array-like to uint64, raising TypeError/ValueError on anything else."""
    array = np.asarray(value)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"{name} must hold integers, got dtype {array.dtype}")
    if np.issubdtype(array.dtype, np.signedinteger) and array.size and array.min() < 0:
        raise ValueError(f"{name} must be non-negative, got minimum {array.min()!r}")
    return array.astype(np.uint64)


def _episode_step_arrays(episode: object, step: object) -> tuple[np.ndarray, np.ndarray]:
    """Validate that episode and step are 1-D integer arrays of one length N and return them as int64."""
    episodes = np.asarray(episode)
    steps = np.asarray(step)
    if episodes.ndim != 1 or steps.ndim != 1 or episodes.shape != steps.shape:
        raise ValueError(
            f"episode and step must be 1-D arrays of the same length N, got shapes {episodes.shape} and {steps.shape}"
        )
    _counter_array(episodes, "episode")
    _counter_array(steps, "step")
    return episodes.astype(np.int64), steps.astype(np.int64)


def _check_width(width: float) -> float:
    """Return width as a float, raising ValueError unless it is finite and positive."""
    width = float(width)
    if not math.isfinite(width) or width <= 0:
        raise ValueError(f"width must be a finite positive number, got {width!r}")
    return width


class SharedKey:
    """Stateless counter-based generator shared by the senders and receivers of a channel.

    Every number is a pure function of ``(seed, stream, episode, step, sender, element, index)``: the fields are
    absorbed one after another into a 64-bit state with the SplitMix64 finaliser (``state = mix(state + γ·(field+1))``,
    uint64 arithmetic wrapping mod 2**64), so the same inputs give the same numbers in every process and on every
    platform, and no state has to be kept or synchronised.

    Args:
        seed: the shared secret, an integer in [0, 2**64).

    Example:
        >>> key = SharedKey(7)
        >>> bool(np.all(key.uniform([0, 1], 3, 0, 5) == SharedKey(7).uniform([0, 1], 3, 0, 5)))
        True
    """

    def __init__(self, seed: int):
        if seed is None:
            raise TypeError("seed must be an int in [0, 2**64 - 1], got None")
        self.seed = check_seed("seed", seed)
        self._seed_state = _mix64(np.asarray([seed], dtype=np.uint64) + _GOLDEN_GAMMA)[0]

    def __repr__(self) -> str:
        return f"SharedKey(seed={self.seed})"

    def hash(self, episode, step, sender, element, stream=0, index=0) -> np.ndarray:
        """Return the 64-bit hash of the counters, broadcast together.

        Args:
            episode: non-negative integer array-like.
            step: non-negative integer array-like.
            sender: non-negative integer array-like.
            element: non-negative integer array-like.
            stream: non-negative integer array-like naming what the numbers are for (dither, permutation, ...).
            index: non-negative integer array-like, a further counter (e.g. the symbol of a permutation).

        Returns:
            uint64 array with the broadcast shape of the counters.

        Example:
            >>> SharedKey(0).hash([0, 1], 0, 0, 0).dtype
            dtype('uint64')
        """
        state = self._seed_state
        with np.errstate(over="ignore"):
            for name, counter in (
                ("stream", stream),
                ("episode", episode),
                ("step", step),
                ("sender", sender),
                ("element", element),
                ("index", index),
            ):
                state = _mix64(state + (_counter_array(counter, name) + np.uint64(1)) * _GOLDEN_GAMMA)
        return np.asarray(state, dtype=np.uint64)

    def uniform(self, episode, step, sender, element, stream=0, index=0) -> np.ndarray:
        """Return uniforms in [0, 1), one per broadcast combination of the counters.

        The top 53 bits of :meth:`hash` give a float64 on the grid ``k·2**-53``.

        Args:
            episode: non-negative integer array-like.
            step: non-negative integer array-like.
            sender: non-negative integer array-like.
            element: non-negative integer array-like.
            stream: non-negative integer array-like (0 is free for users; the codec uses 1-3).
            index: non-negative integer array-like, a further counter.

        Returns:
            float64 array in [0, 1) with the broadcast shape of the counters.

        Example:
            >>> u = SharedKey(1).uniform(np.arange(4)[:, None], 0, 0, np.arange(3))
            >>> u.shape, bool(((u >= 0) & (u < 1)).all())
            ((4, 3), True)
        """
        top_bits = self.hash(episode, step, sender, element, stream, index) >> np.uint64(11)
        return top_bits.astype(np.float64) * 2.0**-53

    def _grid_hash(self, episode, step, num_senders: int, num_elements: int, stream: int, num_indices: int = 0):
        """Hash over the grid (N, K, L) or, when num_indices > 0, (N, K, L, num_indices)."""
        episodes, steps = _episode_step_arrays(episode, step)
        num_senders = check_int("num_senders", num_senders, 1)
        num_elements = check_int("num_elements", num_elements, 1)
        extra = (1,) if num_indices else ()
        index = np.arange(num_indices).reshape(1, 1, 1, -1) if num_indices else 0
        return self.hash(
            episodes.reshape(-1, 1, 1, *extra),
            steps.reshape(-1, 1, 1, *extra),
            np.arange(num_senders).reshape(1, -1, 1, *extra),
            np.arange(num_elements).reshape(1, 1, -1, *extra),
            stream,
            index,
        )

    def dither(self, episode, step, num_senders: int, num_elements: int, width: float) -> torch.Tensor:
        """Return the dither of every (world, sender, element): uniform in [-width/2, width/2).

        Values are drawn in float64 and rounded to float32; the rare value that rounds up to ``width/2`` is moved
        to the float32 just below it so the interval stays half-open.

        Args:
            episode: (N,) non-negative integers, the episode counter of each world.
            step: (N,) non-negative integers, the step within the episode of each world.
            num_senders: K, the number of senders.
            num_elements: L, the number of message elements per sender.
            width: the width of the interval (the quantiser step δ).

        Returns:
            float32 tensor (N, K, L).

        Example:
            >>> eps = SharedKey(3).dither(np.array([0, 1]), np.array([5, 5]), 2, 10, 1 / 15)
            >>> tuple(eps.shape), bool((eps.abs() <= 1 / 30).all())
            ((2, 2, 10), True)
        """
        width = _check_width(width)
        hashed = self._grid_hash(episode, step, num_senders, num_elements, DITHER_STREAM)
        uniforms = (hashed >> np.uint64(11)).astype(np.float64) * 2.0**-53
        values = ((uniforms - 0.5) * width).astype(np.float32)
        upper = np.nextafter(np.float32(width / 2), np.float32(0))
        return torch.from_numpy(np.minimum(values, upper))

    def permutation(self, episode, step, num_senders: int, num_elements: int, levels: int) -> torch.Tensor:
        """Return a uniform random permutation of the ``levels`` symbols for every (world, sender, element).

        ``perm[n, k, l, m]`` is the encrypted symbol Q(m); each permutation is the argsort of ``levels`` hashed
        uniforms (a stable sort, so ties, of probability about levels²·2**-54, resolve the same everywhere).

        Args:
            episode: (N,) non-negative integers.
            step: (N,) non-negative integers.
            num_senders: K.
            num_elements: L.
            levels: M, the number of symbols (>= 2).

        Returns:
            int64 tensor (N, K, L, M); every last-axis row is a permutation of 0..M-1.

        Example:
            >>> perm = SharedKey(0).permutation(np.array([0]), np.array([0]), 1, 2, 4)
            >>> sorted(perm[0, 0, 0].tolist())
            [0, 1, 2, 3]
        """
        levels = check_int("levels", levels, 2)
        hashed = self._grid_hash(episode, step, num_senders, num_elements, PERMUTATION_STREAM, levels)
        return torch.from_numpy(np.argsort(hashed, axis=-1, kind="stable").astype(np.int64))

    def gumbel(self, episode, step, num_senders: int, num_elements: int, levels: int) -> torch.Tensor:
        """Return standard Gumbel noise for every (world, sender, element, symbol).

        Uses the open-interval uniforms ``(2k+1)·2**-53``, k a 52-bit hash, so ``-log(-log u)`` is always finite.

        Args:
            episode: (N,) non-negative integers.
            step: (N,) non-negative integers.
            num_senders: K.
            num_elements: L.
            levels: M, the number of symbols (>= 2).

        Returns:
            float32 tensor (N, K, L, M).

        Example:
            >>> g = SharedKey(0).gumbel(np.array([0, 1]), np.array([0, 0]), 2, 3, 4)
            >>> tuple(g.shape), bool(torch.isfinite(g).all())
            ((2, 2, 3, 4), True)
        """
        levels = check_int("levels", levels, 2)
        hashed = self._grid_hash(episode, step, num_senders, num_elements, GUMBEL_STREAM, levels)
        open_uniforms = ((hashed >> np.uint64(12)).astype(np.float64) * 2.0 + 1.0) * 2.0**-53
        return torch.from_numpy((-np.log(-np.log(open_uniforms))).astype(np.float32))
