"""Hidden-goal path-finding (paper §4.3): every agent must reach a goal that only the other agents can see."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from commgrid.core import GridWorld, move_one_hots, sender_index
from commgrid.parallel import GridParallelEnv


class HiddenGoalWorld(GridWorld):
    """B hidden-goal worlds: plane 0 the agent's own position, planes 1..K-1 the other agents' goals.

    Example:
        >>> world = HiddenGoalWorld(num_worlds=4, size=5)
        >>> world.reset(np.random.default_rng(0))
        >>> world.obs.shape
        (4, 2, 2, 5, 5)
    """

    min_agents = 2

    def __init__(self, num_worlds: int, **kwargs) -> None:
        super().__init__(num_worlds, **kwargs)
        k = self.num_agents
        # agent-major (K, B), as the batched step keeps its positions: where plane 0 is set, and its base
        self._own_base_t = np.ascontiguousarray(self._own_plane_base.T)
        self._own_index_t = self._own_base_t.copy()
        self._senders = sender_index(k)
        # an observer's entries: its own cell on plane 0, then the other agents' goals on planes 1..K-1
        self._entry_planes = np.broadcast_to(np.arange(k), (k, k))
        self._entry_cells = np.concatenate([np.arange(k)[:, None], k + self._senders], axis=1)

    @property
    def num_planes(self) -> int:
        return self.num_agents + self.obstacle_planes

    def _obs_entries(self, worlds: np.ndarray | slice) -> tuple[np.ndarray, int]:
        layouts = np.concatenate([self.pos[worlds], self.goal[worlds]], axis=1)  # (W, 2K): starts, then goals
        return self.obs_index(self._entry_planes, layouts[:, self._entry_cells], worlds), 1

    def _on_place(self, worlds: np.ndarray | slice) -> None:
        self._own_index_t[:, worlds] = self._own_base_t[:, worlds] + self.pos[worlds].T

    def _write_step_obs(self, prev_pos: np.ndarray) -> None:
        old_index = self._own_index_t
        self._own_index_t = self._own_base_t + (self.pos.T if self._pos_t is None else self._pos_t)
        move_one_hots(self._obs_flat, old_index, self._own_index_t)

    def _single_world_state(self, world) -> None:
        world.own_base = self._own_plane_base[0].tolist()

    def _write_step_obs_one(self, prev: list[int], pos: list[int], world) -> None:
        obs, one, zero, own_base = world.obs_view, world.one, world.zero, world.own_base
        for i in range(len(pos)):  # indices: cheaper than a zip of three lists at K = 2
            before, after = prev[i], pos[i]
            if before != after:
                base = own_base[i]
                obs[base + before] = zero
                obs[base + after] = one

    def _after_single_world_steps(self) -> None:
        super()._after_single_world_steps()
        self._own_index_t = self._own_base_t + self.pos.T


class HiddenGoal(GridParallelEnv):
    """Hidden-goal path-finding: each agent sees the other agents' goals but not its own, so it must be told.

    ## Agents
    ``agent_0`` … ``agent_{K-1}`` (``num_agents`` = K ≥ 2, default 2). All leave ``env.agents`` together.

    ## Actions
    ``Discrete(5)``: 0 stay, 1 north (row − 1), 2 east (col + 1), 3 south (row + 1), 4 west (col − 1). Moves resolve
    one agent at a time in agent order; a move off the grid or into an occupied cell is blocked.

    ## Observations
    ``Box(0, 1, (K, size, size), obs_dtype)``, one-hot planes: plane 0 the agent's own position; planes 1..K−1 the
    goal of every other agent, in agent order skipping self. An agent never sees its own goal nor the other agents.
    ``state()``: ``(2K, size, size)``, every agent's position plane then goal plane, in agent order.

    ## Rewards
    Per agent and step: stay 0 on its goal, else ``idle_penalty`` (−0.4); blocked move ``blocked_penalty`` (−0.4);
    move onto its goal ``goal_reward`` (0); any other move ``move_penalty + progress_bonus · (d_before − d_after)``
    (−0.3 + 0.2 Δd), d the Manhattan distance to the goal. With ``shared_reward`` (default) every agent gets the team
    sum.

    ## Episode end
    Terminates when every agent stands on its own goal; truncates after ``max_cycles`` (default 256) steps.

    ## Arguments
    ``size`` (10), ``num_agents`` (2), ``max_cycles`` (256), ``idle_penalty``, ``blocked_penalty``,
    ``move_penalty``, ``progress_bonus``, ``goal_reward``, ``shared_reward`` (True), ``obs_dtype`` ("float32",
    "uint8" or "bool"), ``render_mode`` (None, "rgb_array", "ansi", "human").

    ## Version history
    v0: first release, the rules of the paper's original code.

    Example:
        >>> env = HiddenGoal(size=5)
        >>> obs, infos = env.reset(seed=0)
        >>> obs["agent_0"].shape
        (2, 5, 5)
    """

    world_class = HiddenGoalWorld
    metadata: ClassVar[dict] = {**GridParallelEnv.metadata, "name": "commgrid/HiddenGoal-v0"}
