"""Message estimators: how an actor's message head reaches the other agents and how gradients flow back (DESIGN §5).

Every estimator is a channel module with one interface, used the same way by the trainers::

    z = est.head(raw)                       # (N, K, output_dim), with grad
    bits = est.encode(z, ctx)               # (N, K, bits) bool for the env's bit channel, or None (bypass)
    received = <route bits and apply channel noise>   # (N, K, (K-1)*bits), sender-major, or None
    inputs = est.decode(z, received, ctx)   # (N, K, (K-1)*input_dim), with the estimator's gradient path

The receiver is pure: for the estimators that send bits, ``decode`` is ``attach_gradient(z, decode_bits(received,
ctx), ctx)``, where :meth:`~MessageEstimator.decode_bits` reads the received bits and the key alone (what an agent
does at execution) and :meth:`~MessageEstimator.attach_gradient` adds the training-time path back to the senders' z
without changing the values.

Receiver j's senders are ``sender_index(K)[j] = [i for i in range(K) if i != j]`` (possible_agents order skipping
j), the same convention as the wrappers package. Shared randomness (dither, permutations, Gumbel noise) comes from
the :class:`~baselines.key.SharedKey` in the :class:`KeyContext`, so encode and decode agree without state.

- ``real``: ẑ = z over an unlimited analog link (no bits).
- ``none``: zeros, no gradient (no communication).
- ``dither``: noise-free dithered quantiser; ẑ = z + stopgrad(ẑ − z), unbiased.
- ``noisy_dither``: rotation codec with encryption; ẑ = R(stopgrad(e))·z, unbiased under any bit noise.
- ``gumbel``: straight-through Gumbel-softmax over M symbols per element (biased).
- ``dru``: DIAL's discretise/regularise unit: sigmoid(z + N(0, σ²)) over the analog link while training, one bit
  per element (z > 0) over the bit channel at execution (biased).
- ``reinforce``: the paper's RCL baseline: L·b independent Bernoulli bits sampled from the head's probabilities,
  received as 0/1 floats with no gradient; the trainer credits each sender's log-probability of its bits with the
  receivers' advantage one step later (:meth:`ReinforceEstimator.log_prob`).

:data:`ESTIMATORS` maps every estimator class's ``name`` to the class; :data:`ESTIMATOR_NAMES` lists its keys.
"""

from __future__ import annotations

import abc
import inspect
import math
from dataclasses import dataclass

import numpy as np
import torch

from baselines.codec import (
    DitheredQuantizer,
    RotationCodec,
    bits_per_symbol,
    bits_to_symbols,
    saturate_symbols,
    symbols_to_bits,
)
from baselines.key import SharedKey, _episode_step_arrays
from wrappers._checks import check_int, check_real
from wrappers.routing import sender_index

_UNIT_NORM_TOLERANCE = 1e-3


@dataclass
class KeyContext:
    """Where in the run a batch of messages is sent: the shared key and the counters of each world.

    Args:
        key: the SharedKey of the channel.
        episode: (N,) non-negative integers, the episode counter of each world.
        step: (N,) non-negative integers, the step within the episode of each world.
        training: training (True) or execution (False); only ``dru`` behaves differently.
        generator: torch generator for training-time noise (``dru``); the global RNG is never used.

    Example:
        >>> ctx = KeyContext(SharedKey(0), np.array([0, 0]), np.array([3, 3]))
        >>> ctx.num_worlds
        2
    """

    key: SharedKey
    episode: np.ndarray
    step: np.ndarray
    training: bool = True
    generator: torch.Generator | None = None

    def __post_init__(self):
        if not isinstance(self.key, SharedKey):
            raise TypeError(f"key must be a SharedKey, got {type(self.key).__name__}")
        self.episode, self.step = _episode_step_arrays(self.episode, self.step)
        if self.generator is not None and not isinstance(self.generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator or None, got {type(self.generator).__name__}")

    @property
    def num_worlds(self) -> int:
        """N, the number of worlds in the batch."""
        return int(self.episode.shape[0])


def _route(per_sender: torch.Tensor) -> torch.Tensor:
    """(N, K, ...) per sender -> (N, K, K-1, ...): slot s of receiver j holds sender sender_index(K)[j, s]."""
    index = torch.from_numpy(sender_index(per_sender.shape[1]).astype(np.int64)).to(per_sender.device)
    return per_sender[:, index]


def _flatten_links(per_link: torch.Tensor) -> torch.Tensor:
    """(N, K, K-1, ...) per link -> (N, K, (K-1)*...) receiver input, sender-major."""
    return per_link.reshape(per_link.shape[0], per_link.shape[1], -1)


def _rotate_by_frozen_angle(z: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Return R(stopgrad(e))·z where e is the angle from unit vectors z to target (both (..., 2))."""
    frozen = z.detach()
    cos_e = (frozen * target).sum(-1)
    sin_e = frozen[..., 0] * target[..., 1] - frozen[..., 1] * target[..., 0]
    return torch.stack(
        (cos_e * z[..., 0] - sin_e * z[..., 1], sin_e * z[..., 0] + cos_e * z[..., 1]),
        dim=-1,
    )


class MessageEstimator(abc.ABC):
    """One way of carrying an actor's message to the other agents, with its gradient path.

    Attributes:
        name: the factory name.
        uses_bit_channel: whether the estimator ever puts bits on the env's channel (then the channel must carry
            ``bits`` bits per agent); ``encode`` returning None means this call bypasses it.
        message_length: L, the message elements per agent.
        levels: symbols per element (None for real-valued messages).
        output_dim: size of the actor's message-head output per agent.
        input_dim: size of the decoded message per sender that a receiver gets.
        bits: bits per agent on the channel (0 if none).

    Example:
        >>> est = make_estimator("dither", message_length=10, levels=16)
        >>> est.output_dim, est.input_dim, est.bits
        (10, 10, 40)
    """

    name: str
    uses_bit_channel: bool

    def __init__(self, message_length: int, levels: int | None, output_dim: int, input_dim: int, bits: int):
        self.message_length = message_length
        self.levels = levels
        self.output_dim = output_dim
        self.input_dim = input_dim
        self.bits = bits

    def __repr__(self) -> str:
        return f"{type(self).__name__}(message_length={self.message_length}, levels={self.levels})"

    @abc.abstractmethod
    def _squash(self, raw: torch.Tensor) -> torch.Tensor:
        """Map the raw head output (..., output_dim) to the message z."""

    def head(self, raw: torch.Tensor) -> torch.Tensor:
        """Squash the actor's raw message-head output into the message z.

        Args:
            raw: float tensor (..., output_dim).

        Returns:
            float tensor (..., output_dim), differentiable in raw.

        Example:
            >>> make_estimator("dither", message_length=2).head(torch.zeros(2)).tolist()
            [0.5, 0.5]
        """
        if raw.ndim == 0 or raw.shape[-1] != self.output_dim:
            raise ValueError(f"raw must have last axis {self.output_dim} for {self.name}, got {tuple(raw.shape)}")
        return self._squash(raw)

    @abc.abstractmethod
    def encode(self, z: torch.Tensor, ctx: KeyContext) -> np.ndarray | None:
        """Return the bits each agent puts on the channel, or None when this estimator bypasses it.

        Args:
            z: float tensor (N, K, output_dim), the senders' messages (the output of :meth:`head`).
            ctx: the key context of the batch.

        Returns:
            bool array (N, K, bits), or None.
        """

    def decode(self, z: torch.Tensor, received: np.ndarray | None, ctx: KeyContext) -> torch.Tensor:
        """Return every receiver's decoded input, differentiable in the senders' z where the estimator allows.

        For the estimators that send bits this is ``attach_gradient(z, decode_bits(received, ctx), ctx)``.

        Args:
            z: float tensor (N, K, output_dim), the senders' messages with grad.
            received: bool array (N, K, (K-1)*bits) of delivered bits, sender-major, or None when :meth:`encode`
                returned None.
            ctx: the key context of the batch (the same one encode used).

        Returns:
            float tensor (N, K, (K-1)*input_dim), sender-major.
        """
        num_worlds, num_agents = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        self._received_links(received, num_worlds, num_agents)
        decoded = self.decode_bits(received, ctx)
        return self.attach_gradient(z, decoded.to(device=z.device, dtype=z.dtype), ctx)

    def decode_bits(self, received: np.ndarray, ctx: KeyContext) -> torch.Tensor:
        """Decode what the receivers got from the bits and the shared key alone, as an agent does at execution.

        Args:
            received: bool array (N, K, (K-1)*bits) of delivered bits, sender-major.
            ctx: the key context of the step the bits were sent at.

        Returns:
            float tensor (N, K, (K-1)*input_dim), sender-major, without gradient.

        Raises:
            ValueError: for an estimator that sends no bits.
        """
        raise ValueError(f"{self.name} sends no bits, so there is nothing to decode from bits")

    def attach_gradient(self, z: torch.Tensor, decoded: torch.Tensor, ctx: KeyContext) -> torch.Tensor:
        """Give decoded inputs the training-time gradient path to the senders' z, leaving their values unchanged.

        Args:
            z: float tensor (N, K, output_dim), the senders' messages with grad.
            decoded: float tensor (N, K, (K-1)*input_dim) from :meth:`decode_bits`.
            ctx: the key context of the batch.

        Returns:
            float tensor of decoded's shape and values (up to rounding), differentiable in z as the estimator says.
        """
        return decoded

    def _links_of(self, received: np.ndarray, ctx: KeyContext) -> np.ndarray:
        """Received bits (N, K, (K-1)*bits) as links (N, K, K-1, bits), checked against ctx."""
        if received is None:
            raise ValueError(f"{self.name} sends bits: received must be the delivered bits, got None")
        received = np.asarray(received)
        if received.ndim != 3:
            raise ValueError(f"received must be (N, K, (K-1)*{self.bits}) bits for {self.name}, got {received.shape}")
        self._check_context(ctx, received.shape[0])
        return self._received_links(received, received.shape[0], received.shape[1])

    def _link_symbols(self, links: np.ndarray) -> torch.Tensor:
        """Links of bits (N, K, K-1, bits) -> received codes per link, int64 (N, K, K-1, L), unused codes saturated."""
        codes = bits_to_symbols(links, bits_per_symbol(self.levels), self.message_length)
        return saturate_symbols(torch.from_numpy(codes), self.levels)

    @property
    def symbol_bits(self) -> int:
        """Bits that make one symbol on the channel (for counting corrupted symbols)."""
        return bits_per_symbol(self.levels) if self.levels else 1

    def _check_messages(self, z: torch.Tensor) -> tuple[int, int]:
        """Validate z (N, K, output_dim) and return (N, K)."""
        if not isinstance(z, torch.Tensor):
            raise TypeError(f"z must be a torch.Tensor, got {type(z).__name__}")
        if z.ndim != 3 or z.shape[2] != self.output_dim:
            raise ValueError(f"z must have shape (N, K, {self.output_dim}) for {self.name}, got {tuple(z.shape)}")
        return int(z.shape[0]), int(z.shape[1])

    @staticmethod
    def _check_context(ctx: KeyContext, num_worlds: int) -> KeyContext:
        if not isinstance(ctx, KeyContext):
            raise TypeError(f"ctx must be a KeyContext, got {type(ctx).__name__}")
        if ctx.num_worlds != num_worlds:
            raise ValueError(f"ctx has {ctx.num_worlds} worlds but z has {num_worlds}")
        return ctx

    def _check_bypass(self, received) -> None:
        if received is not None:
            raise ValueError(f"{self.name} bypasses the bit channel here, so received must be None")

    def _received_links(self, received, num_worlds: int, num_agents: int) -> np.ndarray:
        """Validate received bits (N, K, (K-1)*bits) and return them per link (N, K, K-1, bits)."""
        if received is None:
            raise ValueError(f"{self.name} sends bits: received must be the delivered bits, got None")
        received = np.asarray(received)
        expected = (num_worlds, num_agents, (num_agents - 1) * self.bits)
        if received.shape != expected:
            raise ValueError(f"received must have shape {expected} for {self.name}, got {received.shape}")
        return received.reshape(num_worlds, num_agents, num_agents - 1, self.bits)


def _check_message_length(message_length: int) -> int:
    return check_int("message_length", message_length, 1)


def _identity(raw: torch.Tensor) -> torch.Tensor:
    return raw


class RealEstimator(MessageEstimator):
    """Real-valued messages over an unlimited analog link: ẑ = z, no bits (sigmoid head).

    Args:
        message_length: L.

    Example:
        >>> est = RealEstimator(3)
        >>> z = torch.linspace(0, 1, 6).reshape(1, 2, 3)
        >>> bool(torch.equal(est.decode(z, None, None)[0, 0], z[0, 1]))
        True
    """

    name = "real"
    uses_bit_channel = False

    def __init__(self, message_length: int = 10):
        length = _check_message_length(message_length)
        super().__init__(length, None, length, length, 0)

    def _squash(self, raw):
        return torch.sigmoid(raw)

    def encode(self, z, ctx):
        """Return None: real-valued messages bypass the bit channel (see :meth:`MessageEstimator.encode`)."""
        self._check_messages(z)
        return None

    def decode(self, z, received, ctx):
        """Route every sender's z to its receivers unchanged (see :meth:`MessageEstimator.decode`)."""
        self._check_messages(z)
        self._check_bypass(received)
        return _flatten_links(_route(z))


class NoneEstimator(RealEstimator):
    """No communication: receivers get zeros and no gradient reaches the senders (sigmoid head).

    Args:
        message_length: L.

    Example:
        >>> NoneEstimator(2).decode(torch.ones(1, 3, 2), None, None).tolist()
        [[[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]]
    """

    name = "none"

    def decode(self, z, received, ctx):
        """Return zeros (N, K, (K-1)*L) without a graph (see :meth:`MessageEstimator.decode`)."""
        num_worlds, num_agents = self._check_messages(z)
        self._check_bypass(received)
        shape = (num_worlds, num_agents, (num_agents - 1) * self.input_dim)
        return torch.zeros(shape, dtype=z.dtype, device=z.device)


class DitherEstimator(MessageEstimator):
    """Noise-free dithered quantiser (paper's discrete method): ẑ = z + stopgrad(ẑ − z) per link (sigmoid head).

    Args:
        message_length: L.
        levels: M (>= 2); each element takes ceil(log2 M) bits.

    Example:
        >>> est = DitherEstimator(10, 16)
        >>> ctx = KeyContext(SharedKey(0), np.array([0]), np.array([0]))
        >>> z = est.head(torch.zeros(1, 2, 10))
        >>> bits = est.encode(z, ctx)
        >>> received = bits[:, ::-1]                      # two agents: each receives the other's bits
        >>> bool(((est.decode(z, received, ctx) - 0.5).abs() <= 1 / 30).all())
        True
    """

    name = "dither"
    uses_bit_channel = True

    def __init__(self, message_length: int = 10, levels: int = 16):
        length = _check_message_length(message_length)
        self.quantizer = DitheredQuantizer(levels)
        super().__init__(length, self.quantizer.levels, length, length, length * self.quantizer.bits_per_symbol)

    def _squash(self, raw):
        return torch.sigmoid(raw)

    def _dither(self, ctx: KeyContext, num_agents: int, device: torch.device) -> torch.Tensor:
        eps = ctx.key.dither(ctx.episode, ctx.step, num_agents, self.message_length, self.quantizer.delta)
        return eps.to(device)

    def encode(self, z, ctx):
        """Quantise each sender's z with its shared dither into bits (see :meth:`MessageEstimator.encode`)."""
        num_worlds, num_agents = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        symbols = self.quantizer.encode(z.detach(), self._dither(ctx, num_agents, z.device))
        return symbols_to_bits(symbols, self.quantizer.bits_per_symbol)

    def decode_bits(self, received, ctx):
        """Dequantise each link's bits with the sender's dither (see :meth:`MessageEstimator.decode_bits`)."""
        links = self._links_of(received, ctx)
        dither = _route(self._dither(ctx, links.shape[1], torch.device("cpu")))
        return _flatten_links(self.quantizer.decode(self._link_symbols(links), dither))

    def attach_gradient(self, z, decoded, ctx):
        """ẑ = z + stopgrad(ẑ − z): gradient 1 to the sender's z (see :meth:`MessageEstimator.attach_gradient`)."""
        sent = _flatten_links(_route(z))
        return sent + (decoded - sent).detach()


class NoisyDitherEstimator(MessageEstimator):
    """Noise-tolerant rotation codec: ẑ = R(stopgrad(e))·z per link (head: normalise pairs to unit 2-vectors).

    z per agent is L unit 2-vectors flattened to 2L numbers (x0, y0, x1, y1, ...).

    Args:
        message_length: L.
        levels: M, a power of two (>= 2); each element takes log2 M bits.
        encrypt: apply the shared random permutation Q (False shows the unencrypted error law).

    Example:
        >>> est = NoisyDitherEstimator(10, 16)
        >>> est.output_dim, est.input_dim, est.bits
        (20, 20, 40)
    """

    name = "noisy_dither"
    uses_bit_channel = True

    def __init__(self, message_length: int = 10, levels: int = 16, encrypt: bool = True):
        length = _check_message_length(message_length)
        self.codec = RotationCodec(levels, encrypt=encrypt)
        super().__init__(length, self.codec.levels, 2 * length, 2 * length, length * self.codec.bits_per_symbol)

    @property
    def encrypt(self) -> bool:
        """Whether the shared permutation Q encrypts the symbols."""
        return self.codec.encrypt

    def _squash(self, raw):
        pairs = raw.reshape(*raw.shape[:-1], self.message_length, 2)
        return torch.nn.functional.normalize(pairs, dim=-1).reshape(raw.shape)

    def _vectors(self, z: torch.Tensor) -> torch.Tensor:
        """(N, K, 2L) -> (N, K, L, 2), checking that every pair is a unit vector (the output of head)."""
        vectors = z.reshape(z.shape[0], z.shape[1], self.message_length, 2)
        if vectors.numel() and float((vectors.detach().norm(dim=-1) - 1).abs().max()) > _UNIT_NORM_TOLERANCE:
            raise ValueError("z must hold unit 2-vectors for noisy_dither; pass the raw output through head()")
        return vectors

    def _shared_randomness(self, ctx: KeyContext, num_agents: int, device: torch.device):
        eps = ctx.key.dither(ctx.episode, ctx.step, num_agents, self.message_length, self.codec.delta).to(device)
        if not self.codec.encrypt:
            return eps, None
        perm = ctx.key.permutation(ctx.episode, ctx.step, num_agents, self.message_length, self.codec.levels)
        return eps, perm.to(device)

    def encode(self, z, ctx):
        """Quantise each angle with the shared dither, encrypt with Q, pack into bits."""
        num_worlds, num_agents = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        eps, perm = self._shared_randomness(ctx, num_agents, z.device)
        symbols = self.codec.encode(self._vectors(z.detach()), eps, perm)
        return symbols_to_bits(symbols, self.codec.bits_per_symbol)

    def decode_bits(self, received, ctx):
        """Decrypt and dequantise each link into unit 2-vectors (see :meth:`MessageEstimator.decode_bits`)."""
        links = self._links_of(received, ctx)
        eps, perm = self._shared_randomness(ctx, links.shape[1], torch.device("cpu"))
        routed_perm = None if perm is None else _route(perm)
        return _flatten_links(self.codec.decode(self._link_symbols(links), _route(eps), routed_perm))

    def attach_gradient(self, z, decoded, ctx):
        """The receiver input is the sender's z rotated by the frozen error: ẑ = R(stopgrad(e))·z."""
        sent = _route(self._vectors(z))
        return _flatten_links(_rotate_by_frozen_angle(sent, decoded.reshape(sent.shape)))


class GumbelEstimator(MessageEstimator):
    """Straight-through Gumbel-softmax over M symbols per element (biased; head: identity logits).

    The sender sends the Gumbel-max sample argmax(logits + g) as bits; the receiver gets
    ``one_hot(received) + soft − stopgrad(soft)`` with ``soft = softmax((logits + g)/τ)``. The Gumbel noise g comes
    from the shared key (not from a torch generator) so encode and decode use the same g without keeping state.

    Args:
        message_length: L.
        levels: M (>= 2); each element takes ceil(log2 M) bits. Received codes >= M are read as M-1.
        temperature: τ > 0 of the softmax.

    Example:
        >>> est = GumbelEstimator(10, 16)
        >>> est.output_dim, est.input_dim, est.bits
        (160, 160, 40)
    """

    name = "gumbel"
    uses_bit_channel = True

    def __init__(self, message_length: int = 10, levels: int = 16, temperature: float = 1.0):
        length = _check_message_length(message_length)
        levels = check_int("levels", levels, 2)
        temperature = float(temperature)
        if not math.isfinite(temperature) or temperature <= 0:
            raise ValueError(f"temperature must be a finite positive number, got {temperature!r}")
        self.temperature = temperature
        super().__init__(length, levels, length * levels, length * levels, length * bits_per_symbol(levels))

    _squash = staticmethod(_identity)

    def _perturbed_logits(self, z: torch.Tensor, ctx: KeyContext) -> torch.Tensor:
        """(N, K, L*M) logits -> (N, K, L, M) logits plus the shared Gumbel noise."""
        num_worlds, num_agents = z.shape[0], z.shape[1]
        noise = ctx.key.gumbel(ctx.episode, ctx.step, num_agents, self.message_length, self.levels)
        logits = z.reshape(num_worlds, num_agents, self.message_length, self.levels)
        return logits + noise.to(device=z.device, dtype=z.dtype)

    def encode(self, z, ctx):
        """Send the Gumbel-max sample of every element as bits."""
        num_worlds, _ = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        symbols = self._perturbed_logits(z.detach(), ctx).argmax(dim=-1)
        return symbols_to_bits(symbols, bits_per_symbol(self.levels))

    def decode_bits(self, received, ctx):
        """One-hot of each received symbol (see :meth:`MessageEstimator.decode_bits`)."""
        links = self._links_of(received, ctx)
        return _flatten_links(torch.nn.functional.one_hot(self._link_symbols(links), self.levels).to(torch.float32))

    def attach_gradient(self, z, decoded, ctx):
        """hard + soft − stopgrad(soft): the straight-through gradient of the sender's softmax."""
        soft = _flatten_links(torch.softmax(_route(self._perturbed_logits(z, ctx)) / self.temperature, dim=-1))
        return decoded + soft - soft.detach()


class DRUEstimator(MessageEstimator):
    """DIAL's discretise/regularise unit (biased; head: identity logits; one bit per element).

    Training: receivers get ``sigmoid(z + N(0, σ²))`` over the analog link, with noise drawn independently per
    link from ``ctx.generator``. Execution (``ctx.training=False``): the sender puts ``z > 0`` on the bit channel and
    receivers get the delivered bits as 0.0/1.0 (no gradient).

    Args:
        message_length: L.
        sigma: σ >= 0, the regularising noise during training.

    Example:
        >>> est = DRUEstimator(4)
        >>> ctx = KeyContext(SharedKey(0), np.array([0]), np.array([0]), training=False)
        >>> est.encode(torch.tensor([[[1.0, -1.0, 2.0, -3.0]]]), ctx).astype(int).tolist()
        [[[1, 0, 1, 0]]]
    """

    name = "dru"
    uses_bit_channel = True

    def __init__(self, message_length: int = 10, sigma: float = 2.0):
        length = _check_message_length(message_length)
        sigma = float(sigma)
        if not math.isfinite(sigma) or sigma < 0:
            raise ValueError(f"sigma must be a finite non-negative number, got {sigma!r}")
        self.sigma = sigma
        super().__init__(length, 2, length, length, length)

    _squash = staticmethod(_identity)

    def encode(self, z, ctx):
        """Return None while training (analog link); at execution the bits z > 0."""
        num_worlds, _ = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        if ctx.training:
            return None
        return (z.detach() > 0).cpu().numpy()

    def decode_bits(self, received, ctx):
        """The delivered bits as 0.0/1.0 (execution; see :meth:`MessageEstimator.decode_bits`)."""
        return _flatten_links(torch.from_numpy(self._links_of(received, ctx).astype(np.float32)))

    def decode(self, z, received, ctx):
        """Training: noisy sigmoid of the routed z; execution: the delivered bits as floats."""
        num_worlds, _ = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        if not ctx.training:
            return super().decode(z, received, ctx)
        self._check_bypass(received)
        if ctx.generator is None:
            raise ValueError("dru needs ctx.generator (a torch.Generator) for its training noise, got None")
        sent = _route(z)
        noise = torch.randn(sent.shape, generator=ctx.generator, device=ctx.generator.device)
        return _flatten_links(torch.sigmoid(sent + self.sigma * noise.to(device=z.device, dtype=z.dtype)))


class ReinforceEstimator(MessageEstimator):
    """The paper's RCL baseline in the differentiable trainer: independent Bernoulli bits trained by REINFORCE.

    The head gives one probability per bit (sigmoid), ``L·b`` bits per agent (40 by default, as the paper). Bits are
    sampled from ``ctx.generator`` (at execution with no generator: ``p > 0.5``), carried by the env's bit channel,
    noise included, and received as 0.0/1.0 with no gradient: nothing is backpropagated through the channel. The
    trainer adds ``−Σ log p(bits_t) · A_receiver(t+1)`` (:meth:`log_prob`) and ``entropy_coef`` times the bits'
    entropy (:meth:`entropy`) to its loss.

    Args:
        message_length: L.
        levels: M; each element is ceil(log2 M) independent bits, so the agent sends L·ceil(log2 M) bits.
        entropy_coef: weight of the message entropy bonus (0, as the original code, by default).

    Example:
        >>> est = ReinforceEstimator(10, 16)
        >>> est.output_dim, est.input_dim, est.bits
        (40, 40, 40)
        >>> ctx = KeyContext(SharedKey(0), np.array([0]), np.array([0]), generator=torch.Generator().manual_seed(0))
        >>> p = est.head(torch.full((1, 2, 40), 20.0))
        >>> bool(est.encode(p, ctx).all())
        True
    """

    name = "reinforce"
    uses_bit_channel = True
    score_function = True

    def __init__(self, message_length: int = 10, levels: int = 16, entropy_coef: float = 0.0):
        length = _check_message_length(message_length)
        levels = check_int("levels", levels, 2)
        self.entropy_coef = check_real("entropy_coef", entropy_coef, minimum=0.0)
        bits = length * bits_per_symbol(levels)
        super().__init__(length, levels, bits, bits, bits)

    def __repr__(self) -> str:
        return f"ReinforceEstimator(message_length={self.message_length}, levels={self.levels}, bits={self.bits})"

    @property
    def symbol_bits(self) -> int:
        """Every bit is a symbol of its own."""
        return 1

    def _squash(self, raw):
        return torch.sigmoid(raw)

    def encode(self, z, ctx):
        """Sample each bit with its probability from ``ctx.generator`` (``z > 0.5`` without one)."""
        num_worlds, _ = self._check_messages(z)
        self._check_context(ctx, num_worlds)
        probabilities = z.detach()
        if ctx.generator is None:
            return (probabilities > 0.5).cpu().numpy()
        return torch.bernoulli(probabilities, generator=ctx.generator).to(torch.bool).cpu().numpy()

    def decode_bits(self, received, ctx):
        """The delivered bits as 0.0/1.0 (see :meth:`MessageEstimator.decode_bits`)."""
        return _flatten_links(torch.from_numpy(self._links_of(received, ctx).astype(np.float32)))

    def log_prob(self, z: torch.Tensor, bits: np.ndarray) -> torch.Tensor:
        """Σ over an agent's bits of log p(bit), differentiable in z.

        Args:
            z: (N, K, bits) probabilities from :meth:`head`.
            bits: (N, K, bits) bool, what was sent.

        Returns:
            (N, K) float tensor.

        Example:
            >>> est = ReinforceEstimator(1, 2)
            >>> round(float(est.log_prob(torch.full((1, 1, 1), 0.25), np.ones((1, 1, 1), bool))), 4)
            -1.3863
        """
        self._check_messages(z)
        sent = torch.as_tensor(np.asarray(bits, dtype=bool), device=z.device)
        tiny = torch.finfo(z.dtype).tiny
        return torch.where(sent, z.clamp_min(tiny).log(), (1 - z).clamp_min(tiny).log()).sum(-1)

    def entropy(self, z: torch.Tensor) -> torch.Tensor:
        """Σ over an agent's bits of the Bernoulli entropy (nats), (N, K), differentiable in z."""
        tiny = torch.finfo(z.dtype).tiny
        return -(z * z.clamp_min(tiny).log() + (1 - z) * (1 - z).clamp_min(tiny).log()).sum(-1)


ESTIMATORS: dict[str, type[MessageEstimator]] = {
    estimator.name: estimator
    for estimator in (RealEstimator, NoneEstimator, DitherEstimator, NoisyDitherEstimator, GumbelEstimator,
                      DRUEstimator, ReinforceEstimator)
}
"""Every estimator class by its ``name``: the one registry (the CLI and the trainers read it)."""
ESTIMATOR_NAMES = tuple(ESTIMATORS)
"""The estimator names, in :data:`ESTIMATORS`' order."""


def estimator_arguments(estimator: MessageEstimator) -> dict:
    """The constructor arguments that rebuild ``estimator`` with :func:`make_estimator`, read through its signature.

    Args:
        estimator: an estimator of a class in :data:`ESTIMATORS`.

    Raises:
        TypeError: for an estimator class that is not registered, or that does not keep its arguments.

    Example:
        >>> estimator_arguments(make_estimator("gumbel", message_length=4, levels=8, temperature=0.5))
        {'message_length': 4, 'levels': 8, 'temperature': 0.5}
    """
    estimator_class = ESTIMATORS.get(getattr(estimator, "name", None))
    if estimator_class is None or type(estimator) is not estimator_class:
        raise TypeError(f"cannot describe {estimator!r}: not an estimator of a registered class {ESTIMATOR_NAMES}")
    names = [name for name in inspect.signature(estimator_class).parameters]
    missing = [name for name in names if not hasattr(estimator, name)]
    if missing:
        raise TypeError(f"{type(estimator).__name__} does not keep its arguments {missing}")
    return {name: getattr(estimator, name) for name in names}


def make_estimator(name: str, message_length: int = 10, levels: int = 16, **kwargs) -> MessageEstimator:
    """Build a message estimator by name.

    Args:
        name: a key of :data:`ESTIMATORS`: "real", "none", "dither", "noisy_dither", "gumbel", "dru", "reinforce".
        message_length: L, the message elements per agent.
        levels: symbols per element for the estimators whose constructor takes ``levels`` ("dither",
            "noisy_dither", "gumbel", "reinforce"); the others have no alphabet and ignore it ("dru" is binary,
            "real" and "none" are real-valued).
        **kwargs: estimator options: ``encrypt`` (noisy_dither), ``temperature`` (gumbel), ``sigma`` (dru),
            ``entropy_coef`` (reinforce).

    Returns:
        the estimator.

    Example:
        >>> make_estimator("noisy_dither", message_length=10, levels=16).bits
        40
        >>> make_estimator("reinforce").bits
        40
    """
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; expected one of {', '.join(ESTIMATOR_NAMES)}")
    estimator_class = ESTIMATORS[name]
    if "levels" in inspect.signature(estimator_class).parameters:
        return estimator_class(message_length, levels, **kwargs)
    return estimator_class(message_length, **kwargs)
