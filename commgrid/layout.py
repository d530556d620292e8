"""Observation layouts: the grid planes as channels-first (the default), channels-last or one flat vector.

The tasks observe ``(C, size, size)`` planes and ``state()`` gives ``(2K, size, size)``: channels first, as PyTorch's
convolutions take them. Libraries that read an image Box as height-width-channels (RLlib's CNN presets, BenchMARL)
or want flat vectors (MLPs) take ``observation_layout="hwc"`` or ``"flat"``, an option of every registered id. The
layout is a thin transform over the task's faces, applied only when asked for, so the default path pays nothing:

- :class:`ObservationLayout` over a PettingZoo ``ParallelEnv`` (observations, ``observation_space``, ``state()`` and
  ``state_space``);
- :class:`VectorObservationLayout` over a batched env such as :class:`commgrid.GridVectorEnv` (observations,
  ``single_observation_space``, ``state()``, ``state_space`` and the ``final_obs`` / ``final_state`` of finished
  worlds).

Example:
    >>> from commgrid import HiddenGoal
    >>> env = ObservationLayout(HiddenGoal(size=5), "hwc")
    >>> env.observation_space("agent_0").shape, env.state_space.shape
    ((5, 5, 2), (5, 5, 4))
    >>> obs, _ = env.reset(seed=0)
    >>> obs["agent_0"].shape
    (5, 5, 2)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from wrappers._checks import check_choice

__all__ = ["OBSERVATION_LAYOUTS", "ObservationLayout", "VectorObservationLayout", "check_layout", "to_layout"]

OBSERVATION_LAYOUTS = ("chw", "hwc", "flat")


def check_layout(layout: object) -> str:
    """``layout`` if it is one of :data:`OBSERVATION_LAYOUTS` (TypeError / ValueError naming ``observation_layout``).

    Example:
        >>> check_layout("flat")
        'flat'
    """
    return check_choice("observation_layout", layout, OBSERVATION_LAYOUTS)


def to_layout(planes: np.ndarray, layout: str) -> np.ndarray:
    """Planes ``(..., C, H, W)`` in ``layout``: unchanged (``"chw"``), ``(..., H, W, C)`` or ``(..., C*H*W)``.

    The leading (world, agent) axes stay. ``"hwc"`` gives a new C-contiguous array; ``"flat"`` a view of contiguous
    planes, flattened channel by channel (``chw``'s order).

    Args:
        planes: an array with at least three axes, the last three ``(C, H, W)``.
        layout: one of :data:`OBSERVATION_LAYOUTS`.

    Example:
        >>> planes = np.arange(12).reshape(3, 2, 2)
        >>> to_layout(planes, "hwc")[0, 1].tolist(), to_layout(planes, "flat")[:5].tolist()
        ([1, 5, 9], [0, 1, 2, 3, 4])
    """
    if layout == "hwc":
        return np.ascontiguousarray(np.moveaxis(planes, -3, -1))
    if layout == "flat":
        return planes.reshape(*planes.shape[:-3], -1)
    return planes


def layout_box(space: spaces.Box, layout: str) -> spaces.Box:
    """The Box of ``(C, H, W)`` planes ``space`` in ``layout`` (bounds moved like the observations).

    Raises:
        TypeError: if ``space`` is not a Box of at least three dimensions.

    Example:
        >>> layout_box(spaces.Box(0.0, 1.0, (2, 3, 3), np.float32), "flat")
        Box(0.0, 1.0, (18,), float32)
    """
    if not isinstance(space, spaces.Box) or len(space.shape) < 3:
        raise TypeError(f"an observation layout needs a Box of (C, H, W) planes, got {space}")
    if layout == "chw":
        return space
    return spaces.Box(to_layout(space.low, layout), to_layout(space.high, layout), dtype=space.dtype)


class ObservationLayout(BaseParallelWrapper):
    """A ParallelEnv of ``(C, H, W)`` plane observations and state, given in another layout.

    Args:
        env: a ParallelEnv whose observation spaces and ``state_space`` are Boxes of ``(C, H, W)`` planes (every
            commgrid task).
        layout: ``"chw"`` (unchanged), ``"hwc"`` or ``"flat"``.

    Raises:
        TypeError: if ``env`` is not a ParallelEnv or its spaces are not plane Boxes.
        ValueError: for an unknown ``layout``.
    """

    def __init__(self, env: ParallelEnv, layout: str) -> None:
        if not isinstance(env, ParallelEnv):
            raise TypeError(f"env must be a pettingzoo ParallelEnv, got {type(env).__name__}")
        self.layout = check_layout(layout)
        super().__init__(env)
        self.observation_spaces = {agent: layout_box(env.observation_space(agent), layout)
                                   for agent in env.possible_agents}
        state_space = getattr(env, "state_space", None)
        self.state_space = None if state_space is None else layout_box(state_space, layout)

    @property
    def agents(self) -> list:
        """The inner env's live agents."""
        return self.env.agents

    @property
    def possible_agents(self) -> list:
        """The inner env's possible agents."""
        return self.env.possible_agents

    def observation_space(self, agent: Any) -> spaces.Box:
        """The observation space of ``agent`` in the layout (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: Any) -> spaces.Space:
        """The inner env's action space."""
        return self.env.action_space(agent)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset the inner env; observations in the layout."""
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._in_layout(observations), infos

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        """Step the inner env; observations in the layout."""
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._in_layout(observations), rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The inner env's global state in the layout."""
        return to_layout(self.env.state(), self.layout)

    def _in_layout(self, observations: dict) -> dict:
        layout = self.layout
        return {agent: to_layout(observation, layout) for agent, observation in observations.items()}


class VectorObservationLayout:
    """A batched env (arrays ``(N, K, C, H, W)``) with its observations and state in another layout.

    Everything else (``num_envs``, ``num_agents``, ``world``, ``positions()``, the action space, ...) is the inner
    env's. With ``"hwc"`` each step returns a new array; with ``"flat"`` a view of the inner env's live buffer.

    Args:
        venv: a batched env such as :class:`commgrid.GridVectorEnv`, with ``single_observation_space`` and
            ``state_space`` Boxes of planes.
        layout: ``"chw"`` (unchanged), ``"hwc"`` or ``"flat"``.

    Raises:
        TypeError: if ``venv`` has no plane-Box ``single_observation_space``.
        ValueError: for an unknown ``layout``.

    Example:
        >>> from commgrid import GridVectorEnv, HiddenGoal
        >>> venv = VectorObservationLayout(GridVectorEnv(HiddenGoal, 4, size=5), "flat")
        >>> venv.reset(seed=0)[0].shape, venv.state().shape
        ((4, 2, 50), (4, 100))
    """

    def __init__(self, venv: Any, layout: str) -> None:
        self.layout = check_layout(layout)
        self.venv = venv
        self.single_observation_space = layout_box(getattr(venv, "single_observation_space", None), layout)
        self.state_space = layout_box(venv.state_space, layout)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name == "venv":
            raise AttributeError(name)
        return getattr(self.venv, name)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        """Reset every world; observations in the layout."""
        obs, info = self.venv.reset(seed=seed)
        return to_layout(obs, self.layout), info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step every world; observations, ``final_obs`` and ``final_state`` in the layout."""
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        for key in ("final_obs", "final_state"):
            if key in info:
                info[key] = to_layout(info[key], self.layout)
        return to_layout(obs, self.layout), rewards, terminated, truncated, info

    def state(self, *args: Any, **kwargs: Any) -> np.ndarray:
        """The inner env's global state of every world, in the layout."""
        return to_layout(self.venv.state(*args, **kwargs), self.layout)
