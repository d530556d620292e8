"""Channel noise models over bool bit arrays, vectorised over any leading dimensions.

Every model takes the links ``bits`` shaped ``(*link_shape, B)`` (for the comm wrappers ``link_shape`` is
``(N, K, K-1)``: worlds, receivers, sender slots) and returns a new bool array of the same shape. Each link and each
bit is corrupted independently of every other link; a stateful model (:class:`GilbertElliott`) keeps one state per
link. All randomness comes from the ``np.random.Generator`` passed in, drawn in one call per array where possible.

Models compose in order with :class:`Compose` or the ``|`` operator: ``MessageDrop(0.1) | BitFlip(0.1, 0.05)`` first
loses whole messages, then flips bits of what is left (a lost message is all zeros, so it may then gain flipped ones).

Memoryless models (:class:`BitFlip`, :class:`MessageDrop` and compositions of them) are defined by their flip masks
(:meth:`ChannelNoise.flip_masks`), drawn before seeing the bits; :class:`DrawnAhead` draws them for many calls at
once, which is how both channel faces use every model.
"""

from __future__ import annotations

import functools
import inspect
import itertools
import math
import numbers
import struct

import numpy as np

from wrappers._checks import positive_int, probability

# module constants: CPython 3.11 does not specialise reads of numpy's module attributes (~340 instructions each)
_NDARRAY, _BOOL, _INTP = np.ndarray, np.dtype(np.bool_), np.intp


class DrawThreshold:
    """An exact Bernoulli(p) test from one random 16-bit draw, refined by a uniform draw on the 1-in-65536 ties.

    ``p = (coarse + fine) / 65536`` with ``coarse`` an integer in [0, 65535] and ``fine`` in [0, 1]: an event happens
    when the draw is below ``coarse``, or equals it and a uniform draw is below ``fine``. Two random bytes cost a
    fraction of a float32 draw, and a tie is so rare that small arrays almost never pay for the second draw.

    Args:
        p: the probability, in [0, 1].

    Example:
        >>> DrawThreshold(0.1).coarse, round(DrawThreshold(0.1).fine, 3)
        (6553, 0.6)
        >>> draws = np.array([6552, 6554], dtype=np.uint16)  # a draw of 6553 would be a tie, settled at rate 0.6
        >>> DrawThreshold(0.1).events(draws, np.random.default_rng(0)).tolist()
        [True, False]
    """

    levels = 1 << 16

    def __init__(self, p: float) -> None:
        scaled = self.levels * p
        self.coarse = min(int(scaled), self.levels - 1)
        self.fine = scaled - self.coarse
        self._coarse = np.uint16(self.coarse)

    def events(self, draws: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The events of uint16 ``draws`` (any shape): a new bool array, ties settled by uniform draws from ``rng``."""
        events = draws < self._coarse
        if self.fine:
            ties = np.flatnonzero(draws == self._coarse)
            if ties.size:
                events.reshape(-1)[ties] = rng.random(ties.size) < self.fine
        return events


def uniform_draws(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Independent uniform uint16 draws of ``shape``, four per raw 64-bit word of ``rng``'s bit generator.

    Example:
        >>> uniform_draws((2, 3), np.random.default_rng(0)).shape
        (2, 3)
    """
    size = int(np.prod(shape))
    draws = rng.bit_generator.random_raw(-(-size // 4)).view(np.uint16)
    return (draws if size % 4 == 0 else draws[:size]).reshape(shape)


def uniform_below(bound: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` independent uniform integers in ``[0, bound)`` (``bound`` < 2³²), exactly, from raw 32-bit draws.

    Lemire's multiply-shift: ``(u * bound) >> 32`` of a uniform 32-bit ``u``, redrawing the rare ``u`` whose low
    product falls below ``2**32 mod bound`` (which would make some results more likely than others). The result is
    an ``intp`` array, the index type numpy gathers and scatters fastest with (uint64 indices are several times
    slower).

    Example:
        >>> draws = uniform_below(10, 1000, np.random.default_rng(0))
        >>> int(draws.min()), int(draws.max()), draws.dtype == np.intp
        (0, 9, True)
    """
    # below 2**31 the products fit in int64, so the whole draw stays in the index type
    dtype = np.int64 if bound < 1 << 31 else np.uint64
    low_bits, shift, scale = dtype(0xFFFFFFFF), dtype(32), dtype(bound)
    product = uniform_below_raw(size, rng).astype(dtype) * scale
    threshold = (1 << 32) % bound
    # the low 32 bits, cast, tell whether any draw must be redrawn (rarely: at most bound / 2**32 of them)
    if threshold and (product.astype(np.uint32) < threshold).any():
        biased = np.flatnonzero((product & low_bits) < threshold)
        while biased.size:
            product[biased] = uniform_below_raw(biased.size, rng).astype(dtype) * scale
            biased = biased[(product[biased] & low_bits) < threshold]
    return (product >> shift).astype(np.intp, copy=False)


def uniform_below_raw(size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` uniform 32-bit integers (uint32 views of raw words: the raw material of :func:`uniform_below`)."""
    return rng.bit_generator.random_raw(-(-size // 2)).view(np.uint32)[:size]


SPARSE_LIMIT = 0.25
"""Flip probabilities up to this are drawn as the positions that flip (:func:`poisson_hits`), larger ones densely."""


def poisson_points(size: int, p: float, rng: np.random.Generator, *more: float) -> np.ndarray | list[np.ndarray]:
    """The positions hit by a Poisson number of uniform points over ``size`` entries, such that each entry is hit
    (once or more) independently with probability exactly ``p`` in [0, 1).

    Each entry is missed by a Poisson process of rate ``-log(1 - p)`` per entry with probability ``1 - p``,
    independently of every other entry (Poisson splitting), so the entries may be split into pieces that each get
    their own Poisson count. The pieces are powers of two of at most 2**16 entries (:func:`power_of_two_pieces`),
    so a point within a piece is the low bits of one uniform 16-bit draw, four to a raw 64-bit word: exact, with no
    rejection. At ``p = 0.1`` that is about 0.105 draws of 16 bits per entry instead of a uniform per entry.
    Positions may repeat. With ``more`` probabilities it draws as many independent processes (all counts first,
    then all positions in one draw) and returns their positions in a list.

    Example:
        >>> hits = poisson_points(100_000, 0.1, np.random.default_rng(0))
        >>> round(np.unique(hits).size / 100_000, 2)
        0.1
    """
    draws, bounds = poisson_point_draws(size, (p, *more), 1, rng)
    points = placed_points(draws, bounds, size, 1 + len(more))
    points %= size  # the last piece's positions are placed as indices from the end
    if not more:
        return points
    pieces = len(power_of_two_pieces(size))
    return [points[start:end] for start, end in itertools.pairwise(bounds[::pieces].tolist())]


def poisson_point_draws(
    size: int, probabilities: tuple[float, ...], calls: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The draws of :func:`poisson_points` for every process in ``probabilities`` and ``calls`` arrays of ``size``
    entries at once, not yet placed in their pieces (:func:`placed_points` places them).

    All counts are drawn first, call by call, process by process, piece by piece (the pieces of odd processes in
    reverse, :func:`segment_pieces`), then all points in one draw of 16-bit words, in the same order; for one call
    these are exactly :func:`poisson_points`' draws.

    Returns:
        ``(draws, bounds)``: uint16 draws, and the bounds of their segments (int64): segment ``j`` (``draws[bounds[j] :
        bounds[j + 1]]``) holds the points of piece ``segment_pieces(size, Q)[j % (P * Q)]`` of process
        ``(j // P) % Q`` in call ``j // (P * Q)``, with ``P = len(power_of_two_pieces(size))`` and
        ``Q = len(probabilities)``.

    Example:
        >>> draws, bounds = poisson_point_draws(1000, (0.1, 0.02), 3, np.random.default_rng(0))
        >>> len(bounds), int(bounds[-1]) == draws.size, draws.dtype
        (37, True, dtype('uint16'))
    """
    pieces = power_of_two_pieces(size)
    rates = [-math.log1p(-q) for q in probabilities for _ in pieces]  # per segment, as the pieces below
    means = [rate * pieces[piece][1] for rate, piece in zip(rates, segment_pieces(size, len(probabilities)))]
    bounds = np.zeros(len(means) * calls + 1, np.int64)
    if calls == 1:  # scalar calls: numpy's array form costs more than a few of them
        bounds[1:] = list(itertools.accumulate(int(rng.poisson(mean)) if mean else 0 for mean in means))  # 0: no draw
    else:  # the array form draws as the scalar calls do, one after the other, and nothing for a mean of 0
        np.cumsum(rng.poisson(np.tile(means, calls)), out=bounds[1:])
    total = int(bounds[-1])
    return rng.bit_generator.random_raw(-(-total // 4)).view(np.uint16)[:total], bounds


def placed_points(draws: np.ndarray, bounds: np.ndarray, size: int, processes: int) -> np.ndarray:
    """The points of whole calls of ``processes`` processes of :func:`poisson_point_draws` (its ``draws``, and the
    ``bounds`` of those calls' segments) placed in their pieces of ``[0, size)``: a new ``intp`` array.

    A point of a piece is the low bits of its draw plus the piece's offset. The last piece's points are placed as
    indices from the end instead (``-piece + low bits``, one ``|`` with ``-piece``), which numpy's indexing reads as
    the same entries: ``points % size`` gives the positions in ``[0, size)``.

    Example:
        >>> draws, bounds = poisson_point_draws(81_920, (0.1,), 1, np.random.default_rng(0))
        >>> points = placed_points(draws, bounds, 81_920, 1)
        >>> int(points.min()) >= -16_384, int(points.max()) < 65_536
        (True, True)
    """
    first = int(bounds[0])
    points = draws[first : int(bounds[-1])].astype(np.intp)
    rows, ands, ors = _call_plans(bounds, size, processes)
    for row in rows:
        _place(points[row[0] - first : row[2] - first], row, ands, ors)
    return points


@functools.lru_cache(maxsize=64)
def segment_pieces(size: int, processes: int) -> tuple[int, ...]:
    """The piece of ``[0, size)`` whose points each segment of a call of :func:`poisson_point_draws` holds: each
    process's pieces in order (:func:`power_of_two_pieces`), the odd processes' in reverse, so that the last pieces
    of processes 0 and 1 are neighbours and one operation places both.

    Example:
        >>> segment_pieces(81_920, 2)  # 65,536 + 16,384 bits, two processes
        (0, 1, 1, 0)
    """
    order = tuple(range(len(power_of_two_pieces(size))))
    return tuple(piece for process in range(processes) for piece in (order[::-1] if process % 2 else order))


@functools.lru_cache(maxsize=64)
def _piece_operations(size: int) -> tuple[tuple[int, int], ...]:
    """How :func:`placed_points` places a draw in each piece of ``size``: ``(low_bits, bits)``, ``& low_bits``
    (pieces under 2**16) then ``| bits``, each when nonzero. ``bits`` is the piece's offset (a multiple of a larger
    power of two, so ``|`` adds it), or for the last piece its negative size (its points placed as indices from the
    end). The first 2**16 entries need neither: their draws are their points."""
    operations = []
    for offset, piece_size in power_of_two_pieces(size):
        if offset + piece_size == size:
            operations.append((0, -piece_size))
        else:
            operations.append((piece_size - 1 if piece_size < 1 << 16 else 0, offset))
    return tuple(operations)


@functools.lru_cache(maxsize=64)
def power_of_two_pieces(size: int) -> tuple[tuple[int, int], ...]:
    """``[0, size)`` cut into pieces whose sizes are powers of two of at most 2**16, largest first.

    Returns:
        ``(offset, piece size)`` of each piece: its first entry and its number of entries.

    Example:
        >>> power_of_two_pieces(81_920)  # 1024 worlds, 2 agents, 40 bits
        ((0, 65536), (65536, 16384))
    """
    full, rest = divmod(size, 1 << 16)
    sizes = [1 << 16] * full + [1 << bit for bit in range(15, -1, -1) if rest >> bit & 1]
    return tuple(zip(itertools.accumulate([0, *sizes[:-1]]), sizes)) if sizes else ()


def poisson_hits(mask: np.ndarray, p: float, rng: np.random.Generator) -> None:
    """Set each entry of the flat bool ``mask`` to True independently with probability ``p``, drawing only the hits
    (:func:`poisson_points`); entries already True stay True.

    Example:
        >>> mask = np.zeros(100_000, dtype=bool)
        >>> poisson_hits(mask, 0.1, np.random.default_rng(0))
        >>> round(float(mask.mean()), 2)
        0.1
    """
    mask[poisson_points(mask.size, p, rng)] = True


def _check_bits(bits: np.ndarray) -> None:
    if not isinstance(bits, _NDARRAY) or bits.dtype != _BOOL:
        raise TypeError(f"bits must be a bool numpy array, got {type(bits).__name__} {getattr(bits, 'dtype', '')}")
    if bits.ndim < 1:
        raise ValueError(f"bits must have a trailing bit axis, got shape {bits.shape}")


class ChannelNoise:
    """Base class of the noise models: a callable that corrupts bool link arrays.

    A *memoryless* model corrupts every call independently of earlier calls and of the env, so what it does to a bit
    is fixed by two flip masks drawn without seeing the bits (:meth:`flip_masks`): whether a sent 0 would flip and
    whether a sent 1 would. Such a model implements :meth:`flip_masks` only, and masks for many calls can be drawn
    at once (:class:`DrawnAhead`). Other models (stateful, or reading the env) implement :meth:`_corrupt`; stateful
    ones also override :meth:`reset`. ``requires_distance`` says whether a call needs the link distances.

    Example:
        >>> noise = BitFlip(0.5) | MessageDrop(1.0)
        >>> noise(np.ones((2, 1, 4), dtype=bool), np.random.default_rng(0)).any()
        np.False_
    """

    requires_distance: bool = False
    memoryless: bool = False

    def reset(self, rng: np.random.Generator, link_shape: tuple[int, ...], mask: np.ndarray | None = None) -> None:
        """Start a new episode on the links; stateless models do nothing.

        Args:
            rng: generator for the initial states.
            link_shape: leading shape of the bit arrays that will be passed, e.g. ``(N, K, K-1)``.
            mask: optional bool ``(link_shape[0],)``; when given only the worlds where it is True are restarted.

        Returns:
            None.

        Example:
            >>> BitFlip(0.1).reset(np.random.default_rng(0), (4, 2, 1))
        """

    def __call__(
        self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None = None, *, overwrite: bool = False
    ) -> np.ndarray:
        """Corrupt one message per link.

        Args:
            bits: bool array ``(*link_shape, B)``.
            rng: generator to draw the corruption from.
            distance: ``link_shape`` array of sender-receiver distances (only for distance-dependent models).
            overwrite: whether the result may be written into ``bits`` (a scratch array of the caller's, such as
                the routed copy :func:`wrappers.routing.deliver` makes): a memoryless model then skips a copy.

        Returns:
            Bool array shaped like ``bits``: a new one, or ``bits`` itself when ``overwrite`` allowed it.

        Raises:
            TypeError: if ``bits`` is not a bool numpy array.

        Example:
            >>> BitFlip(1.0)(np.array([True, False]), np.random.default_rng(0)).tolist()
            [False, True]
        """
        _check_bits(bits)
        if self.memoryless:
            if_zero, if_one = self.flip_masks(bits.shape, rng)
            return received_bits(bits, if_zero, if_zero == if_one, out=bits if overwrite else None)
        return self._corrupt(bits, rng, distance)

    def flip_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw the flips of a memoryless model for bit arrays of ``shape``, before seeing the bits.

        Args:
            shape: ``(*link_shape, B)``.
            rng: generator to draw from.

        Returns:
            ``(if_zero, if_one)``: bool arrays of ``shape``; a sent 0 flips where ``if_zero``, a sent 1 where
            ``if_one``. The two may share draws (only one of them applies to any bit).

        Raises:
            NotImplementedError: for a model that is not memoryless.

        Example:
            >>> if_zero, if_one = BitFlip(1.0, 0.0).flip_masks((3,), np.random.default_rng(0))
            >>> if_zero.tolist(), if_one.tolist()
            ([True, True, True], [False, False, False])
        """
        raise NotImplementedError(f"{self!r} is not memoryless: it corrupts through _corrupt, not flip masks")

    def received_once(self, bits: np.ndarray, rng: np.random.Generator, *, overwrite: bool = False) -> np.ndarray:
        """What a memoryless model delivers for ``bits`` with the masks of ``flip_masks((1, *bits.shape), rng)``.

        The same draws in the same order, so the same bits arrive; a model may override it with a cheaper way to the
        same result (:class:`BitFlip` writes only the flipped positions). ``bits`` are not checked; with
        ``overwrite`` the result may be written into them (see :meth:`__call__`).

        Example:
            >>> BitFlip(1.0).received_once(np.array([True, False]), np.random.default_rng(0)).tolist()
            [False, True]
        """
        if_zero, if_one = self.flip_masks((1, *bits.shape), rng)
        return received_bits(bits, if_zero[0], (if_zero == if_one)[0], out=bits if overwrite else None)

    def sparse_block(self, size: int, calls: int, rng: np.random.Generator) -> SparseFlipBlock | None:
        """The flips of ``calls`` calls on ``size`` bits drawn at once as positions, for a model whose flips are rare
        enough to be drawn so; None (the default) for a model that draws masks.

        Example:
            >>> MessageDrop(0.1).sparse_block(81_920, 12, np.random.default_rng(0)) is None
            True
        """
        return None

    def _corrupt(self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None) -> np.ndarray:
        raise NotImplementedError

    def __or__(self, other: ChannelNoise) -> Compose:
        if not isinstance(other, ChannelNoise):
            return NotImplemented
        return Compose(self, other)


def received_bits(
    bits: np.ndarray, if_zero: np.ndarray, informative: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """What arrives for sent ``bits`` under flip masks ``if_zero`` and ``if_one``: ``if_zero ^ (bits & informative)``.

    ``informative = if_zero == if_one`` is True where a sent 0 and a sent 1 arrive differently, so the received bit
    still depends on the sent one. Two operations, where ``np.where`` is several times slower on large arrays;
    ``out`` (which may be ``bits``) receives the result instead of a new array.

    Example:
        >>> bits = np.array([False, True])  # both flip: if_zero = if_one = True, so informative = True
        >>> received_bits(bits, np.array([True, True]), np.array([True, True])).tolist()
        [True, False]
    """
    received = np.bitwise_and(bits, informative, out=out)
    return np.bitwise_xor(received, if_zero, out=received)


class BitFlip(ChannelNoise):
    """Flip every bit independently: 0 becomes 1 with ``p01``, 1 becomes 0 with ``p10``.

    Args:
        p01: probability that a sent 0 is received as 1, in [0, 1].
        p10: probability that a sent 1 is received as 0, in [0, 1]; None means ``p01`` (symmetric flips).

    Raises:
        TypeError, ValueError: for a probability that is not a real number in [0, 1].

    Example:
        >>> BitFlip(0.1, 0.05)
        BitFlip(p01=0.1, p10=0.05)
        >>> BitFlip(0.02)
        BitFlip(p01=0.02, p10=0.02)
    """

    memoryless = True

    spec_name = "bitflip"  # its name in noise specs such as ``bitflip:...`` (the CLI's --noise)

    def __init__(self, p01: float, p10: float | None = None):
        self.p01 = probability("p01", p01)
        self.p10 = self.p01 if p10 is None else probability("p10", p10)
        self._if_zero, self._if_one = DrawThreshold(self.p01), DrawThreshold(self.p10)
        low, high = sorted((self.p01, self.p10))
        self._sparse = high <= SPARSE_LIMIT
        self._rarer = low
        self._extra = 0.0 if low == 1.0 else 1.0 - (1.0 - high) / (1.0 - low)  # either process hits with p = high

    @property
    def symmetric(self) -> bool:
        """Whether both directions flip with the same probability."""
        return self.p01 == self.p10

    @property
    def position_probabilities(self) -> tuple[float, ...]:
        """The probabilities of the processes whose positions the sparse regime draws: the rarer flips, then (when
        asymmetric) the extra flips of the commoner kind, ``1 - (1 - high) / (1 - low)`` (see :class:`SparseFlipBlock`).

        Example:
            >>> [round(p, 4) for p in BitFlip(0.1, 0.05).position_probabilities]
            [0.05, 0.0526]
        """
        return (self._rarer,) if self.symmetric else (self._rarer, self._extra)

    def flip_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw both masks; see :meth:`ChannelNoise.flip_masks`.

        Up to :data:`SPARSE_LIMIT` only the flipped positions are drawn (:func:`poisson_points`): the rarer mask
        first, then the other one as it plus the hits of an independent process at the rate that makes up the
        difference, ``1 - (1 - high) / (1 - low)``, so each mask has its exact probability. Above, one 16-bit draw per
        bit gives both (:class:`DrawThreshold`).
        """
        if not self._sparse:
            draws = uniform_draws(shape, rng)
            if_zero = self._if_zero.events(draws, rng)
            return if_zero, if_zero if self.symmetric else self._if_one.events(draws, rng)
        rarer = np.zeros(shape, dtype=bool)
        if self.symmetric:
            rarer.reshape(-1)[poisson_points(rarer.size, self._rarer, rng)] = True
            return rarer, rarer
        rarer_points, extra_points = poisson_points(rarer.size, self._rarer, rng, self._extra)
        rarer.reshape(-1)[rarer_points] = True
        commoner = rarer.copy()
        commoner.reshape(-1)[extra_points] = True
        return (commoner, rarer) if self.p01 > self.p10 else (rarer, commoner)

    def received_once(self, bits: np.ndarray, rng: np.random.Generator, *, overwrite: bool = False) -> np.ndarray:
        """:meth:`ChannelNoise.received_once`; in the sparse regime it writes only the flipped positions."""
        if not self._sparse:
            return super().received_once(bits, rng, overwrite=overwrite)
        return SparseFlipBlock(self, bits.size, 1, rng).deliver(bits, 0, overwrite=overwrite)  # a block of one call

    def sparse_block(self, size: int, calls: int, rng: np.random.Generator) -> SparseFlipBlock | None:
        """:meth:`ChannelNoise.sparse_block`: in the sparse regime, ``calls`` calls' positions in one draw."""
        return SparseFlipBlock(self, size, calls, rng) if self._sparse else None

    def __repr__(self) -> str:
        return f"BitFlip(p01={self.p01!r}, p10={self.p10!r})"


class SparseFlipBlock:
    """The flipped positions of a sparse :class:`BitFlip` for ``calls`` calls on ``size`` bits, drawn in one go.

    One :func:`poisson_point_draws` draw for all calls: the Poisson counts and the 16-bit draws of a call at N = 1024
    cost a few numpy calls each, which a block shares out. Each call's positions are the model's processes at their
    exact rates, independent of every other call's. The block keeps the 16-bit draws (a quarter of the memory of
    indices) and places a call's points when it delivers the call (:meth:`deliver`, or in place :meth:`flip`), by
    the operations worked out for all its calls at once (:func:`_call_plans`).

    A call's rarer positions flip either kind of bit (at the lower probability); its extra positions (asymmetric
    models only) flip the commoner kind only, so whatever they hit arrives as the other kind: one value scattered,
    nothing gathered. The rarer flips are read before the extra ones are written, so a position both hit arrives
    flipped either way, and a position drawn twice reads the sent bit both times: it flips once.

    Args:
        model: a BitFlip in its sparse regime.
        size: bits per call.
        calls: calls the block serves.
        rng: generator to draw from.

    Example:
        >>> block = SparseFlipBlock(BitFlip(1e-9), 8, 2, np.random.default_rng(0))
        >>> block.deliver(np.array([True, False] * 4), 1).tolist()  # at p = 1e-9 nothing flips
        [True, False, True, False, True, False, True, False]
    """

    def __init__(self, model: BitFlip, size: int, calls: int, rng: np.random.Generator) -> None:
        self.model, self.size, self.calls = model, size, calls
        probabilities = model.position_probabilities
        self._draws, bounds = poisson_point_draws(size, probabilities, calls, rng)
        self._plans, self._ands, self._ors = _call_plans(bounds, size, len(probabilities))
        self._asymmetric = len(probabilities) > 1
        self._extra_arrives_as = not model.p10 > model.p01  # the extra flips turn the commoner kind into the other

    def deliver(self, bits: np.ndarray, call: int, *, overwrite: bool = False) -> np.ndarray:
        """What arrives for the bool array ``bits`` (of ``size`` bits) under call ``call``'s flips.

        With ``overwrite`` the flips are written into ``bits`` itself when a flat view of it writes through (C-ordered
        and writeable); otherwise, and always without it, into a C-ordered copy, which is returned.
        """
        flags = bits.flags
        received = bits if overwrite and flags.c_contiguous and flags.writeable else bits.copy()
        self.flip(received.reshape(-1), call)
        return received

    def flip(self, flat: np.ndarray, call: int) -> None:
        """Deliver the sent bits of the flat, writeable bool array ``flat`` (``size`` of them) in place under call
        ``call``'s flips.

        Example:
            >>> flat = np.zeros(8, dtype=bool)
            >>> SparseFlipBlock(BitFlip(1e-9), 8, 1, np.random.default_rng(0)).flip(flat, 0)
            >>> flat.any()
            np.False_
        """
        # one frame, few objects: after an env step every object touched here is a cache miss
        plan = self._plans[call]
        first, cut, end = plan[0], plan[1], plan[2]
        points = self._draws[first:end].astype(_INTP)
        _place(points, plan, self._ands, self._ors)
        rarer = points[:cut]
        flipped = ~flat[rarer]
        if self._asymmetric:
            flat[points[cut:]] = self._extra_arrives_as
        flat[rarer] = flipped


Operations = tuple[tuple[int, int], ...]
"""``(slot, value)`` per placement operation: the operation applies to the points ``row[slot]:row[slot + 1]`` of a
call's plan ``row`` (:func:`_call_plans`)."""


def _place(points: np.ndarray, plan: list[int], ands: Operations, ors: Operations) -> None:
    """Place a call's ``points`` (its draws as ``intp``) in their pieces in place, by its ``plan`` row and the
    placement operations of :func:`_call_plans`."""
    for slot, low_bits in ands:
        hits = points[plan[slot] : plan[slot + 1]]
        hits &= low_bits
    for slot, bits in ors:
        hits = points[plan[slot] : plan[slot + 1]]
        hits |= bits


def _call_plans(bounds: np.ndarray, size: int, processes: int) -> tuple[list[list[int]], Operations, Operations]:
    """How a :class:`SparseFlipBlock` delivers each call, worked out for the whole block from its draws' ``bounds``
    (:func:`poisson_point_draws`) in a few array operations.

    Returns:
        ``(rows, ands, ors)``: per call the row ``[first, cut, end, ...]``, its draws ``first:end``, the first
        process's points ``:cut`` of them, then the ``start, stop`` (relative to ``first``) of each placement
        operation (:func:`_placement_operations`); and the operations ``& low bits`` and ``| bits``, each as
        ``(slot, value)`` with ``start, stop = row[slot], row[slot + 1]``.
    """
    pieces = len(power_of_two_pieces(size))
    per_call = pieces * processes
    table = bounds.reshape(-1, 1)
    firsts = table[:-1:per_call]
    starts = table[:-1].reshape(-1, per_call) - firsts
    stops = table[1:].reshape(-1, per_call) - firsts
    ands, ors = _placement_operations(size, processes)
    columns = [firsts, stops[:, pieces - 1 : pieces], firsts + stops[:, -1:]]
    slots: list[list[tuple[int, int]]] = [[], []]
    for kind, operations in enumerate((ands, ors)):
        for first_segment, last_segment, value in operations:
            slots[kind].append((len(columns), value))
            columns += [starts[:, first_segment : first_segment + 1], stops[:, last_segment : last_segment + 1]]
    return np.concatenate(columns, axis=1).tolist(), tuple(slots[0]), tuple(slots[1])


@functools.lru_cache(maxsize=64)
def _placement_operations(
    size: int, processes: int
) -> tuple[tuple[tuple[int, int, int], ...], tuple[tuple[int, int, int], ...]]:
    """The placement operations of a call's segments (:func:`poisson_point_draws`, :func:`_piece_operations`):
    ``(ands, ors)``, each operation ``(first segment, last segment, value)``; neighbouring segments with the same
    ``|`` share one operation, as the last pieces of the first two processes do (:func:`segment_pieces`)."""
    operations = _piece_operations(size)
    ands, ors = [], []
    for segment, piece in enumerate(segment_pieces(size, processes)):
        low_bits, bits = operations[piece]
        if low_bits:
            ands.append((segment, segment, low_bits))
        if bits and ors and ors[-1][1] == segment - 1 and ors[-1][2] == bits:
            ors[-1] = (ors[-1][0], segment, bits)
        elif bits:
            ors.append((segment, segment, bits))
    return tuple(ands), tuple(ors)


class MessageDrop(ChannelNoise):
    """Lose the whole message on each link independently with probability ``p``; a lost message arrives as zeros.

    Args:
        p: drop probability in [0, 1].

    Raises:
        TypeError, ValueError: if ``p`` is not a real number in [0, 1].

    Example:
        >>> MessageDrop(1.0)(np.ones((3, 4), dtype=bool), np.random.default_rng(0)).sum()
        np.int64(0)
    """

    memoryless = True

    spec_name = "drop"  # its name in noise specs such as ``drop:...`` (the CLI's --noise)

    def __init__(self, p: float):
        self.p = probability("p", p)

    def flip_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A lost message turns its ones to zeros; see :meth:`ChannelNoise.flip_masks`."""
        lost = rng.random(shape[:-1], dtype=np.float32) < np.float32(self.p)
        return np.zeros(shape, dtype=bool), np.repeat(lost[..., None], shape[-1], axis=-1)

    def __repr__(self) -> str:
        return f"MessageDrop(p={self.p!r})"


class GilbertElliott(ChannelNoise):
    """Burst errors: a two-state (good/bad) Markov chain per link flips bits symmetrically at its state's rate.

    Each call corrupts one message per link with the rate of the link's current state (``flip_good`` or
    ``flip_bad``), then makes one transition: good -> bad with ``p_good_to_bad``, bad -> good with ``p_bad_to_good``.
    :meth:`reset` draws every link's state from the stationary distribution, so the channel is stationary from the
    first message on.

    Args:
        p_good_to_bad: per-message probability of entering the bad state, in [0, 1].
        p_bad_to_good: per-message probability of leaving the bad state, in (0, 1].
        flip_good: bit flip probability in the good state, in [0, 1].
        flip_bad: bit flip probability in the bad state, in [0, 1].

    Raises:
        TypeError, ValueError: for a probability out of range (``p_bad_to_good`` must be positive).

    Example:
        >>> channel = GilbertElliott(0.05, 0.25, flip_good=0.0, flip_bad=0.5)
        >>> channel.stationary_bad, channel.mean_burst_length, channel.stationary_error_rate
        (0.16666666666666669, 4.0, 0.08333333333333334)
        >>> rng = np.random.default_rng(0)
        >>> channel.reset(rng, (8, 2, 1))
        >>> channel(np.zeros((8, 2, 1, 40), dtype=bool), rng).shape
        (8, 2, 1, 40)
    """

    spec_name = "gilbert"  # its name in noise specs such as ``gilbert:...`` (the CLI's --noise)

    def __init__(self, p_good_to_bad: float, p_bad_to_good: float, flip_good: float = 0.0, flip_bad: float = 0.5):
        self.p_good_to_bad = probability("p_good_to_bad", p_good_to_bad)
        self.p_bad_to_good = probability("p_bad_to_good", p_bad_to_good)
        if self.p_bad_to_good == 0.0:
            raise ValueError(f"p_bad_to_good must be positive (the bad state must be left), got {p_bad_to_good!r}")
        self.flip_good = probability("flip_good", flip_good)
        self.flip_bad = probability("flip_bad", flip_bad)
        self._flip_rates = np.array([self.flip_good, self.flip_bad], dtype=np.float32)
        self._leave_rates = np.array([self.p_good_to_bad, self.p_bad_to_good], dtype=np.float32)
        self._bad: np.ndarray | None = None

    @property
    def stationary_bad(self) -> float:
        """Long-run fraction of messages sent in the bad state, ``p_gb / (p_gb + p_bg)``."""
        return self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)

    @property
    def mean_burst_length(self) -> float:
        """Mean number of consecutive messages in the bad state, ``1 / p_bad_to_good``."""
        return 1.0 / self.p_bad_to_good

    @property
    def stationary_error_rate(self) -> float:
        """Long-run bit error rate, ``(1 - pi_bad) * flip_good + pi_bad * flip_bad``."""
        return (1.0 - self.stationary_bad) * self.flip_good + self.stationary_bad * self.flip_bad

    @property
    def bad(self) -> np.ndarray | None:
        """Copy of the per-link state (True = bad) that the next message will see, or None before :meth:`reset`."""
        return None if self._bad is None else self._bad.copy()

    def reset(self, rng: np.random.Generator, link_shape: tuple[int, ...], mask: np.ndarray | None = None) -> None:
        """Draw the state of every link (or of the worlds where ``mask`` is True) from the stationary distribution.

        Args:
            rng: generator for the initial states.
            link_shape: leading shape of the bit arrays, e.g. ``(N, K, K-1)``.
            mask: optional bool ``(link_shape[0],)``; only those worlds are restarted (needs a previous full reset
                with the same ``link_shape``).

        Returns:
            None.

        Raises:
            ValueError: for a bad ``link_shape`` or ``mask``.

        Example:
            >>> channel = GilbertElliott(1.0, 1.0)
            >>> channel.reset(np.random.default_rng(0), (2, 3))
            >>> channel.bad.shape
            (2, 3)
        """
        link_shape = tuple(link_shape)
        if not link_shape or any(not isinstance(n, (int, np.integer)) or n < 0 for n in link_shape):
            raise ValueError(f"link_shape must be a non-empty tuple of non-negative ints, got {link_shape!r}")
        fresh = rng.random(link_shape) < self.stationary_bad
        if mask is None:
            self._bad = fresh
            return
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != link_shape[:1]:
            raise ValueError(f"mask must be a bool array of shape {link_shape[:1]}, got {mask.dtype} {mask.shape}")
        if self._bad is None or self._bad.shape != link_shape:
            raise ValueError(
                f"a masked reset needs a previous full reset with link_shape {link_shape}, "
                f"have {None if self._bad is None else self._bad.shape}"
            )
        world_mask = mask.reshape(mask.shape + (1,) * (len(link_shape) - 1))
        self._bad = np.where(world_mask, fresh, self._bad)

    def _corrupt(self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None) -> np.ndarray:
        if self._bad is None or self._bad.shape != bits.shape[:-1]:
            raise ValueError(
                f"GilbertElliott was reset for links {None if self._bad is None else self._bad.shape}, "
                f"got bits of shape {bits.shape}; call reset(rng, link_shape) first"
            )
        state = self._bad.view(np.uint8)
        flips = rng.random(bits.shape, dtype=np.float32) < self._flip_rates[state][..., None]
        self._bad = self._bad ^ (rng.random(self._bad.shape, dtype=np.float32) < self._leave_rates[state])
        return bits ^ flips

    def __repr__(self) -> str:
        return (
            f"GilbertElliott(p_good_to_bad={self.p_good_to_bad!r}, p_bad_to_good={self.p_bad_to_good!r}, "
            f"flip_good={self.flip_good!r}, flip_bad={self.flip_bad!r})"
        )


class DistanceBitFlip(ChannelNoise):
    """Symmetric bit flips whose rate depends on the sender-receiver distance: a step at ``radius``.

    A link whose distance is at most ``radius`` flips each bit with ``p_near``, a longer one with ``p_far``. The
    distance comes in through ``distance`` (see :func:`wrappers.routing.link_distance`; ``NoisyChannel`` computes it
    from the base env's ``agent_positions()`` with its ``distance_metric``).

    Args:
        p_near: flip probability within ``radius``, in [0, 1].
        p_far: flip probability beyond ``radius``, in [0, 1].
        radius: non-negative distance threshold (inclusive).

    Raises:
        TypeError, ValueError: for probabilities out of [0, 1] or a negative or non-finite ``radius``.

    Example:
        >>> noise = DistanceBitFlip(p_near=0.0, p_far=1.0, radius=2)
        >>> bits = np.zeros((2, 3), dtype=bool)
        >>> noise(bits, np.random.default_rng(0), distance=np.array([1, 5])).astype(int).tolist()
        [[0, 0, 0], [1, 1, 1]]
    """

    requires_distance = True

    spec_name = "distance"  # its name in noise specs such as ``distance:...`` (the CLI's --noise)

    def __init__(self, p_near: float, p_far: float, radius: float):
        self.p_near = probability("p_near", p_near)
        self.p_far = probability("p_far", p_far)
        if isinstance(radius, bool) or not isinstance(radius, numbers.Real):
            raise TypeError(f"radius must be a finite non-negative number, got {radius!r}")
        if not 0 <= radius < np.inf:
            raise ValueError(f"radius must be a finite non-negative number, got {radius!r}")
        self.radius = radius
        self._rates = np.array([self.p_near, self.p_far], dtype=np.float32)

    def _corrupt(self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None) -> np.ndarray:
        if distance is None:
            raise ValueError(f"{self!r} needs the link distances, got distance=None")
        distance = np.asarray(distance)
        if distance.shape != bits.shape[:-1]:
            raise ValueError(f"distance must have the link shape {bits.shape[:-1]}, got {distance.shape}")
        rates = self._rates[(distance > self.radius).view(np.uint8)]
        return bits ^ (rng.random(bits.shape, dtype=np.float32) < rates[..., None])

    def __repr__(self) -> str:
        return f"DistanceBitFlip(p_near={self.p_near!r}, p_far={self.p_far!r}, radius={self.radius!r})"


class Compose(ChannelNoise):
    """Apply several noise models in order; ``a | b`` builds ``Compose(a, b)``. Nested compositions are flattened.

    Args:
        *models: one or more :class:`ChannelNoise`, applied first to last.

    Raises:
        TypeError: if a model is not a ChannelNoise.
        ValueError: if no model is given.

    Example:
        >>> MessageDrop(0.1) | BitFlip(0.1, 0.05)
        Compose(MessageDrop(p=0.1), BitFlip(p01=0.1, p10=0.05))
    """

    def __init__(self, *models: ChannelNoise):
        if not models:
            raise ValueError("Compose needs at least one noise model, got none")
        flat: list[ChannelNoise] = []
        for model in models:
            if not isinstance(model, ChannelNoise):
                raise TypeError(f"Compose takes ChannelNoise models, got {model!r}")
            flat.extend(model.models if isinstance(model, Compose) else (model,))
        self.models = tuple(flat)
        self.requires_distance = any(model.requires_distance for model in self.models)
        self.memoryless = all(model.memoryless for model in self.models)

    def flip_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The masks of the models in order, chained: a bit flipped by one model meets the next one's other mask.

        See :meth:`ChannelNoise.flip_masks`; only for compositions of memoryless models.
        """
        if not self.memoryless:
            return super().flip_masks(shape, rng)
        if_zero, if_one = self.models[0].flip_masks(shape, rng)
        for model in self.models[1:]:
            next_zero, next_one = model.flip_masks(shape, rng)
            differs = next_zero ^ next_one
            # a bit that arrives flipped (as a 1 from a sent 0, or a 0 from a sent 1) meets the next model's other mask
            if_zero = if_zero ^ next_zero ^ (if_zero & differs)
            if_one = if_one ^ next_one ^ (if_one & differs)
        return if_zero, if_one

    def reset(self, rng: np.random.Generator, link_shape: tuple[int, ...], mask: np.ndarray | None = None) -> None:
        """Reset every model in order (see :meth:`ChannelNoise.reset`).

        Args:
            rng: generator for the initial states.
            link_shape: leading shape of the bit arrays.
            mask: optional bool ``(link_shape[0],)`` of worlds to restart.

        Returns:
            None.

        Example:
            >>> Compose(GilbertElliott(0.1, 0.5)).reset(np.random.default_rng(0), (3, 2, 1))
        """
        for model in self.models:
            model.reset(rng, link_shape, mask)

    def _corrupt(self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None) -> np.ndarray:
        for model in self.models:
            bits = model(bits, rng, distance)
        return bits

    def __repr__(self) -> str:
        return f"Compose({', '.join(repr(model) for model in self.models)})"


RECEIVED_OF_CODE = bytes(
    (code >> 1 & 1 if code & 1 == 0 else 1 - (code >> 2 & 1)) if code < 8 else 0 for code in range(256)
)
"""The bit that arrives for each byte ``sent + 2·if_zero + 4·if_one`` (:meth:`DrawnAhead.received_bytes`): a sent 0
arrives as ``if_zero``, a sent 1 as ``1 - if_one``; a ``bytes.translate`` table (codes from 8 up never occur)."""


class DrawnAhead(ChannelNoise):
    """Draw a memoryless model's flips for many calls in one go and hand them out one call at a time.

    A small link array (one PettingZoo step carries 80 bits) costs the same few microseconds to corrupt whatever its
    size: the cost is numpy's per-call overhead. So for a memoryless model the masks of
    ``max(1, block_bits // bits.size)`` calls are drawn at once, as one ``(calls, *bits.shape)`` draw, and each call
    takes the next slice. The draws are the model's own, made in the same order, so the corruption is distributed
    exactly as the model's. Arrays of more than half ``block_bits`` (the batched face's ``N·K·(K-1)·B`` bits) are
    served from a :meth:`ChannelNoise.sparse_block` of :data:`SPARSE_BLOCK_BITS` bits' worth of calls where the
    model draws its flips as positions (:class:`BitFlip` up to :data:`SPARSE_LIMIT`), and otherwise delivered one
    call at a time (:meth:`ChannelNoise.received_once`). A call with bits of another shape or with another generator
    (a reseeded channel) starts a new block. Models that are not memoryless are passed through, one draw per call.
    Both channel faces wrap their model in this with the default ``block_bits``, so they draw alike; the batched
    face serves the calls of a block of positions through :meth:`flip_in_place`, the same flips without the checks.

    Args:
        model: the channel model.
        block_bits: bits of masks drawn per block (at least 1).

    Raises:
        TypeError: if ``model`` is not a ChannelNoise or ``block_bits`` not an int.
        ValueError: if ``block_bits`` is below 1.

    Example:
        >>> noise = DrawnAhead(BitFlip(0.1, 0.05))
        >>> rng = np.random.default_rng(0)
        >>> noise(np.zeros((2, 1, 40), dtype=bool), rng).shape  # draws the masks of 102 such calls
        (2, 1, 40)
        >>> noise.calls_left
        101
        >>> noise(np.zeros((1024, 2, 1, 40), dtype=bool), rng).shape  # the positions of 204 calls of 81,920 bits
        (1024, 2, 1, 40)
        >>> noise.calls_left
        203
    """

    def __init__(self, model: ChannelNoise, block_bits: int = 8192) -> None:
        if not isinstance(model, ChannelNoise):
            raise TypeError(f"DrawnAhead takes a ChannelNoise model, got {model!r}")
        self.model = model
        self.block_bits = positive_int("block_bits", block_bits)
        self.requires_distance = model.requires_distance
        self.memoryless = model.memoryless
        self._shape: tuple[int, ...] | None = None
        self._rng: np.random.Generator | None = None
        self._if_zero = self._informative = np.zeros((0,), dtype=bool)
        self._codes: list[int] | None = None  # each call's flip codes as an int, made when received_bytes reads them
        self._sparse: SparseFlipBlock | None = None  # the block when it holds positions rather than masks
        self._next = self._calls = 0

    @property
    def calls_left(self) -> int:
        """Calls the current block still serves."""
        return self._calls - self._next

    def reset(self, rng: np.random.Generator, link_shape: tuple[int, ...], mask: np.ndarray | None = None) -> None:
        """Reset the model (a memoryless one has nothing to reset, and the block carries on).

        Args:
            rng, link_shape, mask: as for :meth:`ChannelNoise.reset`.

        Returns:
            None.

        Example:
            >>> DrawnAhead(GilbertElliott(0.1, 0.5)).reset(np.random.default_rng(0), (2, 2, 1))
        """
        self.model.reset(rng, link_shape, mask)

    def flip_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The next call's masks from a block of masks; see :meth:`ChannelNoise.flip_masks`."""
        index = self._next_mask_call(tuple(shape), rng)
        if_zero = self._if_zero[index]
        return if_zero, if_zero == self._informative[index]

    def __call__(
        self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None = None, *, overwrite: bool = False
    ) -> np.ndarray:
        """Corrupt one message per link with the next call's flips; see :meth:`ChannelNoise.__call__`."""
        index = self._next
        # the current block serves the call: bits of the shape it was drawn for (checked then) from its generator
        if not (
            index < self._calls
            and rng is self._rng
            and type(bits) is _NDARRAY
            and bits.shape == self._shape
            and bits.dtype is _BOOL
        ):
            if not self.memoryless:
                return super().__call__(bits, rng, distance, overwrite=overwrite)
            _check_bits(bits)
            if index == self._calls or rng is not self._rng or bits.shape != self._shape:
                calls = max(1, SPARSE_BLOCK_BITS // bits.size)
                if bits.size * 2 <= self.block_bits:
                    index = self._draw_masks(bits.shape, rng)
                elif (sparse := self.model.sparse_block(bits.size, calls, rng)) is None:
                    self._start(bits.shape, rng, 0, None)  # a block of one call: the model delivers it with its draws
                    return self.model.received_once(bits, rng, overwrite=overwrite)
                else:
                    index = self._start(bits.shape, rng, sparse.calls, sparse)
        self._next = index + 1
        sparse = self._sparse
        if sparse is None:
            return self._if_zero[index] ^ (bits & self._informative[index])  # received_bits, inlined on this path
        return sparse.deliver(bits, index, overwrite=overwrite)

    def flip_in_place(self, links: np.ndarray, rng: np.random.Generator) -> bool:
        """Corrupt ``links`` in place with the next call's flips when the current block holds positions for calls of
        their size from ``rng``; otherwise change nothing and return False (then :meth:`__call__` serves the call,
        starting a block if it must).

        For a caller whose links are its own C-ordered, writeable bool array (the batched face's routed copy): the
        same flips as ``__call__(links, rng, overwrite=True)``, with a few identity checks in place of its checks. A
        model that draws its flips as positions flips each bit on its own, so such a block serves links of any shape
        of its size. Links that are not a C-ordered bool ndarray get False, so nothing written into a copy is lost.

        Example:
            >>> noise, rng = DrawnAhead(BitFlip(0.1)), np.random.default_rng(0)
            >>> links = np.zeros((1024, 2, 1, 40), dtype=bool)
            >>> noise.flip_in_place(links, rng), noise(links, rng, overwrite=True) is links
            (False, True)
            >>> noise.flip_in_place(links.reshape(1024, 80), rng), noise.calls_left
            (True, 202)
        """
        index, sparse = self._next, self._sparse
        if (
            sparse is None
            or index == self._calls
            or rng is not self._rng
            or type(links) is not _NDARRAY
            or links.dtype is not _BOOL
            or links.size != sparse.size
            or not links.flags.c_contiguous  # else a flat view would be a copy, and the flips would be lost
        ):
            return False
        self._next = index + 1
        sparse.flip(links.reshape(-1), index)
        return True

    def received_bytes(
        self, sent: bytes, shape: tuple[int, ...], rng: np.random.Generator, sent_int: int | None = None
    ) -> bytes:
        """:meth:`__call__` on bytes: what arrives for the bits whose C-ordered bytes are ``sent``, as bytes.

        ``sent`` holds one byte, 0 or 1, per bit of a bool array of ``shape`` (the caller checks both); ``sent_int``,
        when the caller has it, is ``int.from_bytes(sent, "little")``. The result is the bytes of what ``__call__``
        returns for that array from the same draws, so the two may be mixed from call to call.

        On one world's links (80 bits) numpy's per-call cost is most of a call, so a block of masks serves each call
        as one integer of flip codes, a byte ``2·if_zero + 4·if_one`` per bit (:meth:`_flip_codes`). Added to the
        sent bytes read as an integer, it makes every byte ``sent + 2·if_zero + 4·if_one`` (below 8, so no byte
        carries into the next), which one ``translate`` (:data:`RECEIVED_OF_CODE`) turns into the bit that arrives.
        A call that a block of masks does not serve (a model that is not memoryless, bits of more than half
        ``block_bits``, or any call while a block of positions is current) goes through ``__call__``.

        Example:
            >>> noise, rng = DrawnAhead(BitFlip(1.0, 0.0)), np.random.default_rng(0)
            >>> list(noise.received_bytes(bytes([0, 1, 1]), (1, 1, 3), rng))  # every 0 flips, no 1 does
            [1, 1, 1]
        """
        size, codes, index = len(sent), self._codes, self._next
        # codes exist only for a current block of masks (of this model, memoryless, for bits this small)
        same_shape = shape is self._shape or shape == self._shape  # a caller passes one shape object: ``is`` settles it
        if codes is None or index == self._calls or rng is not self._rng or not same_shape:
            if self._sparse is not None or not self.memoryless or size * 2 > self.block_bits:
                return self(np.frombuffer(sent, np.bool_).reshape(shape), rng).tobytes()
            index = self._next_mask_call(shape, rng)
            codes = self._codes
            if codes is None:  # the block's first call on bytes
                codes = self._codes = self._flip_codes(size)
        else:
            self._next = index + 1
        if sent_int is None:
            sent_int = int.from_bytes(sent, "little")
        return (sent_int + codes[index]).to_bytes(size, "little").translate(RECEIVED_OF_CODE)

    def _flip_codes(self, size: int) -> list[int]:
        """Each call's flip codes in the current block of masks, ``2·if_zero + 4·if_one`` per bit, as one
        little-endian integer of ``size`` bytes per call, made once per block."""
        if_zero = self._if_zero.reshape(self._calls, size)
        if_one = if_zero == self._informative.reshape(self._calls, size)  # informative: if_zero == if_one
        data = (if_zero.view(np.uint8) * np.uint8(2) + if_one.view(np.uint8) * np.uint8(4)).tobytes()
        from_bytes = int.from_bytes  # struct cuts the calls' bytes apart in C, cheaper than slicing them in Python
        return [from_bytes(call, "little") for (call,) in struct.iter_unpack(f"{size}s", data)]

    def _next_mask_call(self, shape: tuple[int, ...], rng: np.random.Generator) -> int:
        """The index of the next call in the current block of masks, after drawing a new block if that one is used
        up, was drawn for another shape or generator, or is a block of positions."""
        index = self._next
        if index == self._calls or rng is not self._rng or shape != self._shape or self._sparse is not None:
            index = self._draw_masks(shape, rng)
        self._next = index + 1
        return index

    def _draw_masks(self, shape: tuple[int, ...], rng: np.random.Generator) -> int:
        """Draw the masks of a new block of calls on bits of ``shape``; returns the first call's index, 0."""
        calls = max(1, self.block_bits // max(1, int(np.prod(shape))))
        if_zero, if_one = self.model.flip_masks((calls, *shape), rng)
        self._if_zero, self._informative = if_zero, if_zero == if_one
        return self._start(shape, rng, calls, None)

    def _start(
        self, shape: tuple[int, ...], rng: np.random.Generator, calls: int, sparse: SparseFlipBlock | None
    ) -> int:
        """Make a new block current: ``calls`` calls on bits of ``shape`` from ``rng``; returns its first index, 0."""
        self._shape, self._rng, self._calls, self._next, self._sparse = shape, rng, calls, 0, sparse
        self._codes = None
        if sparse is not None:
            self._if_zero = self._informative = np.zeros((0,), dtype=bool)  # let the last block of masks go
        return 0

    def _corrupt(self, bits: np.ndarray, rng: np.random.Generator, distance: np.ndarray | None) -> np.ndarray:
        return self.model(bits, rng, distance)

    def __repr__(self) -> str:
        return f"DrawnAhead({self.model!r}, block_bits={self.block_bits})"


SPARSE_BLOCK_BITS = 1 << 24
"""Bits' worth of calls whose flip positions :class:`DrawnAhead` draws at once for arrays over half its
``block_bits``: 204 calls of the batched face's 81,920 bits at N = 1024 (a block of ~3.5 MB of 16-bit draws at
p = 0.1), 12 calls at N = 16384, one call for arrays of more than 2**24. Measured on the noisy batched face at
N = 1024: blocks of 2**24 bits ran 0.015 of the plain env's rate faster than blocks of 2**22 or 2**25."""


__all__ = [
    "NOISE_MODELS",
    "RECEIVED_OF_CODE",
    "BitFlip",
    "ChannelNoise",
    "Compose",
    "DistanceBitFlip",
    "DrawnAhead",
    "GilbertElliott",
    "MessageDrop",
    "SparseFlipBlock",
    "config_fields",
    "placed_points",
    "poisson_hits",
    "poisson_point_draws",
    "poisson_points",
    "received_bits",
    "uniform_below",
    "uniform_draws",
]


NOISE_MODELS: tuple[type[ChannelNoise], ...] = (BitFlip, MessageDrop, GilbertElliott, DistanceBitFlip)
_BY_NAME = {model.__name__: model for model in NOISE_MODELS}


def config_fields(model: type[ChannelNoise]) -> tuple[str, ...]:
    """A model's config fields: its constructor's parameters, which it keeps as attributes of the same names (the
    one place the fields are declared; configs, checkpoints and the CLI's noise specs all read them from here).

    Example:
        >>> config_fields(GilbertElliott)
        ('p_good_to_bad', 'p_bad_to_good', 'flip_good', 'flip_bad')
    """
    return tuple(inspect.signature(model.__init__).parameters)[1:]


def noise_to_config(noise: ChannelNoise | None) -> dict | None:
    """Describe a noise model with plain values (for checkpoints that load with ``weights_only=True``).

    Args:
        noise: a model of this module, a :class:`Compose` of them, or None.

    Example:
        >>> noise_to_config(MessageDrop(0.1) | BitFlip(0.1, 0.05))
        {'type': 'Compose', 'models': [{'type': 'MessageDrop', 'p': 0.1}, {'type': 'BitFlip', 'p01': 0.1, 'p10': 0.05}]}
    """
    if noise is None:
        return None
    if isinstance(noise, Compose):
        return {"type": "Compose", "models": [noise_to_config(model) for model in noise.models]}
    name = type(noise).__name__
    if _BY_NAME.get(name) is not type(noise):
        raise TypeError(f"cannot describe noise model {noise!r}; known models are {sorted(_BY_NAME)}")
    return {"type": name, **{field: getattr(noise, field) for field in config_fields(type(noise))}}


def noise_from_config(config: dict | None) -> ChannelNoise | None:
    """Rebuild a noise model from :func:`noise_to_config`'s description.

    Example:
        >>> noise_from_config({"type": "BitFlip", "p01": 0.1, "p10": 0.05})
        BitFlip(p01=0.1, p10=0.05)
    """
    if config is None:
        return None
    if not isinstance(config, dict) or "type" not in config:
        raise ValueError(f"a noise config is a dict with a 'type', got {config!r}")
    fields = {key: value for key, value in config.items() if key != "type"}
    if config["type"] == "Compose":
        return Compose(*(noise_from_config(model) for model in fields["models"]))
    if config["type"] not in _BY_NAME:
        raise ValueError(f"unknown noise type {config['type']!r}; expected one of {sorted(_BY_NAME)} or Compose")
    return _BY_NAME[config["type"]](**fields)
