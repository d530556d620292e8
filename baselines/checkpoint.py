"""Checkpoints that carry data, never code: a JSON header and torch tensors, sealed by a SHA-256 checksum.

Layout of a file: the line ``COMMGRID-CHECKPOINT 1``, one line of JSON (``kind``, ``meta``, ``payload_bytes``,
``sha256``), then the payload: ``torch.save`` of a nested dict/list of tensors and plain numbers, read back with
``torch.load(weights_only=True)``, which builds no objects but tensors and containers. The checksum covers the header
and the payload, so a flipped byte, a truncation or a foreign file is refused with one :class:`CheckpointError` that
names the file, before anything in it is unpickled.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from commgrid._io import atomic_write_bytes

__all__ = ["MAGIC", "Checkpoint", "CheckpointError", "checkpoint_kind", "load_checkpoint", "save_checkpoint"]

MAGIC = b"COMMGRID-CHECKPOINT 1\n"
_MAX_HEADER_BYTES = 1 << 24


class CheckpointError(ValueError):
    """A file that is not a whole, unaltered commgrid checkpoint of the expected kind."""


@dataclass(frozen=True)
class Checkpoint:
    """What a checkpoint holds.

    Args:
        kind: what saved it (e.g. ``"DiffComm"``, ``"RCL"``).
        meta: JSON data: configuration, counters, generator states.
        tensors: the tensors, in the nested dicts and lists they were saved in.
    """

    kind: str
    meta: dict
    tensors: Any


def _digest(header: dict, payload: bytes) -> str:
    canonical = json.dumps(header, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    return hashlib.sha256(canonical + b"\n" + payload).hexdigest()


def save_checkpoint(path: str | os.PathLike, kind: str, meta: dict, tensors: Any) -> Path:
    """Write a checkpoint atomically.

    Args:
        path: the file to write (replaced whole, or left as it was if the write fails).
        kind: what is saving (checked again on load).
        meta: JSON-serialisable data (no NaN or infinity).
        tensors: tensors in nested dicts, lists and tuples, with plain numbers and strings beside them (e.g. module and
            optimiser ``state_dict()``s).

    Returns:
        The path written.

    Raises:
        TypeError: if ``meta`` is not JSON-serialisable.
        ValueError: if ``meta`` holds NaN or infinity.

    Example:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.pt"
        >>> _ = save_checkpoint(path, "Demo", {"step": 3}, {"w": torch.ones(2)})
        >>> load_checkpoint(path, "Demo").meta
        {'step': 3}
    """
    buffer = io.BytesIO()
    torch.save(tensors, buffer)
    payload = buffer.getvalue()
    header = {"kind": kind, "meta": meta, "payload_bytes": len(payload)}
    line = json.dumps({**header, "sha256": _digest(header, payload)}, allow_nan=False).encode()
    target = Path(path)
    atomic_write_bytes(target, MAGIC + line + b"\n" + payload)
    return target


def _read_header(source: Path) -> tuple[bytes, int, dict]:
    """The file's bytes, the end of its header line and the header, or a CheckpointError naming the file."""
    try:
        data = source.read_bytes()
    except OSError as error:
        raise CheckpointError(f"{source}: cannot be read ({error.strerror or error})") from None
    if not data.startswith(MAGIC):
        raise CheckpointError(f"{source}: not a commgrid checkpoint (no {MAGIC.strip().decode()!r} header)")
    end = data.find(b"\n", len(MAGIC), len(MAGIC) + _MAX_HEADER_BYTES)
    if end < 0:
        raise CheckpointError(f"{source}: the checkpoint's header is truncated or damaged")
    try:
        header = json.loads(data[len(MAGIC) : end])
        if not (isinstance(header["sha256"], str) and isinstance(header["kind"], str)
                and isinstance(header["payload_bytes"], int) and isinstance(header["meta"], dict)):
            raise TypeError
    except (ValueError, KeyError, TypeError):
        raise CheckpointError(f"{source}: the checkpoint's header is damaged") from None
    return data, end, header


def checkpoint_kind(path: str | os.PathLike) -> str:
    """The kind a checkpoint declares (``"DiffComm"``, ``"RCL"``, ...), read from its header alone.

    Raises:
        CheckpointError: if the file is missing or has no commgrid checkpoint header (the checksum is verified only by
            :func:`load_checkpoint`).
    """
    return _read_header(Path(path))[2]["kind"]


def load_checkpoint(path: str | os.PathLike, kind: str | None = None) -> Checkpoint:
    """Read and verify a checkpoint written by :func:`save_checkpoint`.

    Args:
        path: the file.
        kind: the kind expected, or None to accept any.

    Raises:
        CheckpointError: if the file is missing, is not a commgrid checkpoint, is truncated or altered (the checksum
            does not match), or is of another kind. Nothing in the file is unpickled before the checksum matches.
    """
    source = Path(path)
    data, end, header = _read_header(source)
    digest = header.pop("sha256")
    expected_kind, payload_bytes = header["kind"], header["payload_bytes"]
    payload = data[end + 1 :]
    if len(payload) != payload_bytes:
        raise CheckpointError(f"{source}: truncated or padded ({len(payload)} payload bytes, expected {payload_bytes})")
    if _digest(header, payload) != digest:
        raise CheckpointError(f"{source}: checksum mismatch, the file was altered or damaged")
    if kind is not None and expected_kind != kind:
        raise CheckpointError(f"{source}: a {expected_kind!r} checkpoint, expected a {kind!r} one")
    try:
        tensors = torch.load(io.BytesIO(payload), weights_only=True)
    except Exception as error:  # a checksummed payload we did not write: refuse, whatever torch raised
        raise CheckpointError(f"{source}: the payload holds more than tensors ({type(error).__name__})") from None
    return Checkpoint(kind=expected_kind, meta=header["meta"], tensors=tensors)
