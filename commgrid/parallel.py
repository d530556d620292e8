"""The PettingZoo ``ParallelEnv`` face: one world (B = 1) of a :class:`~commgrid.core.GridWorld`."""

from __future__ import annotations

import functools
import numbers
import operator
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from commgrid.core import NUM_ACTIONS, GridWorld, make_world
from wrappers._checks import check_seed

__all__ = ["GridParallelEnv", "action_picker", "observation_box", "validate_actions"]


def observation_box(world: GridWorld) -> spaces.Box:
    """The observation space of one agent of ``world``: (C, size, size) planes of 0 and 1 in its ``obs_dtype``."""
    return spaces.Box(0, 1, (world.num_planes, world.size, world.size), world.obs_dtype)


def state_box(world: GridWorld) -> spaces.Box:
    """The space of ``world``'s global state: (2K (+1 obstacle map), size, size) planes in its ``obs_dtype``."""
    return spaces.Box(0, 1, (2 * world.num_agents + world.obstacle_planes, world.size, world.size), world.obs_dtype)


def validate_actions(actions: dict, agents: list[str]) -> list[int]:
    """Return the actions of ``agents`` in order, raising a clear error for a missing, extra or bad action.

    Args:
        actions: agent name → action in ``Discrete(5)``.
        agents: the live agents.

    Example:
        >>> validate_actions({"agent_0": 1, "agent_1": np.int64(4)}, ["agent_0", "agent_1"])
        [1, 4]
    """
    return list(_moves(actions, agents, action_picker(agents)))


def action_picker(agents: Sequence[str]) -> Callable[[dict], tuple]:
    """A getter of the actions of ``agents`` (at least one), in order, from an action dict: a tuple, or KeyError.

    Example:
        >>> action_picker(["agent_1", "agent_0"])({"agent_0": 3, "agent_1": 4})
        (4, 3)
    """
    if len(agents) == 1:
        return functools.partial(_pick_one, agents[0])
    return operator.itemgetter(*agents)


def _pick_one(agent: str, actions: dict) -> tuple:
    return (actions[agent],)


def _moves(actions: dict, agents: list[str], pick: Callable[[dict], tuple]) -> tuple | list:
    """:func:`validate_actions` with the getter of ``agents``' actions made once (an ``itemgetter`` picks two in one C
    call, 91 ns against a comprehension's 232); the moves come back as a tuple, or a list if some were converted."""
    if not isinstance(actions, dict):
        raise TypeError(f"actions must be a dict of agent name to action, got {type(actions).__name__}")
    try:
        out = pick(actions)
    except KeyError:
        out = None
    if out is None or len(actions) != len(agents):
        raise ValueError(f"actions must name exactly the live agents {agents}, got {sorted(map(str, actions))}")
    for action in out:
        if type(action) is not int or not 0 <= action < NUM_ACTIONS:
            return _checked_actions(list(out), agents)  # numpy integers to convert, or an action to refuse
    return out


def _checked_actions(actions: list, agents: list[str]) -> list[int]:
    """The actions as Python ints in [0, NUM_ACTIONS), converting numpy integers; TypeError or ValueError else."""
    for i, action in enumerate(actions):
        if type(action) is not int:
            actions[i] = action = _as_int_action(agents[i], action)
        if not 0 <= action < NUM_ACTIONS:
            raise ValueError(f"action of {agents[i]} must be in [0, {NUM_ACTIONS}), got {action!r}")
    return actions


def _as_int_action(agent: str, action: object) -> int:
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action.item()
    if isinstance(action, bool | np.bool_) or not isinstance(action, numbers.Integral):
        raise TypeError(f"action of {agent} must be an int in [0, {NUM_ACTIONS}), got {action!r}")
    return int(action)


class GridParallelEnv(ParallelEnv):
    """A PettingZoo ParallelEnv over one world of a task; subclasses set :attr:`world_class` and a spec docstring.

    Args:
        render_mode: None, "rgb_array" (H×W×3 uint8), "ansi" (text) or "human" (prints the text grid).
        **kwargs: the task's arguments (``size``, ``num_agents``, ``max_cycles``, reward constants,
            ``shared_reward``, ``obs_dtype`` and task-specific ones such as ``sensor_range``).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array", "ansi", "human"],
        "render_fps": 4,
        "is_parallelizable": True,
    }
    world_class: ClassVar[type[GridWorld]]

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.world = make_world(self.world_class, 1, **kwargs)
        world = self.world
        self._world_obs = world.obs[0]  # the world writes its observations in place
        self.possible_agents = [f"agent_{i}" for i in range(world.num_agents)]
        self.agents: list[str] = []
        self._agent_index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._pick_actions = action_picker(self.possible_agents)  # the live agents are all or none of them
        action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_spaces = dict.fromkeys(self.possible_agents, observation_box(world))
        self.action_spaces = dict.fromkeys(self.possible_agents, action_space)
        self.state_space = state_box(world)
        self._shared = world.shared_reward
        self._rng: np.random.Generator | None = None

    def __getstate__(self) -> dict:
        # the view of the world's observations would pickle as a detached copy: rebuild it on load
        return {key: value for key, value in self.__dict__.items() if key != "_world_obs"}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._world_obs = self.world.obs[0]

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self.action_spaces[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._agent_index:
            raise ValueError(f"unknown agent {agent!r}; expected one of {self.possible_agents}")
        return agent

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``seed`` re-seeds the env's one generator, otherwise it continues.

        Raises:
            TypeError, ValueError: for a seed that is not None or an int in [0, 2**64 - 1], before anything changes.
        """
        seed = check_seed("seed", seed)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self.world.reset(self._rng)
        self.agents = list(self.possible_agents)
        return self._observations(), {agent: {} for agent in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        """Advance one step with an action for every live agent."""
        agents = self.agents
        if not agents:
            raise ValueError("step() called with no live agents; call reset() first")
        agent_rewards, team, terminated, truncated = self.world.step_one(_moves(actions, agents, self._pick_actions))
        shared = self._shared
        # one loop over indices fills the five dicts: ~0.9 µs less than dict.fromkeys, zip and a comprehension, an
        # eighth of a two-agent step, and ~180 instructions less than a zip of the three lists (counted)
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        agent_observations = self._world_obs.copy()
        for i in range(len(agents)):
            agent = agents[i]
            observations[agent] = agent_observations[i]
            rewards[agent] = team if shared else agent_rewards[i]
            terminations[agent] = terminated
            truncations[agent] = truncated
            infos[agent] = {}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _observations(self) -> dict[str, np.ndarray]:
        return dict(zip(self.agents, self._world_obs.copy()))

    def state(self) -> np.ndarray:
        """The global state: every agent's position plane then goal plane, (2K, size, size) in ``obs_dtype``."""
        return self.world.state()[0]

    def agent_positions(self) -> dict[str, tuple[int, int]]:
        """Agent name → (row, col), for channels whose noise depends on where agents are."""
        return {agent: (int(r), int(c)) for agent, (r, c) in zip(self.possible_agents, self.world.positions()[0])}

    def render(self) -> np.ndarray | str | None:
        """Draw the world in :attr:`render_mode` (None when no mode was set)."""
        from commgrid import rendering

        world = self.world
        sensor_range = getattr(world, "sensor_range", None)
        obstacles = world.obstacles[0] if world.num_obstacles else None
        if self.render_mode == "rgb_array":
            return rendering.render_rgb(world.size, world.pos[0], world.goal[0], sensor_range=sensor_range,
                                        obstacles=obstacles)
        text = rendering.render_ansi(world.size, world.pos[0], world.goal[0], obstacles)
        if self.render_mode == "human":
            print(text)
            return None
        return text if self.render_mode == "ansi" else None

    def close(self) -> None:
        """Nothing to release."""
