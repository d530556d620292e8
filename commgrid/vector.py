"""The batched face: N worlds of a task stepped as arrays (N, K, ...), with automatic reset, for fast training."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from commgrid.core import NUM_ACTIONS, make_world
from commgrid.parallel import GridParallelEnv, observation_box, state_box
from wrappers._checks import check_int, check_seed

__all__ = ["GridVectorEnv"]


class GridVectorEnv:
    """N worlds of one task, stepped together; a finished world resets in the same step.

    Observations are the live buffer (N, K, C, size, size) of the task's ``obs_dtype`` (float32 by default), updated
    in place by the next step: copy what you keep. When worlds finish, ``info`` holds for them (indices
    ``info["final_index"]``) the last observation ``final_obs`` (D, K, C, size, size), the last global state
    ``final_state`` and ``episode`` statistics: ``length``, ``team_return`` (Σ over steps of Σ_i r_i) and ``success``
    (terminated on the goals). The returned observation of a finished world is already the first of its next episode.

    Args:
        task: the task's ParallelEnv class (e.g. :class:`commgrid.HiddenGoal`), whose rules and arguments are used.
        num_envs: N, the number of worlds.
        **kwargs: the task's arguments, as the ParallelEnv takes them (no ``render_mode``).

    Example:
        >>> from commgrid import HiddenGoal
        >>> venv = GridVectorEnv(HiddenGoal, num_envs=8, size=5)
        >>> obs, info = venv.reset(seed=0)
        >>> obs.shape
        (8, 2, 2, 5, 5)
        >>> obs, rewards, terminated, truncated, info = venv.step(np.zeros((8, 2), dtype=np.int64))
        >>> rewards.shape, terminated.shape
        ((8, 2), (8,))
    """

    def __init__(self, task: type[GridParallelEnv], num_envs: int, **kwargs: Any) -> None:
        if not (isinstance(task, type) and issubclass(task, GridParallelEnv)):
            raise TypeError(f"task must be a commgrid ParallelEnv class such as commgrid.HiddenGoal, got {task!r}")
        self.task = task
        self.num_envs = check_int("num_envs", num_envs, minimum=1)
        self.world = make_world(task.world_class, self.num_envs, **kwargs)
        world = self.world
        self.num_agents = world.num_agents
        self.possible_agents = [f"agent_{i}" for i in range(self.num_agents)]
        self.single_observation_space = observation_box(world)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.state_space = state_box(world)
        self._rng: np.random.Generator | None = None
        self._returns = np.zeros(self.num_envs, dtype=np.float64)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        """Reset every world; ``seed`` re-seeds the one generator, which then drives every later auto-reset.

        Raises:
            TypeError, ValueError: for a seed that is not None or an int in [0, 2**64 - 1], before anything changes.
        """
        seed = check_seed("seed", seed)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self.world.reset(self._rng)
        self._returns[:] = 0.0
        return self.world.obs, {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step every world with (N, K) integer actions in [0, 5); finished worlds reset at once.

        Returns:
            obs (N, K, C, size, size), rewards (N, K) float32, terminated (N,), truncated (N,), info.
        """
        if self._rng is None:
            raise ValueError("step() called before reset()")
        actions = self._check_actions(actions)
        world = self.world
        result = world.step(actions)
        self._returns += result.team_rewards
        done = result.terminated | result.truncated
        info: dict[str, Any] = {}
        if done.any():
            index = np.flatnonzero(done)
            info["final_index"] = index
            info["final_obs"] = world.observations(index)
            info["final_state"] = world.state(index)
            info["episode"] = {
                "length": world.steps[index].copy(),
                "team_return": self._returns[index].copy(),
                "success": result.terminated[index],
            }
            self._returns[index] = 0.0
            world.reset(self._rng, index)
        return world.obs, result.rewards, result.terminated, result.truncated, info

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        actions = np.asarray(actions)
        expected = (self.num_envs, self.num_agents)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        if actions.dtype.kind not in "iu":
            raise TypeError(f"actions must be integers, got dtype {actions.dtype}")
        # one reduction instead of min and max: read as unsigned, a negative action is larger than any valid one
        if actions.view(actions.dtype.str.replace("i", "u")).max() >= NUM_ACTIONS:
            raise ValueError(f"actions must be in [0, {NUM_ACTIONS}), got values in [{actions.min()}, {actions.max()}]")
        return actions

    def state(self) -> np.ndarray:
        """The global state of every world, (N, 2K, size, size) float32."""
        return self.world.state()

    def positions(self) -> np.ndarray:
        """(N, K, 2) (row, col) of every agent."""
        return self.world.positions()
