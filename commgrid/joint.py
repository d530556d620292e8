"""The gymnasium joint view: one centralised controller acting for every agent (perfect communication)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from wrappers._checks import check_seed

__all__ = ["JointEnv", "joint_action"]


def joint_action(action: Any, sizes: list[int]) -> list[int]:
    """The joint action as Python ints, if it holds one integer in ``[0, n)`` per agent (``sizes`` the n's).

    Args:
        action: a sequence or 1-d array of integers (numpy integer dtypes and Python ints; 0-d integer arrays as
            elements too).
        sizes: every agent's number of actions, in agent order.

    Raises:
        TypeError: for floats, strings, bools or other non-integers (naming the value), or an object array of them.
        ValueError: for a wrong shape or an action out of range (naming the agent's position and the value).

    Example:
        >>> joint_action(np.array([1, 4]), [5, 5])
        [1, 4]
    """
    array = np.asarray(action) if not isinstance(action, np.ndarray) else action
    if array.dtype.kind not in "iuO":
        raise TypeError(f"action must hold integers, got dtype {array.dtype} in {action!r}")
    if array.shape != (len(sizes),):
        raise ValueError(f"action must have shape ({len(sizes)},), got {array.shape} from {action!r}")
    values = array.tolist()
    if array.dtype.kind == "O":
        values = [_integer(i, value) for i, value in enumerate(values)]
    for i, (value, n) in enumerate(zip(values, sizes)):
        if not 0 <= value < n:
            raise ValueError(f"action[{i}] must be in [0, {n}), got {value!r}")
    return values


def _integer(i: int, value: Any) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise TypeError(f"action[{i}] must be an int, got {value!r} of type {type(value).__name__}")
    return int(value)


class JointEnv(gymnasium.Env):
    """A single-agent gymnasium view of a ParallelEnv: all observations in, the joint action out, the team reward.

    Observation ``Dict`` of every agent's local observation; action ``MultiDiscrete`` of every agent's
    ``Discrete`` action in agent order; reward Σ_i r_i / K when rewards are shared (each agent already receives the
    team sum) and Σ_i r_i otherwise, so it is always the team's reward for the step. The wrapped env is
    :attr:`parallel_env`.

    Args:
        parallel_env: a ParallelEnv whose agents all act with ``Discrete`` spaces and leave together.

    Example:
        >>> from commgrid import HiddenGoal
        >>> env = JointEnv(HiddenGoal(size=5))
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs)
        ['agent_0', 'agent_1']
        >>> env.action_space
        MultiDiscrete([5 5])
    """

    def __init__(self, parallel_env: ParallelEnv) -> None:
        if not isinstance(parallel_env, ParallelEnv):
            raise TypeError(f"parallel_env must be a pettingzoo ParallelEnv, got {type(parallel_env).__name__}")
        self.parallel_env = parallel_env
        agents = list(parallel_env.possible_agents)
        action_spaces = [parallel_env.action_space(agent) for agent in agents]
        if not all(isinstance(space, spaces.Discrete) for space in action_spaces):
            raise TypeError(f"JointEnv needs Discrete action spaces, got {action_spaces}")
        self.agents = agents
        self.observation_space = spaces.Dict({agent: parallel_env.observation_space(agent) for agent in agents})
        self.action_space = spaces.MultiDiscrete([space.n for space in action_spaces])
        self._sizes = [int(space.n) for space in action_spaces]
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self.metadata = dict(getattr(parallel_env, "metadata", {}))
        world = getattr(parallel_env.unwrapped, "world", None)
        self._reward_scale = 1.0 / len(agents) if getattr(world, "shared_reward", False) else 1.0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset the wrapped env; returns the Dict observation and the per-agent infos under ``"agents"``.

        Raises:
            TypeError, ValueError: for a seed that is not None or an int in [0, 2**64 - 1], before anything changes.
        """
        seed = check_seed("seed", seed)
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        return observations, {"agents": infos}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Act for every agent with one MultiDiscrete action: one integer in range per agent.

        Raises:
            TypeError: for non-integer actions (floats such as 1.7, strings, bools), naming them.
            ValueError: for a wrong shape or an action out of range, naming it.
        """
        actions = dict(zip(self.agents, joint_action(action, self._sizes), strict=True))
        observations, rewards, terminations, truncations, infos = self.parallel_env.step(actions)
        reward = float(sum(rewards.values())) * self._reward_scale
        terminated = all(terminations.values())
        truncated = any(truncations.values()) and not terminated
        return observations, reward, terminated, truncated, {"agents": infos}

    def render(self) -> Any:
        """Render the wrapped env."""
        return self.parallel_env.render()

    def close(self) -> None:
        """Close the wrapped env."""
        self.parallel_env.close()
