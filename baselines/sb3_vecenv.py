"""Stable-Baselines3 VecEnv faces: one slot per agent per world over the batched comm face, and a supersuit fix.

:class:`CommVecEnv` turns a :class:`wrappers.VectorCommChannel` of N worlds and K agents into an SB3 ``VecEnv`` of
N·K slots (slot ``world * K + agent``), so one SB3 policy is shared by every agent (parameter sharing). Its
observation space is a flat ``Dict`` (SB3 takes no nested ones) holding the agent's own observation, the messages it
received and, for a centralised critic, the global state seen from the agent's vantage; its action space is
``MultiDiscrete([5] + [2] * bits)`` (SB3 takes no Dict actions): the move, then the message bits.

:class:`SupersuitVecEnv` (defined in :mod:`baselines.supersuit_vecenv`, loaded from here on first use so that RCL
never imports supersuit) is the minimal fix for the PettingZoo → supersuit → SB3 path.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from commgrid.state import vantage_plane_index
from wrappers._checks import check_seed, positive_int
from wrappers.routing import route
from wrappers.vector import VectorCommChannel

__all__ = ["CommVecEnv", "SupersuitVecEnv", "random_seed"]  # noqa: F822 (SupersuitVecEnv: module __getattr__)


def random_seed() -> int:
    """A fresh 32-bit seed from OS entropy (no global generator)."""
    return int(np.random.SeedSequence().generate_state(1)[0])


class CommVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a :class:`wrappers.VectorCommChannel`: one slot per agent per world.

    Slot ``world * K + agent`` carries agent ``agent`` of world ``world``. Observations (a flat ``Dict``):

    - ``"observation"``: ``Box(C, S, S)`` the agent's own observation planes;
    - ``"messages"``: ``MultiBinary((K-1)·bits)`` the bits it received this step, sender-major;
    - ``"state"`` (when ``centralised_state``): ``Box(2K, S, S)`` the global state from the agent's vantage: its own
      position and goal planes first, then every other agent's in agent order, then any plane every agent shares
      (e.g. an obstacle map; :func:`commgrid.state.vantage_plane_index`). Only a critic should read it.

    Actions: ``MultiDiscrete([5] + [2] * bits)``, the move then the bits the agent sends (with ``no_comm``:
    ``MultiDiscrete([5])``; the adapter then sends all-zero messages and replaces every received message by zeros,
    so no information passes between agents whatever the channel's noise does).

    ``step`` follows SB3's VecEnv protocol: ``dones`` is terminated or truncated per slot (all K slots of a world end
    together and auto-reset), every slot has its own info dict holding ``"TimeLimit.truncated"`` (truncated and not
    terminated); the slots of a finished world also hold ``"terminal_observation"`` (the last observation, with the
    last messages and state). The agent-0 slot of a finished world alone holds ``"episode"``
    ``{"r": team return, "l": length, "t": seconds since construction}`` and ``"is_success"`` (terminated on the
    goals), so SB3's episode buffers count every episode once.

    Seeding: the batch has one generator; ``seed(s)`` (what ``PPO(..., seed=s)`` calls) makes the next ``reset``
    reset the comm face with ``s`` (the first slot's seed of SB3's ``[s, s+1, ...]``).

    Channel counters, running totals since construction: :attr:`symbols_delivered` and :attr:`symbols_corrupted`
    count the delivered ``symbol_bits``-bit groups (per receiver and sender) and those that differ from what was sent;
    :attr:`episodes_finished` counts finished episodes (of whole worlds).

    Args:
        venv: the batched comm face (e.g. ``commgrid.make_vector("commgrid/HiddenGoalComm-v0", n)``), K ≥ 2.
        centralised_state: add the ``"state"`` key.
        no_comm: the no-communication baseline (see above).
        symbol_bits: bits per symbol for the corruption counters (a trailing shorter group counts as a symbol).

    Raises:
        TypeError: if ``venv`` is not a VectorCommChannel.
        ValueError: for fewer than 2 agents, an ``observation_layout`` other than ``"chw"`` or a bad
            ``symbol_bits``.

    Example:
        >>> import commgrid
        >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5, message_bits=4))
        >>> env.num_envs, env.action_space
        (6, MultiDiscrete([5 2 2 2 2]))
        >>> _ = env.seed(0)
        >>> obs = env.reset()
        >>> obs["observation"].shape, obs["messages"].shape, obs["state"].shape
        ((6, 2, 5, 5), (6, 4), (6, 4, 5, 5))
        >>> obs, rewards, dones, infos = env.step(np.zeros((6, 5), dtype=np.int64))
        >>> rewards.shape, dones.shape, len(infos)
        ((6,), (6,), 6)
    """

    def __init__(
        self,
        venv: VectorCommChannel,
        centralised_state: bool = True,
        no_comm: bool = False,
        symbol_bits: int = 4,
    ) -> None:
        if not isinstance(venv, VectorCommChannel):
            raise TypeError(f"venv must be a wrappers.VectorCommChannel, got {type(venv).__name__}")
        if venv.num_agents < 2:
            raise ValueError(f"CommVecEnv needs at least 2 agents to communicate, got num_agents={venv.num_agents}")
        layout = getattr(venv, "layout", "chw")
        if layout != "chw":
            raise ValueError(
                "CommVecEnv reads the grid planes channels-first (its vantage reordering and RCL's convolutions): "
                f"build the env with observation_layout='chw' (the default), got observation_layout={layout!r}"
            )
        symbol_bits = positive_int("symbol_bits", symbol_bits)
        self.venv = venv
        self.centralised_state = bool(centralised_state)
        self.no_comm = bool(no_comm)
        self.num_worlds = venv.num_envs
        self.num_agents = venv.num_agents
        self.message_bits = venv.message_bits
        self.num_moves = int(venv.single_action_space.n)
        k, bits = self.num_agents, self.message_bits
        received_bits = (k - 1) * bits
        observation_spaces: dict[str, spaces.Space] = {
            "observation": venv.single_observation_space,
            "messages": spaces.MultiBinary(received_bits),
        }
        if self.centralised_state:
            observation_spaces["state"] = venv.state_space
        action_space = spaces.MultiDiscrete([self.num_moves] + ([] if self.no_comm else [2] * bits))
        # planes after the 2K per-agent ones (e.g. an obstacle map) are shared and stay last from every vantage
        self._plane_index = vantage_plane_index(k, shared_planes=venv.state_space.shape[0] - 2 * k)
        self._symbol_starts = np.arange(0, bits, symbol_bits)
        self.symbol_bits = symbol_bits
        self.symbols_delivered = 0
        self.symbols_corrupted = 0
        self.episodes_finished = 0
        self._silence = np.zeros((self.num_worlds, k, bits), dtype=bool)
        self._start_time = time.perf_counter()
        self._actions: np.ndarray | None = None
        super().__init__(self.num_worlds * k, spaces.Dict(observation_spaces), action_space)

    # -- SB3 protocol --------------------------------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        """Reset every world (with the seed set by :meth:`seed`, if any) and return the slot observations.

        Returns:
            dict of arrays ``(N·K, ...)``.

        Raises:
            ValueError: if reset options were set (the comm face takes none).

        Example:
            >>> import commgrid
            >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5, message_bits=4))
            >>> int(env.reset()["messages"].sum())
            0
        """
        if any(self._options):
            raise ValueError(f"CommVecEnv takes no reset options, got {self._options[0]!r}")
        obs, _ = self.venv.reset(seed=self._seeds[0])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        state = self.venv.state() if self.centralised_state else None
        return self._slot_obs(obs["observation"], obs["messages"], state)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next :meth:`reset`; ``None`` draws a fresh seed from OS entropy.

        Args:
            seed: the seed.

        Returns:
            The per-slot seeds ``[seed, seed + 1, ...]`` (SB3's convention; the batch uses the first).

        Example:
            >>> import commgrid
            >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5, message_bits=4))
            >>> env.seed(7)[:2]
            [7, 8]
        """
        seed = random_seed() if check_seed("seed", seed) is None else int(seed)
        self._seeds = [seed + slot for slot in range(self.num_envs)]
        return self._seeds

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions ``(N·K, 1 + bits)`` (``(N·K, 1)`` with ``no_comm``) for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every world with the stored actions.

        Returns:
            ``(obs, rewards (N·K,) float32, dones (N·K,) bool, infos)`` as the class docstring describes.

        Raises:
            ValueError: before :meth:`step_async`, for actions of the wrong shape, or out-of-range values.
        """
        if self._actions is None:
            raise ValueError("step_wait() called without step_async()")
        actions, self._actions = self._split_actions(self._actions), None
        moves, messages = actions
        obs, rewards, terminated, truncated, info = self.venv.step(moves, messages)
        self._count_symbols(messages, obs["messages"], info)
        state = self.venv.state() if self.centralised_state else None
        slot_obs = self._slot_obs(obs["observation"], obs["messages"], state)
        done = terminated | truncated
        infos = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        if "final_index" in info:
            self._fill_final_infos(infos, info, truncated & ~terminated)
        dones = np.repeat(done, self.num_agents)
        return slot_obs, rewards.reshape(-1).astype(np.float32), dones, infos

    def close(self) -> None:
        """Close the comm face if it has a ``close``."""
        close = getattr(self.venv, "close", None)
        if callable(close):
            close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Read an attribute of the shared comm face (forwarded to its batched env), once per requested slot.

        Args:
            attr_name: the attribute; ``"render_mode"`` is None (the batched faces do not render).
            indices: slots (all when None).

        Returns:
            The value, repeated for each slot.

        Example:
            >>> import commgrid
            >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5, message_bits=4))
            >>> env.get_attr("message_bits", [0, 1])
            [4, 4]
        """
        slots = self._slots(indices)
        if attr_name == "render_mode" and not hasattr(self.venv, attr_name):
            return [None] * len(slots)
        return [getattr(self.venv, attr_name)] * len(slots)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the object of the comm face's chain that defines it (the comm face if none does).

        Every slot shares that one object, so ``indices`` must cover every slot.

        Raises:
            ValueError: if ``indices`` leaves slots out.
        """
        slots = self._slots(indices)
        if sorted(set(slots)) != list(range(self.num_envs)):
            raise ValueError(
                f"every slot shares one batched env, so set_attr needs all {self.num_envs} slots, "
                f"got indices {indices!r}"
            )
        target = next((env for env in self._chain() if _defines(env, attr_name)), self.venv)
        setattr(target, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the shared comm face once and return its result for each requested slot.

        Example:
            >>> import commgrid
            >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5, message_bits=4))
            >>> _ = env.reset()
            >>> env.env_method("state", indices=[0])[0].shape
            (3, 4, 5, 5)
        """
        slots = self._slots(indices)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(slots)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether any object of the comm face's chain (comm face, batched env, ...) is a ``wrapper_class``."""
        wrapped = any(isinstance(env, wrapper_class) for env in self._chain())
        return [wrapped] * len(self._slots(indices))

    # -- helpers -------------------------------------------------------------------------------------------------

    def _chain(self) -> Iterable[Any]:
        env = self.venv
        while env is not None:
            yield env
            env = vars(env).get("venv")

    def _slots(self, indices: VecEnvIndices) -> list[int]:
        slots = [int(i) for i in self._get_indices(indices)]
        bad = [i for i in slots if not 0 <= i < self.num_envs]
        if bad:
            raise ValueError(f"slot indices must be in [0, {self.num_envs}), got {bad}")
        return slots

    def _split_actions(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        actions = np.asarray(actions)
        width = int(self.action_space.nvec.size)
        if actions.shape != (self.num_envs, width):
            raise ValueError(f"actions must have shape ({self.num_envs}, {width}), got {actions.shape}")
        actions = actions.reshape(self.num_worlds, self.num_agents, width)
        messages = self._silence if self.no_comm else actions[..., 1:]
        return actions[..., 0], messages

    def _vantage(self, state: np.ndarray) -> np.ndarray:
        """(W, 2K, S, S) global states → (W·K, 2K, S, S), each agent's planes first."""
        return state[:, self._plane_index].reshape(-1, *state.shape[1:])

    def _slot_obs(
        self, observation: np.ndarray, messages: np.ndarray, state: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        """Fresh per-slot arrays (the comm face's buffers are live and change at the next step)."""
        messages = messages.reshape(-1, messages.shape[-1])
        obs = {
            "observation": observation.reshape(-1, *observation.shape[2:]).copy(),
            "messages": np.zeros_like(messages) if self.no_comm else messages.copy(),
        }
        if state is not None:
            obs["state"] = self._vantage(state)
        return obs

    def _fill_final_infos(self, infos: list[dict], info: dict, truncation_only: np.ndarray) -> None:
        index = info["final_index"]
        self.episodes_finished += len(index)
        k = self.num_agents
        final_state = info["final_state"] if self.centralised_state else None
        final = self._slot_obs(info["final_obs"], info["final_messages"], final_state)
        episode = info["episode"]
        elapsed = round(time.perf_counter() - self._start_time, 6)
        for d, world in enumerate(index.tolist()):
            time_limit = bool(truncation_only[world])
            for agent in range(k):
                row = d * k + agent
                slot_info = infos[world * k + agent]
                slot_info["TimeLimit.truncated"] = time_limit
                slot_info["terminal_observation"] = {key: value[row] for key, value in final.items()}
            first = infos[world * k]
            first["episode"] = {
                "r": float(episode["team_return"][d]),
                "l": int(episode["length"][d]),
                "t": elapsed,
            }
            first["is_success"] = bool(episode["success"][d])

    def _count_symbols(self, sent: np.ndarray, received: np.ndarray, info: dict) -> None:
        """Add this step's delivered and corrupted symbols to the running totals."""
        n, k, bits = self.num_worlds, self.num_agents, self.message_bits
        symbols = len(self._symbol_starts)
        self.symbols_delivered += n * k * (k - 1) * symbols
        if self.venv.noise is None:
            return
        if "final_index" in info:
            received = received.copy()
            received[info["final_index"]] = info["final_messages"]
        wrong = route(sent != 0) ^ received.view(bool).reshape(n, k, k - 1, bits)
        self.symbols_corrupted += int(np.count_nonzero(np.logical_or.reduceat(wrong, self._symbol_starts, axis=-1)))


def _defines(env: Any, name: str) -> bool:
    """Whether ``env`` itself (not through ``__getattr__`` forwarding) has ``name``."""
    return name in vars(env) or hasattr(type(env), name)


def __getattr__(name: str) -> Any:
    if name == "SupersuitVecEnv":  # supersuit loads only when its adapter is used
        from baselines.supersuit_vecenv import SupersuitVecEnv

        return SupersuitVecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
