"""Quantisers, permutations and bit packing of the paper's codec (DESIGN §5); the shared key is :mod:`baselines.key`.

Two codecs turn a real-valued message element into a discrete symbol and back:

- :class:`DitheredQuantizer` (noise-free channel): an element ``z`` in [0, 1] is dithered by ``eps ~ U(-δ/2, δ/2)``
  and rounded to one of ``levels`` points spaced ``δ = 1/(levels-1)`` apart; the receiver's reconstruction is
  ``ẑ = m·δ − eps`` and ``ẑ − z ~ U(−δ/2, δ/2)`` independently of ``z``.
- :class:`RotationCodec` (unknown channel noise): an element is a unit 2-vector; its dithered angle is quantised into
  ``levels`` sectors, the sector index is encrypted by a fresh uniform permutation ``Q`` and the receiver undoes the
  permutation and the dither. Then ``ẑ = R(e)·z`` with the error angle ``e`` independent of ``z`` whatever the channel
  does to the bits (paper eq. 2).

Sender and receiver derive the dither and the permutation from a :class:`SharedKey`, a stateless counter-based
generator, so nothing but the bits crosses the channel.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from wrappers._checks import check_int

_MAX_BITS_PER_SYMBOL = 62


def inverse_permutation(perm) -> torch.Tensor:
    """Return the inverse of every permutation along the last axis.

    Args:
        perm: integer tensor or array (..., M) whose last-axis rows are permutations of 0..M-1.

    Returns:
        int64 tensor (..., M) ``inv`` with ``inv[..., perm[..., m]] == m``.

    Example:
        >>> inverse_permutation(torch.tensor([2, 0, 1])).tolist()
        [1, 2, 0]
    """
    perm = torch.as_tensor(perm)
    if perm.dtype.is_floating_point or perm.dtype == torch.bool or perm.dtype.is_complex or perm.ndim == 0:
        raise TypeError(f"perm must be an integer tensor with at least one axis, got {perm.dtype} {tuple(perm.shape)}")
    perm = perm.to(torch.int64)
    inverse = torch.argsort(perm, dim=-1)
    identity = torch.arange(perm.shape[-1], device=perm.device).expand_as(perm)
    if not torch.equal(torch.gather(perm, -1, inverse), identity):
        raise ValueError("perm must hold permutations of 0..M-1 along its last axis")
    return inverse


def bits_per_symbol(levels: int) -> int:
    """Return the number of bits that carry one of ``levels`` symbols: ceil(log2 levels).

    Args:
        levels: the alphabet size (>= 2).

    Returns:
        the bit count.

    Example:
        >>> [bits_per_symbol(m) for m in (2, 10, 16, 17)]
        [1, 4, 4, 5]
    """
    levels = check_int("levels", levels, 2)
    return (levels - 1).bit_length()


def _check_bits_per_symbol(value: int) -> int:
    value = check_int("bits_per_symbol", value, 1)
    if value > _MAX_BITS_PER_SYMBOL:
        raise ValueError(f"bits_per_symbol must be <= {_MAX_BITS_PER_SYMBOL}, got {value!r}")
    return value


def _integer_numpy(values, name: str) -> np.ndarray:
    """Return a tensor or array-like as a numpy int64 array, raising TypeError for non-integer data."""
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    array = np.asarray(values)
    if array.dtype == np.bool_ or not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"{name} must hold integers, got dtype {array.dtype}")
    return array.astype(np.int64)


def symbols_to_bits(symbols, bits_per_symbol: int) -> np.ndarray:
    """Pack integer symbols into bits, most significant bit first within each symbol.

    Args:
        symbols: integer tensor or array (..., L), every value in [0, 2**bits_per_symbol).
        bits_per_symbol: b, the bits per symbol.

    Returns:
        bool array (..., L*b).

    Example:
        >>> symbols_to_bits(np.array([1, 12]), 4).astype(int).tolist()
        [0, 0, 0, 1, 1, 1, 0, 0]
    """
    width = _check_bits_per_symbol(bits_per_symbol)
    array = _integer_numpy(symbols, "symbols")
    if array.ndim == 0:
        raise ValueError("symbols must have at least one axis (the message elements)")
    if array.size and (array.min() < 0 or array.max() >= 1 << width):
        raise ValueError(
            f"symbols must be in [0, {1 << width}) for {width} bits per symbol, "
            f"got range [{array.min()}, {array.max()}]"
        )
    shifts = np.arange(width - 1, -1, -1, dtype=np.int64)
    bits = ((array[..., None] >> shifts) & 1).astype(bool)
    return bits.reshape(*array.shape[:-1], array.shape[-1] * width)


def bits_to_symbols(bits, bits_per_symbol: int, num_elements: int) -> np.ndarray:
    """Unpack bits (most significant first within each symbol) into integer symbols; inverse of symbols_to_bits.

    Args:
        bits: bool (or 0/1 integer) tensor or array (..., num_elements*bits_per_symbol).
        bits_per_symbol: b, the bits per symbol.
        num_elements: L, the symbols per message.

    Returns:
        int64 array (..., L) in [0, 2**b).

    Example:
        >>> bits_to_symbols(np.array([0, 0, 0, 1, 1, 1, 0, 0], dtype=bool), 4, 2).tolist()
        [1, 12]
    """
    width = _check_bits_per_symbol(bits_per_symbol)
    num_elements = check_int("num_elements", num_elements, 1)
    if isinstance(bits, torch.Tensor):
        bits = bits.detach().cpu().numpy()
    array = np.asarray(bits)
    if array.dtype != np.bool_:
        if not np.issubdtype(array.dtype, np.integer):
            raise TypeError(f"bits must be bool or 0/1 integers, got dtype {array.dtype}")
        if array.size and (array.min() < 0 or array.max() > 1):
            raise ValueError(f"bits must be 0 or 1, got range [{array.min()}, {array.max()}]")
    if array.ndim == 0 or array.shape[-1] != num_elements * width:
        raise ValueError(
            f"bits must have last axis {num_elements}*{width}={num_elements * width}, got shape {array.shape}"
        )
    weights = np.int64(1) << np.arange(width - 1, -1, -1, dtype=np.int64)
    grouped = array.reshape(*array.shape[:-1], num_elements, width).astype(np.int64)
    return grouped @ weights


def saturate_symbols(symbols: torch.Tensor, levels: int) -> torch.Tensor:
    """Map received codes the alphabet does not use (``levels <= code < 2**b``) to the top symbol ``levels-1``.

    This is the documented decoding rule for alphabets whose size is not a power of two: a noisy channel can turn a
    valid code into one of the ``2**b - levels`` unused codes, and the receiver reads it as the nearest valid code.
    Codes outside [0, 2**b) cannot come from b bits and raise.

    Args:
        symbols: integer tensor of received codes.
        levels: the alphabet size M (>= 2).

    Returns:
        int64 tensor with values in [0, levels).

    Example:
        >>> saturate_symbols(torch.tensor([3, 9, 12, 15]), 10).tolist()
        [3, 9, 9, 9]
    """
    levels = check_int("levels", levels, 2)
    symbols = torch.as_tensor(symbols)
    if symbols.dtype.is_floating_point or symbols.dtype == torch.bool or symbols.dtype.is_complex:
        raise TypeError(f"symbols must be an integer tensor, got {symbols.dtype}")
    code_limit = 1 << bits_per_symbol(levels)
    if symbols.numel() and (int(symbols.min()) < 0 or int(symbols.max()) >= code_limit):
        raise ValueError(
            f"received codes must be in [0, {code_limit}) for {levels} levels, "
            f"got range [{int(symbols.min())}, {int(symbols.max())}]"
        )
    return symbols.to(torch.int64).clamp(max=levels - 1)


class DitheredQuantizer:
    """Noise-free dithered quantiser of elements in [0, 1] onto ``levels`` points δ = 1/(levels-1) apart.

    ``m = clip(floor((z + eps + δ/2)/δ), 0, levels-1)`` and ``ẑ = m·δ − eps``. For ``eps ~ U(−δ/2, δ/2)``,
    ``z + eps + δ/2`` lies in [0, 1 + δ), so the clip only guards float rounding at the top edge, and
    ``ẑ − z ~ U(−δ/2, δ/2)`` independently of z. The codec is not built for noisy channels: a received code
    ``>= levels`` (possible when levels is not a power of two) is decoded as ``levels-1``, see
    :func:`saturate_symbols`, and channel errors then depend on z.

    Args:
        levels: the number of quantisation points M (>= 2).

    Example:
        >>> q = DitheredQuantizer(16)
        >>> z, eps = torch.tensor([0.0, 0.5, 1.0]), torch.tensor([0.01, -0.02, 0.03])
        >>> m = q.encode(z, eps)
        >>> m.tolist(), bool(((q.decode(m, eps) - z).abs() <= q.delta / 2).all())
        ([0, 7, 15], True)
    """

    def __init__(self, levels: int):
        self.levels = check_int("levels", levels, 2)
        self.delta = 1.0 / (self.levels - 1)
        self.bits_per_symbol = bits_per_symbol(self.levels)

    def __repr__(self) -> str:
        return f"DitheredQuantizer(levels={self.levels})"

    def encode(self, z: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Quantise dithered elements to symbols.

        Args:
            z: float tensor (..., L) with values in [0, 1].
            eps: float tensor broadcastable to z, the dither in [-δ/2, δ/2).

        Returns:
            int64 tensor (..., L) in [0, levels).

        Example:
            >>> DitheredQuantizer(2).encode(torch.tensor([0.2, 0.8]), torch.zeros(2)).tolist()
            [0, 1]
        """
        z = torch.as_tensor(z)
        if bool(torch.any((z < 0) | (z > 1) | torch.isnan(z))):
            raise ValueError(f"z must lie in [0, 1], got range [{float(z.min())}, {float(z.max())}]")
        cells = torch.floor((z + eps + self.delta / 2) / self.delta)
        return cells.to(torch.int64).clamp(0, self.levels - 1)

    def decode(self, symbols: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Reconstruct elements from (possibly corrupted) received codes: ``ẑ = m·δ − eps``.

        Args:
            symbols: integer tensor (..., L) of received codes in [0, 2**bits_per_symbol); codes >= levels are read
                as levels-1 (see :func:`saturate_symbols`).
            eps: float tensor broadcastable to symbols, the same dither the sender used.

        Returns:
            float tensor (..., L) with the dtype of eps.

        Example:
            >>> DitheredQuantizer(16).decode(torch.tensor([0, 15]), torch.tensor([0.0, 0.0])).tolist()
            [0.0, 1.0]
        """
        eps = torch.as_tensor(eps)
        levels = saturate_symbols(symbols, self.levels)
        return levels.to(eps.dtype) * self.delta - eps


class RotationCodec:
    """Noise-tolerant codec of unit 2-vectors: dithered angle quantisation plus symbol encryption (paper §3).

    With ``δ = 2π/M`` and ``eps ~ U(−δ/2, δ/2)``: ``m = floor((θ + eps + π)/δ) mod M`` (θ = atan2 of z), the
    channel carries ``Q[m]``, and the receiver computes ``m̂ = Q⁻¹[received]`` and ``ẑ = R(−eps)·C(m̂)``, C(m) the
    unit vector at angle ``−π + (m + ½)δ``. If ``m̂ = m`` the error angle is uniform in ±δ/2; because Q is a fresh
    uniform permutation, a corrupted symbol is uniform over the other M−1 sectors whatever m was (paper eq. 2).
    ``encrypt=False`` uses the identity for Q, so the error law depends on m (bit flips favour some symbols).

    Args:
        levels: M, a power of two >= 2.
        encrypt: whether Q is applied (then encode/decode need ``perm``).

    Example:
        >>> codec = RotationCodec(16, encrypt=False)
        >>> z, eps = torch.tensor([[1.0, 0.0]]), torch.tensor([0.05])
        >>> m = codec.encode(z, eps)
        >>> m.tolist(), bool(torch.allclose(codec.decode(m, eps), z, atol=math.pi / 16))
        ([8], True)
    """

    def __init__(self, levels: int, encrypt: bool = True):
        levels = check_int("levels", levels, 2)
        if levels & (levels - 1):
            raise ValueError(f"levels must be a power of two for the rotation codec, got {levels!r}")
        self.levels = levels
        self.encrypt = bool(encrypt)
        self.delta = 2 * math.pi / levels
        self.bits_per_symbol = bits_per_symbol(levels)

    def __repr__(self) -> str:
        return f"RotationCodec(levels={self.levels}, encrypt={self.encrypt})"

    def _check_perm(self, perm, symbol_shape: torch.Size) -> torch.Tensor | None:
        if not self.encrypt:
            if perm is not None:
                raise ValueError("perm must be None when encrypt=False")
            return None
        if perm is None:
            raise ValueError("perm (N.., L, M) is required when encrypt=True")
        perm = torch.as_tensor(perm)
        if tuple(perm.shape) != (*symbol_shape, self.levels):
            raise ValueError(f"perm must have shape {(*symbol_shape, self.levels)}, got {tuple(perm.shape)}")
        return perm

    def quantize(self, z: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Return the plain (unencrypted) sector symbol of each dithered angle.

        Args:
            z: float tensor (..., L, 2); only the angle is used.
            eps: float tensor (..., L), the dither in [-δ/2, δ/2).

        Returns:
            int64 tensor (..., L) in [0, levels).

        Example:
            >>> RotationCodec(4).quantize(torch.tensor([[0.0, 1.0], [-1.0, -0.01]]), torch.zeros(2)).tolist()
            [3, 0]
        """
        z = torch.as_tensor(z)
        if z.ndim < 2 or z.shape[-1] != 2:
            raise ValueError(f"z must have shape (..., L, 2), got {tuple(z.shape)}")
        angle = torch.atan2(z[..., 1], z[..., 0])
        sectors = torch.floor((angle + eps + math.pi) / self.delta).to(torch.int64)
        return torch.remainder(sectors, self.levels)

    def encode(self, z: torch.Tensor, eps: torch.Tensor, perm: torch.Tensor | None = None) -> torch.Tensor:
        """Return the transmitted symbol ``Q[m]`` of each element.

        Args:
            z: float tensor (..., L, 2).
            eps: float tensor (..., L), the dither.
            perm: int64 tensor (..., L, M) with ``perm[..., m] = Q(m)`` when encrypt=True, else None.

        Returns:
            int64 tensor (..., L) in [0, levels).

        Example:
            >>> codec = RotationCodec(4)
            >>> codec.encode(torch.tensor([[0.0, 1.0]]), torch.zeros(1), torch.tensor([[3, 2, 1, 0]])).tolist()
            [0]
        """
        symbols = self.quantize(z, eps)
        perm = self._check_perm(perm, symbols.shape)
        if perm is None:
            return symbols
        return torch.gather(perm.to(symbols.device), -1, symbols.unsqueeze(-1)).squeeze(-1)

    def decode(self, received: torch.Tensor, eps: torch.Tensor, perm: torch.Tensor | None = None) -> torch.Tensor:
        """Decrypt received symbols and undo the dither: ``ẑ = R(−eps)·C(Q⁻¹[received])``.

        Args:
            received: integer tensor (..., L) in [0, levels).
            eps: float tensor (..., L), the dither the sender used.
            perm: int64 tensor (..., L, M), the sender's permutation, when encrypt=True, else None.

        Returns:
            float tensor (..., L, 2) of unit vectors, with the dtype of eps.

        Example:
            >>> RotationCodec(4, encrypt=False).decode(torch.tensor([2]), torch.tensor([math.pi / 4])).round().tolist()
            [[1.0, 0.0]]
        """
        received = torch.as_tensor(received)
        eps = torch.as_tensor(eps)
        if received.dtype.is_floating_point or received.dtype == torch.bool or received.dtype.is_complex:
            raise TypeError(f"received must be an integer tensor, got {received.dtype}")
        if received.numel() and (int(received.min()) < 0 or int(received.max()) >= self.levels):
            raise ValueError(
                f"received symbols must be in [0, {self.levels}), "
                f"got range [{int(received.min())}, {int(received.max())}]"
            )
        received = received.to(torch.int64)
        perm = self._check_perm(perm, received.shape)
        if perm is not None:
            received = torch.gather(inverse_permutation(perm).to(received.device), -1, received.unsqueeze(-1))
            received = received.squeeze(-1)
        angle = -math.pi + (received.to(eps.dtype) + 0.5) * self.delta - eps
        return torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1)
