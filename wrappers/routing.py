"""Array functions that carry messages from senders to receivers.

Shapes, with ``K`` agents and ``B`` bits per message, over any leading (batch) dimensions:

- sent messages ``(..., K, B)``: row ``i`` is what agent ``i`` sends;
- links ``(..., K, K-1, B)``: receiver-major; ``[..., j, s, :]`` is what receiver ``j`` gets from its ``s``-th sender,
  the senders of ``j`` being the agents in order with ``j`` skipped (:func:`sender_index`);
- delivered ``(..., K, (K-1)*B)``: the links of each receiver laid end to end, sender-major, as observations carry them.

One implementation of the channel serves both faces: the batched face calls :func:`deliver` (route, then
:func:`corrupt_links`), and the PettingZoo faces (:mod:`wrappers.comm`), which get one message per agent, route while
stacking them (:func:`stack_on_links`, or :func:`join_on_links` on their bytes: the same sender order) and then pass
the links through the noise (:func:`corrupt_links`, or on the links' bytes
:meth:`wrappers.noise.DrawnAhead.received_bytes`, from the same draws). Both faces draw the noise from the generator
:func:`channel_generator` derives from the reset seed, so they deliver the same bits for the same seed.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from wrappers._checks import check_choice, check_seed, positive_int

if TYPE_CHECKING:
    from wrappers.noise import ChannelNoise

DISTANCE_METRICS = ("manhattan", "chebyshev")
NOISE_SEED_STREAM = 0x636F6D6D  # mixed with the reset seed so the channel's draws differ from the env's


def channel_generator(seed: int | None, current: np.random.Generator | None = None) -> np.random.Generator:
    """The generator a channel draws its noise from after ``reset(seed)``: the one derivation both faces use.

    A seed gives a fresh generator seeded by ``(seed, NOISE_SEED_STREAM)``, so the channel's draws are independent of
    the env's (which the same seed seeds); ``seed=None`` continues ``current``, or, at a first reset, starts from
    fresh OS entropy. Its bit generator is SFC64, whose raw words (the noise draws nothing else) cost about 28% less
    than PCG64's: 2.0 against 2.7 ns a word on the machine this was measured on.

    Args:
        seed: None or an int in [0, 2**64 - 1] (checked by :func:`wrappers._checks.check_seed`).
        current: the channel's generator so far, or None before its first reset.

    Returns:
        ``current`` when ``seed`` is None and ``current`` exists, else a new ``np.random.Generator``.

    Raises:
        TypeError, ValueError: for a seed that is not None or an int in range.

    Example:
        >>> a, b = channel_generator(3), channel_generator(3)
        >>> bool(a.integers(1 << 30) == b.integers(1 << 30)), channel_generator(None, a) is a
        (True, True)
        >>> type(a.bit_generator).__name__
        'SFC64'
    """
    seed = check_seed("seed", seed)
    if seed is None and current is not None:
        return current
    seeds = np.random.SeedSequence() if seed is None else np.random.SeedSequence([seed, NOISE_SEED_STREAM])
    return np.random.Generator(np.random.SFC64(seeds))


def check_distance_metric(metric: object) -> str:
    """``metric`` if it is one of :data:`DISTANCE_METRICS` (TypeError / ValueError naming ``distance_metric``)."""
    return check_choice("distance_metric", metric, DISTANCE_METRICS)


@functools.lru_cache(maxsize=64)
def _sender_index(num_agents: int) -> np.ndarray:
    slots = np.arange(num_agents - 1)
    receivers = np.arange(num_agents)[:, None]
    index = slots[None, :] + (slots[None, :] >= receivers)
    index.setflags(write=False)
    return index


@functools.lru_cache(maxsize=64)
def _flat_sender_index(num_agents: int) -> np.ndarray:
    return _sender_index(num_agents).reshape(-1)


@functools.lru_cache(maxsize=64)
def _link_senders(num_agents: int) -> tuple[int, ...]:
    return tuple(_flat_sender_index(num_agents).tolist())


def link_order(num_agents: int) -> operator.itemgetter:
    """The getter that lays ``num_agents`` (at least 2) per-sender items out on the links, receiver-major.

    Example:
        >>> link_order(3)(["a", "b", "c"])  # receiver 0 gets agents 1 and 2, and so on
        ('b', 'c', 'a', 'c', 'a', 'b')
    """
    if type(num_agents) is not int or num_agents < 2:
        raise ValueError(f"link_order needs at least 2 agents, got {num_agents!r}")
    return operator.itemgetter(*_link_senders(num_agents))


@functools.lru_cache(maxsize=64)
def _first_links(num_agents: int) -> np.ndarray:
    """For each agent, the first link (receiver-major) that carries its message."""
    return np.array([_link_senders(num_agents).index(agent) for agent in range(num_agents)])


def _routed(bits: np.ndarray) -> np.ndarray:
    """``bits`` (..., K, B) copied onto every link, receiver-major: (..., K*(K-1), B)."""
    return bits.take(_flat_sender_index(bits.shape[-2]), axis=-2)


def sender_index(num_agents: int) -> np.ndarray:
    """Which agent sends on each slot of each receiver.

    Args:
        num_agents: number of agents ``K`` (at least 1).

    Returns:
        Read-only int array ``(K, K-1)``; row ``j`` lists the agents ``0..K-1`` in order with ``j`` skipped.

    Raises:
        TypeError: if ``num_agents`` is not an integer.
        ValueError: if ``num_agents`` is below 1.

    Example:
        >>> sender_index(3)
        array([[1, 2],
               [0, 2],
               [0, 1]])
    """
    return _sender_index(positive_int("num_agents", num_agents))


def _require_agent_axis(array: np.ndarray, name: str, trailing: int) -> None:
    if array.ndim < trailing:
        raise ValueError(f"{name} must have at least {trailing} dimensions, got shape {array.shape}")


def route(bits: np.ndarray) -> np.ndarray:
    """Copy every sender's message onto the link to each other agent.

    Args:
        bits: array ``(..., K, B)``, row ``i`` the message of agent ``i`` (any dtype; bool for the noise models).

    Returns:
        New array ``(..., K, K-1, B)``: ``out[..., j, s, :] = bits[..., sender_index(K)[j, s], :]``.

    Raises:
        ValueError: if ``bits`` has fewer than 2 dimensions.

    Example:
        >>> sent = np.array([[1, 1], [0, 1], [0, 0]], dtype=bool)
        >>> route(sent)[0].astype(int).tolist()  # what agent 0 receives from agents 1 and 2
        [[0, 1], [0, 0]]
    """
    bits = np.asarray(bits)
    _require_agent_axis(bits, "bits", 2)
    num_agents = bits.shape[-2]
    return _routed(bits).reshape(*bits.shape[:-2], num_agents, num_agents - 1, bits.shape[-1])


def stack_on_links(messages: Sequence[Any]) -> np.ndarray:
    """Stack the K agents' separate messages straight onto the links: :func:`route` and stacking in one ``np.array``.

    Args:
        messages: K (at least 2) messages of B bits each, agent ``i``'s at position ``i`` (arrays or sequences).

    Returns:
        ``np.array`` of the messages in link order, shaped ``(K*(K-1), B)`` for well-formed input: row
        ``j*(K-1) + s`` is the message of ``sender_index(K)[j, s]``, as in ``route(np.array(messages))``. The dtype is
        what ``np.array`` makes of the messages, and the shape is not checked: the caller validates both.

    Raises:
        ValueError: if fewer than two messages are given.

    Example:
        >>> stack_on_links([[1, 1], [0, 1], [0, 0]]).tolist()  # receiver 0 gets agents 1 and 2, and so on
        [[0, 1], [0, 0], [1, 1], [0, 0], [1, 1], [0, 1]]
    """
    if len(messages) < 2:
        raise ValueError(f"stack_on_links needs the messages of at least 2 agents, got {len(messages)}")
    return np.array(link_order(len(messages))(messages))


def join_on_links(messages: Sequence[bytes]) -> bytes:
    """:func:`stack_on_links` for the messages' bytes: the bytes of the links, each message's bytes on its links.

    Args:
        messages: K (at least 2) messages of equal length, agent ``i``'s at position ``i`` (e.g. the ``tobytes()`` of
            1-byte numpy arrays, one byte per bit).

    Returns:
        The messages laid end to end in link order, as :func:`stack_on_links` stacks them: the C-ordered bytes of
        the ``(K, K-1, B)`` links. Lengths are not checked: the caller validates them.

    Raises:
        ValueError: if fewer than two messages are given.

    Example:
        >>> join_on_links([b"a", b"b", b"c"])  # receiver 0 gets agents 1 and 2, and so on
        b'bcacab'
    """
    if len(messages) < 2:
        raise ValueError(f"join_on_links needs the messages of at least 2 agents, got {len(messages)}")
    return b"".join(link_order(len(messages))(messages))


def unroute(links: np.ndarray) -> np.ndarray:
    """Recover each sender's message from noise-free links: the inverse of :func:`route` (for K >= 2).

    Args:
        links: array ``(..., K, K-1, B)`` as :func:`route` returns it.

    Returns:
        New array ``(..., K, B)``: agent ``i``'s message, read from the first link that carries it.

    Raises:
        ValueError: if ``links`` is not shaped ``(..., K, K-1, B)`` with K >= 2.

    Example:
        >>> sent = np.arange(6).reshape(3, 2)
        >>> unroute(route(sent)).tolist()
        [[0, 1], [2, 3], [4, 5]]
    """
    links = np.asarray(links)
    _require_agent_axis(links, "links", 3)
    *leading, num_agents, slots, bits = links.shape
    if num_agents < 2 or slots != num_agents - 1:
        raise ValueError(f"links must be shaped (..., K, K-1, B) with K >= 2, got {links.shape}")
    flat = links.reshape(*leading, num_agents * slots, bits)
    return flat.take(_first_links(num_agents), axis=-2)


def flatten_links(links: np.ndarray) -> np.ndarray:
    """Lay each receiver's links end to end, sender-major.

    Args:
        links: array ``(..., K, K-1, B)`` as returned by :func:`route`.

    Returns:
        Array ``(..., K, (K-1)*B)`` (a view when possible); bits ``s*B:(s+1)*B`` of row ``j`` come from the
        ``s``-th sender of ``j``.

    Raises:
        ValueError: if ``links`` has fewer than 3 dimensions.

    Example:
        >>> flatten_links(np.arange(12).reshape(3, 2, 2))[0].tolist()
        [0, 1, 2, 3]
    """
    links = np.asarray(links)
    _require_agent_axis(links, "links", 3)
    return links.reshape(*links.shape[:-2], links.shape[-2] * links.shape[-1])


def unflatten_links(delivered: np.ndarray, message_bits: int) -> np.ndarray:
    """Invert :func:`flatten_links`.

    Args:
        delivered: array ``(..., K, (K-1)*B)``.
        message_bits: bits per message ``B`` (at least 1).

    Returns:
        Array ``(..., K, K-1, B)`` (a view when possible).

    Raises:
        TypeError: if ``message_bits`` is not an int.
        ValueError: if the last axis is not a multiple of ``message_bits`` or ``message_bits`` is below 1.

    Example:
        >>> unflatten_links(np.arange(8).reshape(2, 4), 2).shape
        (2, 2, 2)
    """
    delivered = np.asarray(delivered)
    _require_agent_axis(delivered, "delivered", 2)
    message_bits = positive_int("message_bits", message_bits)
    if delivered.shape[-1] % message_bits:
        raise ValueError(
            f"message_bits must be a positive divisor of the last axis {delivered.shape[-1]}, got {message_bits!r}"
        )
    return delivered.reshape(*delivered.shape[:-1], delivered.shape[-1] // message_bits, message_bits)


def link_distance(positions: np.ndarray, metric: str = "manhattan") -> np.ndarray:
    """Distance between the two ends of every link.

    Args:
        positions: array ``(..., K, 2)`` of agent coordinates (e.g. grid ``(row, col)``).
        metric: ``"manhattan"`` (L1) or ``"chebyshev"`` (L-infinity).

    Returns:
        Array ``(..., K, K-1)``: ``out[..., j, s]`` is the distance from receiver ``j`` to its ``s``-th sender,
        in the dtype of ``positions``' differences.

    Raises:
        ValueError: for an unknown ``metric`` or ``positions`` not shaped ``(..., K, 2)``.

    Example:
        >>> link_distance(np.array([[0, 0], [2, 1], [1, 1]])).tolist()
        [[3, 2], [3, 1], [2, 1]]
        >>> link_distance(np.array([[0, 0], [2, 1]]), metric="chebyshev").tolist()
        [[2], [2]]
    """
    check_choice("metric", metric, DISTANCE_METRICS)
    positions = np.asarray(positions)
    if positions.ndim < 2 or positions.shape[-1] != 2:
        raise ValueError(f"positions must be shaped (..., K, 2), got shape {positions.shape}")
    gaps = np.abs(positions[..., :, None, :] - route(positions))
    return gaps.sum(axis=-1) if metric == "manhattan" else gaps.max(axis=-1)


def deliver(
    sent: np.ndarray,
    noise: ChannelNoise | None = None,
    rng: np.random.Generator | None = None,
    distance: np.ndarray | None = None,
    sender_active: np.ndarray | None = None,
) -> np.ndarray:
    """Route the sent messages, pass every link through the noise, and flatten them for the observations.

    Args:
        sent: bool array ``(N, K, B)`` (any leading dims), the message of each agent of each world.
        noise: a :class:`wrappers.noise.ChannelNoise` applied to the links ``(N, K, K-1, B)``, or None for a
            noise-free channel. A stateful model must have been reset with ``link_shape == (N, K, K-1)``.
        rng: generator the noise draws from (required when ``noise`` is given).
        distance: ``(N, K, K-1)`` link distances for distance-dependent noise (see :func:`link_distance`).
        sender_active: optional bool ``(N, K)``; links from an inactive sender carry zeros (applied after the noise).

    Returns:
        Bool array ``(N, K, (K-1)*B)``: row ``j`` is what agent ``j`` receives, sender-major.

    Raises:
        TypeError: if ``sent`` is not a bool array, or ``noise`` is given without a generator.
        ValueError: if ``sender_active`` does not match ``sent``'s leading shape.

    Example:
        >>> sent = np.array([[[1, 0, 1], [0, 1, 1]]], dtype=bool)  # one world, two agents, 3 bits
        >>> deliver(sent).astype(int).tolist()
        [[[0, 1, 1], [1, 0, 1]]]
    """
    if not isinstance(sent, np.ndarray) or sent.dtype != np.bool_:
        raise TypeError(f"sent must be a bool numpy array, got {type(sent).__name__} {getattr(sent, 'dtype', '')}")
    *leading, num_agents, bits = sent.shape
    links = _routed(sent).reshape(*leading, num_agents, num_agents - 1, bits)
    if noise is not None or sender_active is not None:  # the routed copy is ours to overwrite
        links = corrupt_links(links, noise, rng, distance, sender_active, overwrite=True)
    return links.reshape(*leading, num_agents, (num_agents - 1) * bits)


def corrupt(
    delivered: np.ndarray,
    message_bits: int,
    noise: ChannelNoise | None,
    rng: np.random.Generator | None,
    distance: np.ndarray | None = None,
    sender_active: np.ndarray | None = None,
    *,
    overwrite: bool = False,
) -> np.ndarray:
    """The second half of :func:`deliver`: pass noise-free deliveries through the noise and silence inactive senders.

    Args:
        delivered: bool ``(N, K, (K-1)*B)``, what :func:`deliver` returns without noise.
        message_bits: B.
        noise, rng, distance, sender_active: as for :func:`deliver`.
        overwrite: whether the result may be written into ``delivered`` (as :func:`deliver` does with its own copy).

    Returns:
        A bool array shaped like ``delivered``: a new one unless ``overwrite``.

    Example:
        >>> from wrappers.noise import BitFlip
        >>> clean = deliver(np.array([[1, 0], [0, 0]], dtype=bool))
        >>> corrupt(clean, 2, BitFlip(1.0), np.random.default_rng(0)).astype(int).tolist()
        [[1, 1], [0, 1]]
    """
    links = unflatten_links(delivered, message_bits)
    return corrupt_links(links, noise, rng, distance, sender_active, overwrite=overwrite).reshape(delivered.shape)


def corrupt_links(
    links: np.ndarray,
    noise: ChannelNoise | None,
    rng: np.random.Generator | None,
    distance: np.ndarray | None = None,
    sender_active: np.ndarray | None = None,
    *,
    overwrite: bool = False,
) -> np.ndarray:
    """:func:`corrupt` on links: pass noise-free links through the noise, then silence the inactive senders' links.

    Args:
        links: bool ``(N, K, K-1, B)`` (any leading dims), as :func:`route` returns them.
        noise, rng, distance, sender_active: as for :func:`deliver`.
        overwrite: whether the result may be written into ``links`` (a copy the caller made for it), which saves a
            copy of every bit.

    Returns:
        A bool array shaped like ``links``, what every receiver gets on every link: a new one unless ``overwrite``.

    Raises:
        TypeError: if ``noise`` is given without a generator.
        ValueError: if ``sender_active`` is not shaped ``(N, K)``.

    Example:
        >>> from wrappers.noise import BitFlip
        >>> links = route(np.array([[1, 0], [0, 0]], dtype=bool))
        >>> corrupt_links(links, BitFlip(1.0), np.random.default_rng(0), sender_active=[True, False]).tolist()
        [[[False, False]], [[False, True]]]
    """
    if noise is None:
        received = links if overwrite else links.copy()
    else:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator when noise is given, got {rng!r}")
        received = noise(links, rng, distance, overwrite=overwrite)
    if sender_active is not None:
        sender_active = np.asarray(sender_active, dtype=bool)
        if sender_active.shape != links.shape[:-2]:
            raise ValueError(f"sender_active must have shape {links.shape[:-2]}, got {sender_active.shape}")
        if np.count_nonzero(sender_active) < sender_active.size:  # nothing to silence when every sender acted
            received &= route(sender_active[..., None])
    return received
