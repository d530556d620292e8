"""The batched face: N worlds of a task stepped as arrays (N, K, ...), with automatic reset, for fast training."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from gymnasium import spaces

from commgrid.core import NUM_ACTIONS, make_world, put_entries
from commgrid.parallel import GridParallelEnv, observation_box, state_box
from wrappers._checks import check_int, check_seed

__all__ = ["GridVectorEnv", "ReusedZeros"]


class GridVectorEnv:
    """N worlds of one task, stepped together; a finished world resets in the same step.

    Observations are the live buffer (N, K, C, size, size) of the task's ``obs_dtype`` (float32 by default), updated
    in place by the next step: copy what you keep. When worlds finish, ``info`` holds for them (indices
    ``info["final_index"]``) the last observation ``final_obs`` (D, K, C, size, size), the last global state
    ``final_state`` and ``episode`` statistics: ``length``, ``team_return`` (Σ over steps of Σ_i r_i) and ``success``
    (terminated on the goals). The returned observation of a finished world is already the first of its next episode.
    ``final_obs`` and ``final_state`` are never changed by later steps: their memory is reused only once nothing
    refers to them any longer (see :class:`ReusedZeros`).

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
        self._final_obs = ReusedZeros((self.num_envs, *world.obs.shape[1:]), world.obs_dtype)
        self._final_state = ReusedZeros((self.num_envs, *world.state_shape), world.obs_dtype)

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
            info["final_obs"] = self._final_obs.filled(len(index), *world.observation_entries(index))
            info["final_state"] = self._final_state.filled(len(index), world.state_entries(index))
            info["episode"] = {
                "length": world.steps[index].copy(),
                "team_return": self._returns[index].copy(),
                "success": result.terminated[index],
            }
            self._returns[index] = 0.0
            world.reset(self._rng, None if len(index) == world.num_worlds else index)  # all: views, not copies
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


class ReusedZeros:
    """Sparse arrays handed out from one buffer, which is reused only once no one refers to it or to a view of it.

    A synchronized truncation of 1024 worlds of 40×40 hands out 52 MB of final observations and states. In fresh
    memory that costs page faults (~1 ms per 7 MB on the machine this was measured on, and up to hundreds of ms when
    the kernel compacts memory for huge pages) every time; in the reused buffer, clearing the entries written last
    time costs well under a millisecond. Whoever keeps a handed-out array (or the info dict holding it) keeps its
    values: the next call then writes into fresh zeros instead. The buffer is allocated at the first call.

    Args:
        shape: (N, ...), the largest array handed out; a call for W rows returns the view of the first W.
        dtype: the arrays' dtype.

    Example:
        >>> buffer = ReusedZeros((4, 3), np.float32)
        >>> first = buffer.filled(2, [np.array([0, 4])])
        >>> first.tolist()
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
        >>> second = buffer.filled(1, [np.array([2])])  # ``first`` is still held: fresh memory
        >>> first.tolist(), second.tolist()
        ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
    """

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype) -> None:
        self.shape, self.dtype = shape, np.dtype(dtype)
        self._buffer: np.ndarray | None = None
        self._written: list[np.ndarray] = []

    def __getstate__(self) -> dict:
        return {"shape": self.shape, "dtype": self.dtype}  # the buffer is a cache: pickles and snapshots leave it out

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["shape"], state["dtype"])

    def filled(self, rows: int, indices: list[np.ndarray], values: list[np.ndarray | int] | None = None) -> np.ndarray:
        """(rows, ...) zeros with ``values`` (ones when None) at the flat ``indices``, one value array per index."""
        # two references when free: ours and getrefcount's argument (a handed-out view holds a third through .base)
        if self._buffer is not None and sys.getrefcount(self._buffer) == 2:
            flat = self._buffer.reshape(-1)
            put_entries(flat, self._written, [0] * len(self._written))
        else:
            self._buffer = np.zeros(self.shape, dtype=self.dtype)
            flat = self._buffer.reshape(-1)
        put_entries(flat, indices, values)
        self._written = indices
        return self._buffer[:rows]
