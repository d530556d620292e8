"""A trained RCL acting in a PettingZoo loop: per-agent observation dicts in, per-agent action dicts out.

The comm ids' PettingZoo face (``pettingzoo.make("parallel", "commgrid/...Comm-v0")``) gives each agent
``{"observation": (C, S, S), "messages": ((K-1)·bits,)}`` and takes ``{"action": move, "message": bits}``: one world
of the batched face RCL trains on, so :class:`ParallelPolicy` stacks the agents into a batch of one world, asks the
RCL, and splits the answer again. A recurrent RCL's LSTM state is carried between calls and cleared by ``reset()``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

from wrappers._checks import check_seed

if TYPE_CHECKING:
    from baselines.rcl.algorithm import RCL

__all__ = ["ParallelPolicy"]


class ParallelPolicy:
    """An RCL's decentralised policy for one world of a PettingZoo ``ParallelEnv``.

    Build it with :meth:`baselines.rcl.RCL.policy_for_parallel`.

    Args:
        model: the trained RCL.
        agents: the env's ``possible_agents``, in agent order (K names).
        deterministic: take the most likely move and bits; otherwise sample.
        seed: seed of the policy's own sampling generator (None: OS entropy); :meth:`reset` may reseed it.

    Raises:
        ValueError: for a number of agents other than the model's K, or repeated names.
    """

    def __init__(self, model: RCL, agents: Sequence[str], deterministic: bool = True, seed: int | None = None) -> None:
        agents = tuple(agents)
        if len(agents) != model.num_agents or len(set(agents)) != len(agents):
            raise ValueError(f"agents must be {model.num_agents} distinct names, got {list(agents)!r}")
        self.model = model
        self.agents = agents
        self.deterministic = bool(deterministic)
        self._generator = th.Generator()
        self._state: tuple[np.ndarray, ...] | None = None
        self._episode_start = True
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: clear the recurrent state; reseed the sampling generator if ``seed`` is given.

        Args:
            seed: None (keep the generator going; at construction: OS entropy) or an int in [0, 2⁶⁴ − 1].
        """
        seed = check_seed("seed", seed)
        if seed is not None:
            self._generator.manual_seed(seed % 2**64)
        elif not hasattr(self, "_seeded"):
            self._generator.seed()
        self._seeded = True
        self._state = None
        self._episode_start = True

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
        """Actions for the agents present in ``observations`` (an agent absent this step reads zeros).

        Args:
            observations: ``{agent: {"observation": (C, S, S), "messages": ((K-1)·bits,)}}`` as the env's
                ``reset``/``step`` return them.

        Returns:
            ``{agent: {"action": int, "message": (bits,) int8}}`` for every agent in ``observations``.

        Raises:
            ValueError: for an unknown agent, a missing key or shapes that do not fit the model.
        """
        unknown = [agent for agent in observations if agent not in self.agents]
        if unknown:
            raise ValueError(f"unknown agents {unknown!r}; this policy acts for {list(self.agents)!r}")
        if not observations:
            return {}
        batch = self._stack(observations)
        actions, self._state = self.model.act(
            batch, self._state, np.array([self._episode_start]), self.deterministic, self._generator
        )
        self._episode_start = False
        return {
            agent: {"action": int(actions["action"][0, i]), "message": actions["message"][0, i].astype(np.int8)}
            for i, agent in enumerate(self.agents)
            if agent in observations
        }

    def _stack(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
        for agent, obs in observations.items():
            if not isinstance(obs, Mapping) or not {"observation", "messages"} <= set(obs):
                keys = list(obs) if isinstance(obs, Mapping) else type(obs).__name__
                raise ValueError(
                    f"observations[{agent!r}] must be a dict with 'observation' and 'messages', got {keys}"
                )
        template = next(iter(observations.values()))
        batch = {}
        for key in ("observation", "messages"):
            zeros = np.zeros_like(np.asarray(template[key]))
            batch[key] = np.stack([np.asarray(observations[a][key]) if a in observations else zeros
                                   for a in self.agents])[None]
        return batch
