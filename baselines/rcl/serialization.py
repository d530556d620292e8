"""RCL's settings as JSON data: spaces, the classes named in policy arguments, env arguments with a noise model.

A checkpoint must rebuild an RCL from data alone, never from code in the file. Classes are written by name and read
back only from fixed tables (RCL's extractors, ``torch.nn`` modules, ``torch.optim`` optimisers); noise models through
:func:`wrappers.noise.noise_to_config`; spaces as their shapes, bounds and dtypes. Nothing else is accepted.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from baselines.rcl.extractors import GridCommExtractor, StateExtractor
from wrappers.noise import noise_from_config, noise_to_config

__all__ = ["decode_classes", "encode_classes", "env_kwargs_from_json", "env_kwargs_to_json", "space_from_json",
           "space_to_json"]

EXTRACTOR_CLASSES: dict[str, type] = {cls.__name__: cls for cls in (GridCommExtractor, StateExtractor)}
_CLASS_KEY = "class"


def _class_name(cls: type) -> str | None:
    if EXTRACTOR_CLASSES.get(cls.__name__) is cls:
        return cls.__name__
    for module, base in ((torch.nn, torch.nn.Module), (torch.optim, torch.optim.Optimizer)):
        if getattr(module, cls.__name__, None) is cls and issubclass(cls, base):
            return f"{module.__name__}.{cls.__name__}"
    return None


def _class_from_name(name: Any) -> type:
    if isinstance(name, str) and name in EXTRACTOR_CLASSES:
        return EXTRACTOR_CLASSES[name]
    for module, base in ((torch.nn, torch.nn.Module), (torch.optim, torch.optim.Optimizer)):
        prefix = f"{module.__name__}."
        if isinstance(name, str) and name.startswith(prefix):
            cls = getattr(module, name[len(prefix) :], None)
            if isinstance(cls, type) and issubclass(cls, base):
                return cls
    raise ValueError(
        f"unknown class {name!r}: RCL checkpoints name only {sorted(EXTRACTOR_CLASSES)}, torch.nn modules and "
        "torch.optim optimisers"
    )


def encode_classes(value: Any, where: str = "value") -> Any:
    """``value`` as JSON data, with each class replaced by ``{"class": name}``.

    Args:
        value: nested dicts (string keys), lists, tuples, numbers, strings, None and classes.
        where: what ``value`` is, for the error.

    Raises:
        TypeError: for anything else (a custom extractor class, a schedule function, an object).

    Example:
        >>> encode_classes({"features_extractor_class": GridCommExtractor, "activation_fn": torch.nn.Tanh,
        ...                 "net_arch": (8, 8)})
        {'features_extractor_class': {'class': 'GridCommExtractor'}, 'activation_fn': {'class': 'torch.nn.Tanh'}, \
'net_arch': [8, 8]}
    """
    if isinstance(value, type):
        name = _class_name(value)
        if name is None:
            raise TypeError(
                f"{where}: the class {value.__module__}.{value.__qualname__} cannot be saved; RCL checkpoints name "
                f"only {sorted(EXTRACTOR_CLASSES)}, torch.nn modules and torch.optim optimisers"
            )
        return {_CLASS_KEY: name}
    if isinstance(value, Mapping):
        if not all(isinstance(key, str) for key in value):
            raise TypeError(f"{where}: only string keys can be saved, got {list(value)!r}")
        if _CLASS_KEY in value:
            raise TypeError(f"{where}: the key {_CLASS_KEY!r} is reserved for classes")
        return {key: encode_classes(item, f"{where}[{key!r}]") for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [encode_classes(item, f"{where}[{index}]") for index, item in enumerate(value)]
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, bool | int | float | str):
        try:
            json.dumps(value, allow_nan=False)
        except ValueError:
            raise ValueError(f"{where}: {value!r} cannot be saved (JSON holds finite numbers only)") from None
        return value
    raise TypeError(f"{where}: {value!r} of type {type(value).__name__} cannot be saved as JSON data")


def decode_classes(value: Any) -> Any:
    """Invert :func:`encode_classes` (classes read from the fixed tables only).

    Raises:
        ValueError: for a class name outside them.

    Example:
        >>> decode_classes({"activation_fn": {"class": "torch.nn.Tanh"}, "net_arch": [8]})
        {'activation_fn': <class 'torch.nn.modules.activation.Tanh'>, 'net_arch': [8]}
    """
    if isinstance(value, dict):
        if set(value) == {_CLASS_KEY}:
            return _class_from_name(value[_CLASS_KEY])
        return {key: decode_classes(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decode_classes(item) for item in value]
    return value


def env_kwargs_to_json(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Env arguments as JSON data; a ``noise`` model goes through :func:`wrappers.noise.noise_to_config`.

    Raises:
        TypeError: for a value that is not plain data (or a known noise model).
    """
    encoded = {key: value for key, value in env_kwargs.items() if key != "noise"}
    encoded = encode_classes(encoded, "env_kwargs")
    if "noise" in env_kwargs:
        encoded["noise"] = noise_to_config(env_kwargs["noise"])
    return encoded


def env_kwargs_from_json(data: Mapping[str, Any]) -> dict[str, Any]:
    """Invert :func:`env_kwargs_to_json`."""
    kwargs = dict(data)
    if "noise" in kwargs:
        kwargs["noise"] = noise_from_config(kwargs["noise"])
    return kwargs


_SPACE_READERS: dict[str, Callable[[dict], spaces.Space]] = {
    "Box": lambda d: spaces.Box(
        np.asarray(d["low"], dtype=d["dtype"]), np.asarray(d["high"], dtype=d["dtype"]), tuple(d["shape"]), d["dtype"]
    ),
    "MultiBinary": lambda d: spaces.MultiBinary(d["n"]),
    "MultiDiscrete": lambda d: spaces.MultiDiscrete(d["nvec"]),
    "Discrete": lambda d: spaces.Discrete(d["n"]),
    "Dict": lambda d: spaces.Dict({key: space_from_json(item) for key, item in d["spaces"].items()}),
}


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """A Dict, Box, MultiBinary, MultiDiscrete or Discrete space as JSON data.

    Example:
        >>> space = spaces.Dict(observation=spaces.Box(0, 1, (2, 3, 3)), messages=spaces.MultiBinary(8))
        >>> space_from_json(space_to_json(space)) == space
        True
    """
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: space_to_json(item) for key, item in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype), "low": space.low.tolist(),
                "high": space.high.tolist()}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": space.n if isinstance(space.n, int) else list(space.n)}
    if isinstance(space, spaces.MultiDiscrete):
        return {"type": "MultiDiscrete", "nvec": space.nvec.tolist()}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    raise TypeError(f"cannot describe the space {space!r}")


def space_from_json(data: Any) -> spaces.Space:
    """Invert :func:`space_to_json`.

    Raises:
        ValueError: for data that does not describe such a space.
    """
    if not isinstance(data, dict) or data.get("type") not in _SPACE_READERS:
        raise ValueError(f"not a saved space: {data!r:.200}")
    try:
        return _SPACE_READERS[data["type"]](data)
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"not a saved {data['type']} space ({type(error).__name__}: {error})") from None
