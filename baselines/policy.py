"""A trained DiffComm acting in a plain PettingZoo loop: per-agent observation dicts in, per-agent action dicts out.

Execution is decentralised as in training: each agent acts on its own observation and the bits it received, decoded
with the shared key, whose counters (episode, step) the policy advances once per :meth:`ParallelPolicy.act`. The
agents' rows go through the actor together, but no row reads another's inputs (the actor is applied per agent).

Example:
    >>> import pettingzoo, commgrid
    >>> from baselines import DiffComm
    >>> model = DiffComm("commgrid/HiddenGoalComm-v0", n_envs=2, n_steps=2, network="tiny", seed=0,
    ...                  env_kwargs={"size": 3})
    >>> env = pettingzoo.make("parallel", "commgrid/HiddenGoalComm-v0", size=3)
    >>> policy = model.policy()
    >>> observations, infos = env.reset(seed=0)
    >>> policy.reset()
    >>> actions = policy.act(observations)
    >>> sorted(actions), sorted(actions["agent_0"])
    (['agent_0', 'agent_1'], ['action', 'message'])
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["ParallelPolicy"]


class ParallelPolicy:
    """Act for the agents of one PettingZoo comm env (``{"observation", "messages"}`` per agent) with a DiffComm.

    Args:
        model: a trained :class:`~baselines.DiffComm`.
        agents: the env's ``possible_agents`` in order (default ``agent_0 … agent_{K-1}``, commgrid's names).
        deterministic: take each agent's most likely action (and, for ``reinforce``, the likely bits) instead of
            sampling from the model's execution generator.
    """

    def __init__(self, model: Any, agents: list[str] | None = None, deterministic: bool = True) -> None:
        self.model = model
        self.agents = list(agents) if agents is not None else [f"agent_{i}" for i in range(model.num_agents)]
        if len(self.agents) != model.num_agents:
            raise ValueError(f"the model acts for {model.num_agents} agents, got {len(self.agents)}: {self.agents}")
        self.deterministic = bool(deterministic)
        self._state = None
        self._episode_start = True
        self._obs_shape = model.env.venv.single_observation_space.shape
        self._received_bits = (model.num_agents - 1) * model.env.message_bits

    def reset(self) -> None:
        """Start a new episode: the next :meth:`act` begins it (fresh memory, the key's next episode, step 0)."""
        self._episode_start = True

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray | int]]:
        """Each agent's ``{"action": int, "message": bool array}`` for the agents present in ``observations``.

        Args:
            observations: the env's per-agent observation dicts (agents that have left may be missing; their rows
                are zeros and they get no action).

        Returns:
            The env's ``step`` argument.
        """
        unknown = set(observations) - set(self.agents)
        if unknown:
            raise ValueError(f"observations for agents the policy does not know: {sorted(unknown)}")
        grid = np.zeros((1, len(self.agents), *self._obs_shape), dtype=np.float32)
        messages = np.zeros((1, len(self.agents), self._received_bits), dtype=np.int8)
        for index, agent in enumerate(self.agents):
            if agent in observations:
                grid[0, index] = observations[agent]["observation"]
                messages[0, index] = observations[agent]["messages"]
        start = np.array([self._episode_start])
        self._episode_start = False
        actions, self._state = self.model.predict({"observation": grid, "messages": messages}, self._state, start,
                                                  self.deterministic)
        return {agent: {"action": int(actions["action"][0, index]), "message": actions["message"][0, index]}
                for index, agent in enumerate(self.agents) if agent in observations}
