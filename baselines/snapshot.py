"""Data-only snapshots of an env's live state (worlds, buffers, numpy generators), for checkpoints that resume exactly.

The envs and channels (``commgrid.GridVectorEnv``, ``wrappers.VectorCommChannel``, the noise models) keep their state
in plain attributes and pickle through the standard ``__getstate__``/``__setstate__`` protocol. A snapshot walks that
protocol: numpy arrays become tensors (their bytes), numpy generators their JSON ``bit_generator.state``, objects of
commgrid's and wrappers' classes their state dicts, plain values stay as they are; anything else (gymnasium spaces,
classes, functions) is configuration that the constructor rebuilds, and is left alone on restore. An object or
generator reached twice (the channel's generator is also its noise block's) is recorded once and restored as one
object, so identity checks in the live code keep holding. Nothing is pickled: the result is JSON plus tensors for
:func:`baselines.checkpoint.save_checkpoint`.

Restoring writes the snapshot into a live env built with the same arguments (same classes, same shapes); a snapshot
that does not fit raises ValueError.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

__all__ = ["capture_state", "restore_state"]

_OWN_PACKAGES = ("commgrid", "wrappers", "baselines")
_PLAIN = (bool, int, str, type(None))


def _is_own(value: object) -> bool:
    module = type(value).__module__ or ""
    return module.split(".")[0] in _OWN_PACKAGES and not isinstance(value, type)


def _object_state(value: object) -> dict:
    state = value.__getstate__() if hasattr(value, "__getstate__") else vars(value)
    if isinstance(state, tuple):  # (dict, slots) for slotted classes
        state = {**(state[0] or {}), **(state[1] or {})}
    if not isinstance(state, dict):
        raise ValueError(f"cannot snapshot {type(value).__name__}: its state is not a dict")
    return state


def capture_state(root: object) -> tuple[dict, dict[str, torch.Tensor]]:
    """Describe ``root``'s live state as JSON-able data and a flat dict of tensors.

    Args:
        root: an env object (e.g. a :class:`wrappers.VectorCommChannel`).

    Returns:
        ``(tree, arrays)``: the JSON tree and the tensors it names.

    Example:
        >>> import commgrid
        >>> env = commgrid.make_vector("commgrid/HiddenGoal-v0", 2, size=3)
        >>> _ = env.reset(seed=0)
        >>> tree, arrays = capture_state(env)
        >>> other = commgrid.make_vector("commgrid/HiddenGoal-v0", 2, size=3)
        >>> restore_state(other, tree, arrays)
        >>> bool((other.world.positions() == env.world.positions()).all())
        True
    """
    arrays: dict[str, torch.Tensor] = {}
    seen: dict[int, str] = {}
    keep_alive: list[object] = []

    def walk(value: Any) -> Any:
        if isinstance(value, float):
            return value if math.isfinite(value) else {"$float": repr(value)}
        if isinstance(value, _PLAIN):
            return value
        if isinstance(value, np.ndarray):
            key = f"a{len(arrays)}"
            data = np.ascontiguousarray(value)
            arrays[key] = torch.from_numpy(data.view(np.uint8).reshape(-1).copy())
            return {"$array": key, "dtype": data.dtype.str, "shape": list(data.shape)}
        if isinstance(value, np.generic):
            return {"$scalar": value.dtype.str, "value": walk(value.item())}
        if isinstance(value, tuple | list):
            return {"$tuple" if isinstance(value, tuple) else "$list": [walk(item) for item in value]}
        if isinstance(value, dict):
            if all(isinstance(key, str) for key in value):
                return {"$dict": {key: walk(item) for key, item in value.items()}}
            return {"$skip": "dict"}
        if isinstance(value, np.random.Generator) or _is_own(value):
            if id(value) in seen:
                return {"$ref": seen[id(value)]}
            tag = seen[id(value)] = f"r{len(seen)}"
            keep_alive.append(value)
            if isinstance(value, np.random.Generator):
                return {"$generator": walk(value.bit_generator.state), "id": tag}  # SFC64's holds an array
            state = _object_state(value)
            return {"$object": type(value).__qualname__, "id": tag, "state": {k: walk(v) for k, v in state.items()}}
        return {"$skip": type(value).__qualname__}

    return walk(root), arrays


def restore_state(root: object, tree: dict, arrays: dict[str, torch.Tensor]) -> None:
    """Write a snapshot from :func:`capture_state` into ``root``, a live object built with the same arguments.

    Args:
        root: the live env.
        tree: the JSON tree.
        arrays: the tensors it names.

    Raises:
        ValueError: if the snapshot does not fit ``root`` (another class, a missing array or object).
    """
    restored: dict[str, object] = {}

    def rebuild(live: Any, node: Any) -> Any:
        if not isinstance(node, dict):
            return node
        if "$float" in node:
            return float(node["$float"])
        if "$array" in node:
            if node["$array"] not in arrays:
                raise ValueError(f"the snapshot names a missing array {node['$array']!r}")
            raw = arrays[node["$array"]].numpy().tobytes()
            return np.frombuffer(raw, dtype=np.dtype(node["dtype"])).reshape(node["shape"]).copy()
        if "$scalar" in node:
            return np.dtype(node["$scalar"]).type(rebuild(None, node["value"]))
        if "$tuple" in node or "$list" in node:
            items = node.get("$tuple", node.get("$list"))
            lives = list(live) if isinstance(live, tuple | list) and len(live) == len(items) else [None] * len(items)
            values = [rebuild(old, item) for old, item in zip(lives, items)]
            if "$list" in node:
                return values
            return type(live)(*values) if hasattr(live, "_fields") else tuple(values)
        if "$dict" in node:
            old = live if isinstance(live, dict) else {}
            return {key: rebuild(old.get(key), item) for key, item in node["$dict"].items()}
        if "$ref" in node:
            if node["$ref"] not in restored:
                raise ValueError(f"the snapshot refers to {node['$ref']!r} before defining it")
            return restored[node["$ref"]]
        if "$generator" in node:
            state = node["$generator"]
            if "$dict" in state:  # older snapshots hold the state dict as it is (PCG64's has no arrays)
                state = rebuild(None, state)
            generator = live if isinstance(live, np.random.Generator) else None
            if generator is None or type(generator.bit_generator).__name__ != state["bit_generator"]:
                generator = np.random.Generator(getattr(np.random, state["bit_generator"])())
            generator.bit_generator.state = state
            restored[node["id"]] = generator
            return generator
        if "$object" in node:
            if live is None or type(live).__qualname__ != node["$object"]:
                found = "nothing" if live is None else type(live).__qualname__
                raise ValueError(f"the snapshot holds a {node['$object']} where the live env has {found}")
            restored[node["id"]] = live
            state = dict(_object_state(live))
            for key, item in node["state"].items():
                state[key] = rebuild(state.get(key), item)
            if hasattr(type(live), "__setstate__"):
                live.__setstate__(state)
            else:
                live.__dict__.update(state)
            return live
        if "$skip" in node:
            return live
        raise ValueError(f"unknown snapshot node {sorted(node)}")

    rebuild(root, tree)
