"""Flat spaces over a :class:`wrappers.comm.CommChannel`, for libraries that take no Dict actions (e.g. SB3).

Example:
    >>> from gymnasium.spaces import Box, Discrete
    >>> from pettingzoo import ParallelEnv
    >>> from wrappers.comm import CommChannel
    >>> class Pair(ParallelEnv):
    ...     metadata = {"name": "pair"}
    ...     possible_agents = ["agent_0", "agent_1"]
    ...     def observation_space(self, agent): return Box(0.0, 1.0, (2,))
    ...     def action_space(self, agent): return Discrete(5)
    ...     def reset(self, seed=None, options=None):
    ...         self.agents = list(self.possible_agents)
    ...         return {a: np.full(2, 0.5, np.float32) for a in self.agents}, {a: {} for a in self.agents}
    ...     def step(self, actions):
    ...         obs, infos = self.reset()
    ...         no = dict.fromkeys(self.agents, False)
    ...         return obs, dict.fromkeys(self.agents, 0.0), no, dict(no), infos
    >>> env = FlattenComm(CommChannel(Pair(), message_bits=3))
    >>> env.action_space("agent_0")
    MultiDiscrete([5 2 2 2])
    >>> _ = env.reset(seed=0)
    >>> obs, *_ = env.step({"agent_0": np.array([4, 1, 1, 0]), "agent_1": np.array([0, 0, 0, 1])})
    >>> obs["agent_1"]
    array([0.5, 0.5, 1. , 1. , 0. ], dtype=float32)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from wrappers._checks import check_choice

OBSERVATION_MODES = ("box", "dict")


def _is_bit_space(space: spaces.Space) -> bool:
    """Whether ``space`` is a one-dimensional space of bits: ``MultiBinary(n)`` or ``MultiDiscrete([2] * n)``."""
    if isinstance(space, spaces.MultiBinary):
        return len(space.shape) == 1
    return (isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1 and bool(np.all(space.nvec == 2))
            and not np.any(space.start))


def _comm_spaces(env: ParallelEnv) -> tuple[spaces.Discrete, int, spaces.Space, spaces.Space]:
    """The original action space, message bits, original observation space and messages space of a comm env."""
    agents = list(env.possible_agents)
    action_space, observation_space = env.action_space(agents[0]), env.observation_space(agents[0])
    if not (
        isinstance(action_space, spaces.Dict)
        and set(action_space.keys()) == {"action", "message"}
        and isinstance(observation_space, spaces.Dict)
        and set(observation_space.keys()) == {"observation", "messages"}
    ):
        raise TypeError(
            "FlattenComm wraps a CommChannel: action space Dict(action, message), "
            f"observation space Dict(observation, messages); got {action_space} and {observation_space}"
        )
    for agent in agents[1:]:
        if env.action_space(agent) != action_space or env.observation_space(agent) != observation_space:
            raise ValueError(f"FlattenComm needs agents that share spaces; {agent!r} differs from {agents[0]!r}")
    if not isinstance(action_space["action"], spaces.Discrete):
        raise TypeError(f"FlattenComm needs a Discrete original action space, got {action_space['action']}")
    message_space, messages_space = action_space["message"], observation_space["messages"]
    for space in (message_space, messages_space):
        if not _is_bit_space(space):
            raise TypeError(
                f"FlattenComm needs one-dimensional MultiBinary or MultiDiscrete([2, ...]) message spaces, got {space}"
            )
    return action_space["action"], int(message_space.shape[0]), observation_space["observation"], messages_space


class FlattenComm(BaseParallelWrapper):
    """Turn a comm env's Dict action into ``MultiDiscrete([n] + [2]*bits)`` and its observation into a flat Box or a
    single-level Dict.

    Action: ``[a, m_1, ..., m_bits]`` with ``a`` the original ``Discrete(n)`` action (its ``start`` kept) and the
    message bits. Observation, ``observation="box"``: ``Box(float32)`` with the flattened original observation
    (``gymnasium.spaces.flatten``, so a Discrete becomes one-hot) followed by the ``(K-1)*bits`` received bits as
    0.0/1.0. ``observation="dict"``: ``Dict(observation=<original>, messages=MultiBinary)``, or, when the original
    observation is itself a Dict, its keys lifted to the top level beside ``"messages"``.

    Args:
        env: a :class:`wrappers.comm.CommChannel` (noisy or not, either message space) whose original action space
            is ``Discrete``.
        observation: ``"box"`` or ``"dict"``.

    Raises:
        TypeError: if the env's spaces are not those of a comm env over a Discrete action space.
        ValueError: for an unknown ``observation`` mode, or in dict mode a nested or clashing original Dict.

    Example:
        See the module example for ``Pair``:

        >>> FlattenComm(CommChannel(Pair(), 3), observation="dict").observation_space("agent_0")  # doctest: +SKIP
        Dict('messages': MultiBinary(3), 'observation': Box(0.0, 1.0, (2,), float32))
    """

    def __init__(self, env: ParallelEnv, observation: str = "box"):
        check_choice("observation", observation, OBSERVATION_MODES)
        original_action, message_bits, original_observation, messages_space = _comm_spaces(env)
        super().__init__(env)
        self.observation_mode = observation
        self.message_bits = message_bits
        self._original_observation = original_observation
        self._action_low = int(original_action.start)
        self._action_high = int(original_action.start + original_action.n)
        action_space = spaces.MultiDiscrete(
            [int(original_action.n)] + [2] * message_bits, start=[self._action_low] + [0] * message_bits
        )
        if observation == "box":
            flat = spaces.flatten_space(original_observation)
            observation_space = spaces.Box(
                low=np.concatenate([flat.low, np.zeros(messages_space.shape[0])]).astype(np.float32),
                high=np.concatenate([flat.high, np.ones(messages_space.shape[0])]).astype(np.float32),
                dtype=np.float32,
            )
        elif isinstance(original_observation, spaces.Dict):
            for key, space in original_observation.items():
                if key == "messages" or isinstance(space, (spaces.Dict, spaces.Tuple)):
                    raise ValueError(
                        f"observation='dict' lifts the original Dict's keys; key {key!r} ({space}) is nested or "
                        "clashes with 'messages'; use observation='box'"
                    )
            observation_space = spaces.Dict({**original_observation.spaces, "messages": messages_space})
        else:
            observation_space = spaces.Dict(observation=original_observation, messages=messages_space)
        self.action_spaces = dict.fromkeys(env.possible_agents, action_space)
        self.observation_spaces = dict.fromkeys(env.possible_agents, observation_space)

    def observation_space(self, agent: Any) -> spaces.Space:
        """The shared flat observation space (the same object every call).

        Args:
            agent: one of ``possible_agents``.

        Returns:
            A ``Box`` or a single-level ``Dict``.

        Example:
            >>> env.observation_space("agent_0").dtype  # doctest: +SKIP
            dtype('float32')
        """
        return self.observation_spaces[agent]

    def action_space(self, agent: Any) -> spaces.MultiDiscrete:
        """The shared ``MultiDiscrete([n] + [2]*bits)`` action space (the same object every call).

        Args:
            agent: one of ``possible_agents``.

        Returns:
            The action space.

        Example:
            >>> env.action_space("agent_0").nvec[:3]  # doctest: +SKIP
            array([5, 2, 2])
        """
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset the comm env and flatten its observations.

        Args:
            seed: passed to the comm env.
            options: passed to the comm env.

        Returns:
            ``(observations, infos)``.

        Example:
            >>> obs, infos = env.reset(seed=0)  # doctest: +SKIP
        """
        observations, infos = self.env.reset(seed=seed, options=options)
        return self._flatten_observations(observations), infos

    def step(self, actions: Mapping[Any, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Split each flat action into the original action and the message, step, and flatten the observations.

        Args:
            actions: ``{agent: int array (1 + bits,)}``.

        Returns:
            ``(observations, rewards, terminations, truncations, infos)``.

        Raises:
            TypeError: for a non-integer action array.
            ValueError: for a wrong shape or an original action out of range (bits are checked by CommChannel).

        Example:
            >>> obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})  # doctest: +SKIP
        """
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        comm_actions = {agent: self._split(agent, action) for agent, action in actions.items()}
        observations, rewards, terminations, truncations, infos = self.env.step(comm_actions)
        return self._flatten_observations(observations), rewards, terminations, truncations, infos

    def _split(self, agent: Any, action: Any) -> dict[str, Any]:
        flat = np.asarray(action)
        if flat.dtype.kind not in "iu":
            raise TypeError(f"the action of {agent!r} must be an int array, got dtype {flat.dtype}: {action!r}")
        if flat.shape != (1 + self.message_bits,):
            raise ValueError(
                f"the action of {agent!r} must have shape ({1 + self.message_bits},), got shape {flat.shape}"
            )
        if not self._action_low <= flat[0] < self._action_high:
            raise ValueError(
                f"the first entry of the action of {agent!r} must be in [{self._action_low}, {self._action_high}), "
                f"got {int(flat[0])}"
            )
        return {"action": int(flat[0]), "message": flat[1:]}

    def _flatten_observations(self, observations: Mapping[Any, Mapping[str, Any]]) -> dict:
        return {agent: self._flatten(observation) for agent, observation in observations.items()}

    def _flatten(self, observation: Mapping[str, Any]) -> np.ndarray | dict:
        if self.observation_mode == "box":
            original = spaces.flatten(self._original_observation, observation["observation"])
            return np.concatenate([original, observation["messages"]]).astype(np.float32)
        if isinstance(self._original_observation, spaces.Dict):
            return {**observation["observation"], "messages": observation["messages"]}
        return {"observation": observation["observation"], "messages": observation["messages"]}
