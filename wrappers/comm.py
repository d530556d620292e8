"""The PettingZoo face of the message channel: :class:`CommChannel`, noise-free or through a noise model.

``CommChannel(env, message_bits, noise=None, ...)`` takes the same channel arguments as the batched face
:class:`wrappers.VectorCommChannel`. :class:`NoisyChannel` is a thin alias kept for older code:
``NoisyChannel(CommChannel(env, bits), noise)`` builds ``CommChannel(env, bits, noise=noise)``.

It works on any ``ParallelEnv`` whose agents share one observation space and one action space. Timing: what agent
``i`` sends at step ``t`` is in the observations that step ``t`` returns, so receivers act on it at ``t+1``; after
``reset`` every received message is zeros. A sender that did not act in a step (it has left ``env.agents``) fills
its slots with zeros. Routing and noise go through :mod:`wrappers.routing` (:func:`~wrappers.routing.link_order`
or :func:`~wrappers.routing.stack_on_links`, then :func:`~wrappers.routing.corrupt_links` or, on the links' bytes,
:meth:`wrappers.noise.DrawnAhead.received_bytes`), the routing and draws the batched face's
:func:`~wrappers.routing.deliver` uses too, and the noise generator is derived from the reset seed by
:func:`~wrappers.routing.channel_generator`, as there.

Distance protocol: a noise model with ``requires_distance`` (e.g. :class:`wrappers.noise.DistanceBitFlip`) needs the
base env (``env.unwrapped``) to provide ``agent_positions() -> Mapping[agent, (row, col)]`` giving, after each step,
the position of every agent that acted in the step or receives its observation.

Example (the other examples in this module refer to ``env`` and ``Pair`` from here):
    >>> from gymnasium.spaces import Box, Discrete
    >>> class Pair(ParallelEnv):
    ...     metadata = {"name": "pair"}
    ...     possible_agents = ["agent_0", "agent_1"]
    ...     def observation_space(self, agent): return Box(0.0, 1.0, (1,))
    ...     def action_space(self, agent): return Discrete(2)
    ...     def reset(self, seed=None, options=None):
    ...         self.agents = list(self.possible_agents)
    ...         return {a: np.zeros(1, np.float32) for a in self.agents}, {a: {} for a in self.agents}
    ...     def step(self, actions):
    ...         obs, infos = {a: np.ones(1, np.float32) for a in self.agents}, {a: {} for a in self.agents}
    ...         no = dict.fromkeys(self.agents, False)
    ...         return obs, dict.fromkeys(self.agents, 0.0), no, dict(no), infos
    >>> env = CommChannel(Pair(), message_bits=3)
    >>> obs, infos = env.reset(seed=0)
    >>> obs["agent_1"]["messages"]
    array([0, 0, 0], dtype=int8)
    >>> obs, rewards, terminations, truncations, infos = env.step(
    ...     {"agent_0": {"action": 1, "message": [1, 0, 1]}, "agent_1": {"action": 0, "message": [0, 0, 1]}})
    >>> obs["agent_1"]["messages"], obs["agent_0"]["messages"]
    (array([1, 0, 1], dtype=int8), array([0, 0, 1], dtype=int8))
    >>> from wrappers.noise import BitFlip
    >>> noisy = CommChannel(Pair(), message_bits=3, noise=BitFlip(1.0))
    >>> _ = noisy.reset(seed=0)
    >>> obs, _, _, _, infos = noisy.step({a: {"action": 0, "message": [1, 0, 1]} for a in noisy.agents})
    >>> obs["agent_0"]["messages"], noisy.last_corrupted_bits
    (array([0, 1, 0], dtype=int8), array([3, 3]))
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from wrappers._checks import check_bool, check_choice, check_seed, positive_int
from wrappers.noise import ChannelNoise, DrawnAhead
from wrappers.routing import (
    channel_generator,
    check_distance_metric,
    corrupt_links,
    link_distance,
    link_order,
    route,
    stack_on_links,
    unroute,
)

__all__ = [
    "ACTION_KEYS",
    "BLOCK_BITS",
    "MESSAGE_SPACES",
    "CommChannel",
    "NoisyChannel",
    "bit_space",
    "channel_noise",
    "check_noise",
]

ACTION_KEYS = ("action", "message")
MESSAGE_SPACES = ("multibinary", "multidiscrete")
_ACTION_KEY_SET = frozenset(ACTION_KEYS)
_ZERO_ONE_BYTES = b"\x00\x01"
_BYTE_BIT_DTYPES = frozenset(map(np.dtype, "?bB"))  # dtypes whose arrays hold one byte per bit, joined as they are
_NDARRAY = np.ndarray  # CPython 3.11 does not specialise reads of numpy's module attributes: ~340 instructions each
STRIP_BACKGROUND = 128
BLOCK_BITS = 1 << 16
"""Bits of flip masks both faces draw ahead per block (:class:`wrappers.noise.DrawnAhead`): a block of 64 Ki bits
serves 819 steps of a 40-bit, two-agent world, so drawing it costs a few hundredths of a microsecond per step."""


def bit_space(kind: str, bits: int) -> spaces.Space:
    """The space of ``bits`` message bits: ``MultiBinary(bits)`` or ``MultiDiscrete([2] * bits)`` (int8).

    Both faces build their message spaces here, so ``message_space="multidiscrete"`` means the same on each. The
    values are the same int8 0/1 arrays either way; MultiDiscrete suits libraries without MultiBinary support.

    Args:
        kind: one of :data:`MESSAGE_SPACES`.
        bits: the number of bits (at least 1).

    Raises:
        TypeError, ValueError: for an unknown ``kind`` or a bad ``bits``.

    Example:
        >>> bit_space("multidiscrete", 3)
        MultiDiscrete([2 2 2])
    """
    check_choice("message_space", kind, MESSAGE_SPACES)
    bits = positive_int("bits", bits)
    if kind == "multibinary":
        return spaces.MultiBinary(bits)
    return spaces.MultiDiscrete(np.full(bits, 2, dtype=np.int8), dtype=np.int8)


def check_noise(noise: object) -> ChannelNoise | None:
    """``noise`` if it is None or a :class:`wrappers.noise.ChannelNoise` (else TypeError naming ``noise``)."""
    if noise is not None and not isinstance(noise, ChannelNoise):
        raise TypeError(
            f"noise must be a wrappers.noise.ChannelNoise model or None, got {noise!r} of type {type(noise).__name__}"
        )
    return noise


@functools.lru_cache(maxsize=16)
def _not_lowest_bit(dtype: np.dtype) -> np.ndarray:
    """0-d array of ``dtype`` with every bit but the lowest set: ``x & it`` is zero exactly for x in {0, 1}."""
    return np.array(~1, dtype=np.int64).astype(dtype)


def channel_noise(noise: ChannelNoise | None) -> DrawnAhead | None:
    """The model both faces corrupt with: ``noise`` drawn ahead in blocks of :data:`BLOCK_BITS`, or None.

    Example:
        >>> from wrappers.noise import BitFlip
        >>> channel_noise(BitFlip(0.1))
        DrawnAhead(BitFlip(p01=0.1, p10=0.1), block_bits=65536)
    """
    return None if noise is None else DrawnAhead(noise, BLOCK_BITS)


def _as_bits(messages: np.ndarray) -> np.ndarray | None:
    """``messages`` as a bool array (a view for 1-byte dtypes) if it is a bool or integer array of only 0 and 1,
    else None."""
    dtype = messages.dtype
    if dtype.itemsize == 1 and dtype.kind in "biu":  # delete the 0 and 1 bytes: anything left is another value
        return None if messages.tobytes().translate(None, _ZERO_ONE_BYTES) else messages.view(np.bool_)
    if dtype.kind not in "iu" or np.count_nonzero(messages & _not_lowest_bit(dtype)):
        return None
    return messages != 0


ROWS_PER_CHUNK = 64
"""Steps whose received messages share one chunk of memory on the PettingZoo face (:class:`_ReceivedRows`)."""


class _ReceivedRows:
    """Each step's received messages as fresh writable int8 rows of ``(K-1)*bits``, one per receiver, cut from a shared
    chunk.

    Writing the bytes into the next slot of a chunk of :data:`ROWS_PER_CHUNK` steps and handing out views of it takes
    0.15–0.3 µs less of a two-agent step than a fresh ``np.frombuffer(bytearray(received))`` and a reshape (~0.8 µs
    hot, numpy's per-call cost at 80 bits). The slot is written through a memoryview of the chunk: a ``bytearray``
    slice assignment first copies a ``bytes`` source into a temporary bytearray (~1,000 instructions more per step,
    counted). A receiver's row is cut from its own column of the chunk
    (:attr:`by_receiver`), one view per row and none for the step. A slot is written once: a later step never
    changes an array handed out earlier. A chunk is freed when no array cut from it is left, so an observation held
    on to keeps its chunk (64 steps' messages, 5 KiB at two agents and 40 bits) alive. Pickling drops the current
    chunk; the next call starts a new one.

    Args:
        row_shape: ``(K, (K-1)*bits)``.
    """

    def __init__(self, row_shape: tuple[int, int]) -> None:
        self._chunk_shape = (ROWS_PER_CHUNK, *row_shape)
        self._size = row_shape[0] * row_shape[1]
        self._next = ROWS_PER_CHUNK
        self._memory = memoryview(bytearray())
        self.by_receiver: list[np.ndarray] = []
        """Receiver ``k``'s ``(ROWS_PER_CHUNK, (K-1)*bits)`` column of the current chunk (read after :meth:`take`,
        which may start a new chunk)."""

    def take(self, received: bytes) -> int:
        """Write ``received`` (the links' bytes, one 0/1 byte per bit) into the next slot; returns the slot, whose
        row for receiver ``k`` is ``by_receiver[k][slot]``. (A method, not ``__call__``: calling an instance goes
        through a slot that costs ~800 instructions more per call, measured.)"""
        index = self._next
        if index == ROWS_PER_CHUNK:
            buffer = bytearray(ROWS_PER_CHUNK * self._size)
            self._memory = memoryview(buffer)
            chunk = np.frombuffer(buffer, np.int8).reshape(self._chunk_shape)
            self.by_receiver = [chunk[:, receiver] for receiver in range(self._chunk_shape[1])]
            index = 0
        self._next = index + 1
        start = index * self._size
        self._memory[start : start + self._size] = received
        return index

    def __getstate__(self) -> dict:
        # a pickled view would come back detached from its buffer: the copy starts a chunk of its own
        return {"_chunk_shape": self._chunk_shape}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["_chunk_shape"][1:])


class _Links:
    """The per-step work of :class:`CommChannel` on one world's links, kept in a plain object.

    A PettingZoo wrapper forwards unknown attributes to its inner env through ``__getattr__``, and CPython does not
    specialise attribute reads on a class that defines it: each read of the channel's own state costs several times a
    plain object's, ~0.8 µs of a two-agent noisy step in all (measured by deleting ``BaseParallelWrapper.__getattr__``
    in a benchmark process). So the channel keeps its public settings and spaces, and hands reset and step to this
    object, which holds everything a step reads: the inner env, the agents, the drawn-ahead noise and its generator,
    the last step's links and the received rows.

    Args:
        env: the inner ParallelEnv.
        agents: its possible agents (at least two).
        message_bits: bits per message.
        noise: the channel model, or None.
        distance_metric: for noise that depends on distance.
        count_corrupted: whether infos carry ``"corrupted_bits"``.
    """

    def __init__(
        self,
        env: ParallelEnv,
        agents: list,
        message_bits: int,
        noise: ChannelNoise | None,
        distance_metric: str,
        count_corrupted: bool,
    ) -> None:
        num_agents = len(agents)
        self.count_corrupted = count_corrupted
        self.env, self.agents, self.message_bits = env, agents, message_bits
        self.agent_index = {agent: index for index, agent in enumerate(agents)}
        self.noise = channel_noise(noise)
        self.requires_distance = noise is not None and noise.requires_distance
        self.distance_metric = distance_metric
        self.rng: np.random.Generator | None = None
        self.was_reset = False
        self.link_shape = (num_agents, num_agents - 1)
        self.link_bits_shape = (*self.link_shape, message_bits)
        self.stacked_shape = (num_agents * (num_agents - 1), message_bits)
        self.message_shape = (message_bits,)
        # the links of the last step as the C-ordered bytes of a bool (K, K-1, bits) array: noise-free, and delivered
        self.sent_links = self.received_links = bytes(num_agents * (num_agents - 1) * message_bits)
        self.not_bits = int.from_bytes(b"\xfe" * len(self.sent_links), "little")  # every bit of a byte but its lowest
        self.senders = np.zeros(num_agents, dtype=bool)
        self.all_senders = np.ones(num_agents, dtype=bool)
        self.all_senders.setflags(write=False)
        self.received_rows = _ReceivedRows((num_agents, (num_agents - 1) * message_bits))
        self.on_links = link_order(num_agents)

    def as_links(self, link_bytes: bytes) -> np.ndarray:
        """The links' bytes as a (read-only) bool ``(K, K-1, bits)`` array."""
        return np.frombuffer(link_bytes, np.bool_).reshape(self.link_bits_shape)

    def last_sent(self) -> np.ndarray:
        """bool ``(K, bits)``: what each agent sent in the last step."""
        return unroute(self.as_links(self.sent_links))

    def corrupted_bits(self) -> np.ndarray:
        """int ``(K,)``: per receiver, the last step's received bits that differ from the sent ones."""
        return np.count_nonzero(self.as_links(self.received_links) ^ self.as_links(self.sent_links), axis=(1, 2))

    def reset(self, seed: int | None, options: dict | None) -> tuple[dict, dict]:
        """:meth:`CommChannel.reset`."""
        seed = check_seed("seed", seed)
        observations, infos = self.env.reset(seed=seed, options=options)
        if self.noise is not None:
            self.rng = channel_generator(seed, self.rng)
            self.noise.reset(self.rng, self.link_shape)
        self.sent_links = self.received_links = bytes(len(self.sent_links))
        self.senders = np.zeros(self.senders.shape, dtype=bool)
        self.was_reset = True
        if self.count_corrupted:
            infos = self.with_counts(infos, observations)
        return self.with_messages(observations, self.received_links), infos

    def step(self, actions: Mapping[Any, Mapping[str, Any]]) -> tuple[dict, dict, dict, dict, dict]:
        """:meth:`CommChannel.step`, which a channel binds as its own ``step`` (``help(CommChannel.step)`` documents it:
        arguments, returns and errors)."""
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        if not self.was_reset:
            raise ValueError("step() called before reset()")
        env = self.env
        live_agents = env.agents
        parts = self.split_every_action(actions, live_agents)
        if parts is None:  # not one valid action per possible agent: check one by one, which also names the error
            inner_actions, sent, senders = self.split_some_actions(actions, live_agents)
            sent_int = None
        else:
            inner_actions, sent, sent_int = parts
            senders = None
        observations, rewards, terminations, truncations, infos = env.step(inner_actions)
        self.senders = self.all_senders if senders is None else senders
        noise = self.noise
        if noise is None:
            received = sent
        elif senders is None and not self.requires_distance:  # the common noisy case, on the links' bytes
            received = noise.received_bytes(sent, self.link_bits_shape, self.rng, sent_int)
        else:
            received = self.corrupted(sent, observations, senders)
        self.sent_links, self.received_links = sent, received
        if self.count_corrupted:
            infos = self.with_counts(infos, observations)
        return self.with_messages(observations, received), rewards, terminations, truncations, infos

    def corrupted(self, sent: bytes, observations: Mapping[Any, Any], senders: np.ndarray | None) -> bytes:
        """The links' bytes after the noise, through :func:`wrappers.routing.corrupt_links` (which also silences
        absent senders): for noise that reads distances, or when some agent did not act."""
        distance = self.link_distances(observations, senders) if self.requires_distance else None
        return corrupt_links(self.as_links(sent), self.noise, self.rng, distance, senders).tobytes()

    def split_every_action(
        self, actions: Mapping[Any, Any], live_agents: list
    ) -> tuple[dict, bytes, int | None] | None:
        """The fast path: every possible agent acts with a well-formed action; None otherwise.

        Returns the inner env's actions, in ``possible_agents`` order, and the links' bytes and their integer
        (:meth:`link_bytes`).
        """
        agents = self.agents
        if len(actions) != len(agents) or len(live_agents) != len(agents):
            return None
        inner_actions, messages = {}, []
        try:
            for agent in agents:
                action = actions[agent]
                if type(action) is not dict or len(action) != 2:
                    return None
                inner_actions[agent] = action["action"]
                messages.append(action["message"])
        except KeyError:  # the slow path names the missing key
            return None
        links = self.link_bytes(messages)
        return None if links is None else (inner_actions, links[0], links[1])

    def link_bytes(self, messages: list) -> tuple[bytes, int | None] | None:
        """The links' bytes of the K messages and, when it was needed to check them, those bytes as a little-endian
        integer (which the noise reads too); None if a message is malformed (the slow path says which).

        Bool, int8 and uint8 numpy arrays of ``message_bits`` hold one byte per bit: they are joined straight onto
        the links (:func:`wrappers.routing.link_order`; ``bytes.join`` reads each array's buffer, and refuses one
        that is not contiguous), and one ``&`` of their integer checks that every byte is 0 or 1. Other messages
        (lists, wider integers, strided arrays) are stacked onto the links by one ``np.array``, which checks them as
        integers.
        """
        message_shape = self.message_shape
        for message in messages:
            if type(message) is not _NDARRAY or message.dtype not in _BYTE_BIT_DTYPES or message.shape != message_shape:
                return self.stacked_links(messages)
        try:
            sent = b"".join(self.on_links(messages))
        except TypeError:  # a strided array has no contiguous buffer to join
            return self.stacked_links(messages)
        sent_int = int.from_bytes(sent, "little")
        return None if sent_int & self.not_bits else (sent, sent_int)  # a byte other than 0 and 1

    def stacked_links(self, messages: list) -> tuple[bytes, None] | None:
        """The links' bytes from messages stacked onto the links (:func:`wrappers.routing.stack_on_links`), or None
        if they are ragged, of the wrong shape, not integers or not all 0 and 1 (the slow path says which)."""
        try:
            links = stack_on_links(messages)
        except (TypeError, ValueError):
            return None
        if links.shape != self.stacked_shape:
            return None
        clean = _as_bits(links)
        return None if clean is None else (clean.tobytes(), None)

    def split_some_actions(self, actions: Mapping[Any, Any], live_agents: list) -> tuple[dict, bytes, np.ndarray]:
        sent = np.zeros((len(self.agents), self.message_bits), dtype=bool)
        senders = np.zeros(self.senders.shape, dtype=bool)
        inner_actions = {}
        for agent, action in actions.items():
            if agent not in live_agents:
                raise ValueError(f"got an action for {agent!r}, which is not in env.agents {self.env.agents!r}")
            index = self.agent_index[agent]
            inner_actions[agent], sent[index] = self.split_action(agent, action)
            senders[index] = True
        return inner_actions, route(sent).tobytes(), senders

    def split_action(self, agent: Any, action: Any) -> tuple[Any, np.ndarray]:
        if not isinstance(action, Mapping):
            raise TypeError(
                f"the action of {agent!r} must be a dict with keys {ACTION_KEYS}, "
                f"got {type(action).__name__} {action!r}"
            )
        if len(action) != len(ACTION_KEYS) or action.keys() != _ACTION_KEY_SET:
            raise ValueError(f"the action of {agent!r} must have exactly the keys {ACTION_KEYS}, got {list(action)}")
        message = action["message"]
        if type(message) is not np.ndarray:
            message = np.asarray(message)
        kind = message.dtype.kind
        if kind not in "biu":
            raise TypeError(
                f"the message of {agent!r} must be an int or bool array of 0/1, got dtype {message.dtype}: "
                f"{action['message']!r}"
            )
        if message.shape != (self.message_bits,):
            raise ValueError(
                f"the message of {agent!r} must have shape ({self.message_bits},), got shape {message.shape}"
            )
        if _as_bits(message) is None:
            not_binary = (message != 0) & (message != 1)
            raise ValueError(
                f"the message of {agent!r} must contain only 0 and 1, got values {np.unique(message[not_binary])}"
            )
        return action["action"], message

    def link_distances(self, observations: Mapping[Any, Any], senders: np.ndarray | None) -> np.ndarray:
        positions = self.env.unwrapped.agent_positions()
        needed = set(observations) | {
            agent for agent, index in self.agent_index.items() if senders is None or senders[index]
        }
        missing = sorted(map(str, needed - set(positions)))
        if missing:
            raise ValueError(f"agent_positions() must give the position of {missing}, got {dict(positions)!r}")
        grid = np.zeros((len(self.agent_index), 2), dtype=np.int64)
        for agent, position in positions.items():
            grid[self.agent_index[agent]] = position
        return link_distance(grid, self.distance_metric)

    def with_messages(self, observations: Mapping[Any, Any], received: bytes) -> dict:
        """Fresh ``{"observation", "messages"}`` dicts; each agent's messages are a fresh int8 view of its row of the
        ``received`` links' bytes, written once into the rows' current chunk (:class:`_ReceivedRows`)."""
        rows = self.received_rows
        slot = rows.take(received)
        by_receiver, index = rows.by_receiver, self.agent_index
        nested = {}
        for agent, observation in observations.items():
            nested[agent] = {"observation": observation, "messages": by_receiver[index[agent]][slot]}
        return nested

    def with_counts(self, infos: Mapping[Any, Any], observations: Mapping[Any, Any]) -> dict:
        """The infos, with the last step's corrupted-bit count added for every agent that observes."""
        corrupted, index = self.corrupted_bits().tolist(), self.agent_index
        return {
            agent: {**info, "corrupted_bits": corrupted[index[agent]]} if agent in observations else info
            for agent, info in infos.items()
        }


def _draw_bit_strip(bits: np.ndarray, width: int) -> np.ndarray:
    """Rows of black (0) / white (1) squares, one row per agent, on a grey background, at least ``width`` wide."""
    num_agents, num_bits = bits.shape
    cell = max(1, width // num_bits)
    squares = np.repeat(np.repeat(bits.astype(np.uint8) * 255, cell, axis=1), cell, axis=0)
    rows = np.full((num_agents, cell + 1, max(width, num_bits * cell)), STRIP_BACKGROUND, dtype=np.uint8)
    rows[:, 1:, : num_bits * cell] = squares.reshape(num_agents, cell, num_bits * cell)
    return np.repeat(rows.reshape(-1, rows.shape[-1])[..., None], 3, axis=-1)


def _stack_under(frame: np.ndarray, strip: np.ndarray) -> np.ndarray:
    width = max(frame.shape[1], strip.shape[1])
    canvas = np.full((frame.shape[0] + strip.shape[0], width, 3), STRIP_BACKGROUND, dtype=np.uint8)
    canvas[: frame.shape[0], : frame.shape[1]] = frame[..., :3]
    canvas[frame.shape[0] :, : strip.shape[1]] = strip
    return canvas


class _ChannelWrapper(BaseParallelWrapper):
    """A ParallelWrapper that forwards the agent lists as properties (BaseParallelWrapper's ``__getattr__`` is slow)."""

    @property
    def agents(self) -> list:
        """The inner env's live agents."""
        return self.env.agents

    @property
    def possible_agents(self) -> list:
        """The inner env's possible agents."""
        return self.env.possible_agents


class CommChannel(_ChannelWrapper):
    """Give every agent a bit-string message action and deliver the other agents' messages, through ``noise`` if given.

    Action space of every agent: ``Dict(action=<original>, message=MultiBinary(message_bits))``. Observation space:
    ``Dict(observation=<original>, messages=MultiBinary((K-1)*message_bits))``, one flat int8 0/1 vector,
    sender-major: the senders are ``possible_agents`` in order with the receiver skipped, ``message_bits`` each.
    With ``message_space="multidiscrete"`` both message spaces are ``MultiDiscrete([2] * n)`` (int8) instead. The
    spaces are built once; every agent gets the same objects.

    Noise: each sender->receiver link is corrupted independently, from the channel's own ``np.random.Generator``,
    seeded at ``reset(seed)`` from ``seed`` mixed with a fixed stream id (:func:`wrappers.routing.channel_generator`,
    as the batched face does), or from fresh OS entropy at a first ``reset(seed=None)``; a later ``reset(seed=None)``
    continues the stream. Every reset also resets the noise model's per-link state. Messages after reset stay zeros;
    links from agents that did not act stay zeros. :attr:`last_corrupted_bits` counts, per receiver, the received bits
    of the last step that differ from the sent ones; with ``count_corrupted=True`` every observing agent's info also
    carries its count as ``"corrupted_bits"`` (0 after reset). Counting costs a few percent of a step.

    Args:
        env: a PettingZoo ``ParallelEnv`` with at least two possible agents sharing one observation space and one
            action space.
        message_bits: bits per message per agent per step (the paper uses 40).
        noise: the channel model, e.g. ``BitFlip(0.1, 0.05)`` or ``MessageDrop(0.1) | BitFlip(0.02)``, or None for a
            noise-free channel.
        distance_metric: ``"manhattan"`` or ``"chebyshev"``, for noise models that depend on distance (which need
            ``env.unwrapped.agent_positions()``, see the module docstring).
        count_corrupted: whether infos carry ``"corrupted_bits"``.
        message_space: ``"multibinary"`` (default) or ``"multidiscrete"``, the type of both message spaces.

    Raises:
        TypeError: if ``env`` is not a ParallelEnv, ``message_bits`` not an int, ``noise`` not a ChannelNoise or None,
            ``count_corrupted`` not a bool.
        ValueError: if ``message_bits < 1``, the env has fewer than two agents, agents' spaces differ, for an unknown
            ``distance_metric`` or ``message_space``, or distance-dependent noise over an env without
            ``agent_positions()``.

    Example:
        See the module example for ``Pair``:

        >>> env = CommChannel(Pair(), message_bits=4)  # doctest: +SKIP
        >>> env.observation_space("agent_0")["messages"]  # doctest: +SKIP
        MultiBinary(4)
    """

    def __init__(
        self,
        env: ParallelEnv,
        message_bits: int = 40,
        noise: ChannelNoise | None = None,
        distance_metric: str = "manhattan",
        count_corrupted: bool = False,
        message_space: str = "multibinary",
    ):
        if not isinstance(env, ParallelEnv):
            raise TypeError(f"env must be a pettingzoo ParallelEnv, got {type(env).__name__}")
        message_bits = positive_int("message_bits", message_bits)
        self.noise = check_noise(noise)
        self.distance_metric = check_distance_metric(distance_metric)
        count_corrupted = check_bool("count_corrupted", count_corrupted)
        self.message_space = check_choice("message_space", message_space, MESSAGE_SPACES)
        agents = list(env.possible_agents)
        if len(agents) < 2:
            raise ValueError(f"a channel needs at least two possible agents, got {agents!r}")
        observation_space, action_space = _shared_spaces(env, agents)
        positions = getattr(env.unwrapped, "agent_positions", None)
        if noise is not None and noise.requires_distance and not callable(positions):
            raise ValueError(
                f"{noise!r} depends on distance, but the base env {type(env.unwrapped).__name__} has no "
                "agent_positions() method returning {agent: (row, col)}"
            )
        super().__init__(env)
        self.message_bits = message_bits
        shared_action_space = spaces.Dict(action=action_space, message=bit_space(self.message_space, message_bits))
        shared_observation_space = spaces.Dict(
            observation=observation_space,
            messages=bit_space(self.message_space, (len(agents) - 1) * message_bits),
        )
        self.action_spaces = dict.fromkeys(agents, shared_action_space)
        self.observation_spaces = dict.fromkeys(agents, shared_observation_space)
        self._links = _Links(env, agents, message_bits, noise, self.distance_metric, count_corrupted)
        if type(self).step is CommChannel.step:  # a subclass that overrides step keeps its own
            # the plain object's step, bound on the instance: a call skips the wrapper's frame and its unspecialised
            # read of ``_links`` (~940 instructions of a noisy two-agent step, counted); :meth:`step` documents it
            self.step = self._links.step

    @property
    def count_corrupted(self) -> bool:
        """Whether infos carry ``"corrupted_bits"`` (settable; a bool)."""
        return self._links.count_corrupted

    @count_corrupted.setter
    def count_corrupted(self, value: bool) -> None:
        self._links.count_corrupted = check_bool("count_corrupted", value)

    def observation_space(self, agent: Any) -> spaces.Dict:
        """The shared ``Dict(observation=..., messages=MultiBinary((K-1)*bits))`` space.

        Args:
            agent: one of ``possible_agents``.

        Returns:
            The same space object for every agent and every call.

        Example:
            >>> env.observation_space("agent_0") is env.observation_space("agent_1")  # doctest: +SKIP
            True
        """
        return self.observation_spaces[agent]

    def action_space(self, agent: Any) -> spaces.Dict:
        """The shared ``Dict(action=<original>, message=MultiBinary(bits))`` space.

        Args:
            agent: one of ``possible_agents``.

        Returns:
            The same space object for every agent and every call.

        Example:
            >>> env.action_space("agent_0")["message"]  # doctest: +SKIP
            MultiBinary(40)
        """
        return self.action_spaces[agent]

    @property
    def last_messages(self) -> np.ndarray:
        """int8 ``(K, bits)`` copy of what each agent sent in the last step (zeros after reset and for non-senders)."""
        return self._links.last_sent().astype(np.int8)

    @property
    def last_senders(self) -> np.ndarray:
        """bool ``(K,)`` copy: which agents acted (and so sent a message) in the last step."""
        return self._links.senders.copy()

    @property
    def last_corrupted_bits(self) -> np.ndarray:
        """int ``(K,)``: per receiver, in ``possible_agents`` order, the bits of the last step's received messages
        that differ from the sent ones (zeros after reset, and always for a noise-free channel)."""
        return self._links.corrupted_bits()

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset the inner env and, with noise, (re)seed the channel's generator and reset the noise model.

        Args:
            seed: None or an int in [0, 2**64 - 1], seeding both the inner env and the channel; checked before
                anything changes.
            options: passed to the inner env.

        Returns:
            ``(observations, infos)``; each observation is ``{"observation": ..., "messages": zeros}`` (and
            ``infos[agent]["corrupted_bits"] == 0`` when counting).

        Raises:
            TypeError, ValueError: for a bad ``seed``.

        Example:
            >>> obs, infos = env.reset(seed=0)  # doctest: +SKIP
        """
        return self._links.reset(seed, options)

    def step(self, actions: Mapping[Any, Mapping[str, Any]]) -> tuple[dict, dict, dict, dict, dict]:
        """Step the inner env with the ``"action"`` parts and deliver the ``"message"`` parts (through the noise).

        Args:
            actions: ``{agent: {"action": <original action>, "message": 0/1 int or bool array (bits,)}}`` for
                agents in ``env.agents``.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)`` of the inner env, each observation carrying
            the messages sent in this very step (infos carry ``"corrupted_bits"`` when counting).

        Raises:
            TypeError: if ``actions`` or an agent's action is not a mapping, or a message is not an int/bool array.
            ValueError: for an agent not in ``env.agents``, missing or extra keys, a message of the wrong shape or
                with values other than 0 and 1, or distance-dependent noise lacking a position it needs.
            ValueError: if called before :meth:`reset` (as the batched face and the grid envs say).

        Example:
            >>> actions = {a: {"action": 0, "message": np.ones(40, np.int8)} for a in env.agents}  # doctest: +SKIP
            >>> obs, rewards, terminations, truncations, infos = env.step(actions)  # doctest: +SKIP
        """
        return self._links.step(actions)

    def render(self) -> np.ndarray | str | list[Any] | None:
        """Render the inner env and add the last sent messages: a strip of squares per agent under an RGB frame
        (white = 1, black = 0, agents in ``possible_agents`` order), or a line of bits per agent under ANSI text.

        Returns:
            The inner env's render output with the messages added; other outputs unchanged.

        Example:
            >>> frame = env.render()  # doctest: +SKIP
        """
        frame = self.env.render()
        if isinstance(frame, np.ndarray) and frame.ndim == 3:
            return _stack_under(frame, _draw_bit_strip(self._links.last_sent(), frame.shape[1]))
        if isinstance(frame, str):
            lines = [
                f"{agent}: {''.join(map(str, bits))}"
                for agent, bits in zip(self.possible_agents, self.last_messages, strict=True)
            ]
            return frame.rstrip("\n") + "\n" + "\n".join(lines) + "\n"
        return frame


def _shared_spaces(env: ParallelEnv, agents: list) -> tuple[spaces.Space, spaces.Space]:
    """The one observation space and one action space every agent of ``env`` has (ValueError naming a difference)."""
    observation_space = env.observation_space(agents[0])
    action_space = env.action_space(agents[0])
    for agent in agents[1:]:
        for kind, reference, space in (
            ("observation", observation_space, env.observation_space(agent)),
            ("action", action_space, env.action_space(agent)),
        ):
            if space != reference:
                raise ValueError(
                    f"CommChannel needs agents that share spaces: the {kind} space of {agent!r} is {space}, "
                    f"but that of {agents[0]!r} is {reference}"
                )
    return observation_space, action_space


class NoisyChannel(CommChannel):
    """Alias kept for older code: ``NoisyChannel(comm, noise, ...)`` is ``CommChannel(comm.env, comm.message_bits,
    noise=noise, ..., message_space=comm.message_space)``, a :class:`CommChannel` with noise (prefer that spelling).

    Args:
        env: a noise-free :class:`CommChannel`; its inner env, bits and message space are taken over.
        noise: the channel model.
        distance_metric: as for :class:`CommChannel`.
        count_corrupted: as for :class:`CommChannel`.

    Raises:
        TypeError: if ``env`` is not a noise-free CommChannel or ``noise`` not a ChannelNoise.

    Example:
        See the module example for ``Pair``:

        >>> env = NoisyChannel(CommChannel(Pair()), BitFlip(0.1, 0.05), count_corrupted=True)  # doctest: +SKIP
        >>> obs, infos = env.reset(seed=0)  # doctest: +SKIP
        >>> infos["agent_0"]["corrupted_bits"]  # doctest: +SKIP
        0
    """

    def __init__(
        self, env: CommChannel, noise: ChannelNoise, distance_metric: str = "manhattan", count_corrupted: bool = False
    ):
        if not isinstance(env, CommChannel) or env.noise is not None:
            kind = f"a CommChannel with noise {env.noise!r}" if isinstance(env, CommChannel) else type(env).__name__
            raise TypeError(
                f"NoisyChannel wraps a noise-free CommChannel, got {kind}; combine noise models with Compose or |"
            )
        if noise is None:
            raise TypeError("noise must be a wrappers.noise.ChannelNoise model, got None; use CommChannel")
        super().__init__(env.env, env.message_bits, noise=noise, distance_metric=distance_metric,
                         count_corrupted=count_corrupted, message_space=env.message_space)
