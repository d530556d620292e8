"""The RCL facade: build the SB3 model over commgrid's batched comm face, train it, act, save and load it."""

from __future__ import annotations

import contextlib
import os
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.vec_env import VecEnv

import commgrid
from baselines.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from baselines.rcl.callbacks import RCLMetricsCallback
from baselines.rcl.extractors import GridCommExtractor, StateExtractor
from baselines.rcl.learners import ALGORITHM_CLASSES
from baselines.rcl.parallel import ParallelPolicy
from baselines.rcl.policies import RCLPolicy, RecurrentRCLPolicy
from baselines.rcl.randomness import PrivateRandomness
from baselines.rcl.serialization import (
    decode_classes,
    encode_classes,
    env_kwargs_from_json,
    env_kwargs_to_json,
    space_from_json,
    space_to_json,
)
from baselines.sb3_vecenv import CommVecEnv
from baselines.snapshot import capture_state, restore_state
from baselines.threads import torch_threads
from wrappers._checks import check_choice, check_real, check_seed, positive_int
from wrappers.vector import VectorCommChannel

__all__ = ["ALGOS", "CHECKPOINT_KIND", "DEFAULT_N_ENVS", "RCL"]

ALGOS = ("ppo", "a2c")
DEFAULT_N_ENVS = 16
CHECKPOINT_KIND = "RCL"
_FORMAT = 1
_ZIP_MAGIC = b"PK\x03\x04"
_ENTROPY_WEIGHTS = ("move_entropy_weight", "message_entropy_weight")
_UNBOUNDED_STEPS = 2**40  # steps of the batch for an episode budget alone: never reached


def _algo_class(algo: Any, recurrent: bool) -> type:
    algo = check_choice("algo", algo, ALGOS)
    if recurrent and algo != "ppo":
        raise ValueError(f"recurrent=True needs algo='ppo' (sb3-contrib has only RecurrentPPO), got algo={algo!r}")
    return ALGORITHM_CLASSES[(algo, bool(recurrent))]


def _default_algo_kwargs(algo: str) -> dict[str, Any]:
    """RCL's defaults: the paper's γ = 0.95 and 128-step rollouts (PPO), SB3's defaults otherwise."""
    if algo == "ppo":
        return {"gamma": 0.95, "n_steps": 128, "n_epochs": 4}
    return {"gamma": 0.95, "n_steps": 16}


def _default_policy_kwargs(centralised_critic: bool, recurrent: bool) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "features_extractor_class": GridCommExtractor,
        "critic_extractor_class": StateExtractor if centralised_critic else GridCommExtractor,
        "net_arch": {"pi": [], "vf": []},
    }
    if recurrent:
        kwargs["lstm_hidden_size"] = 128
    return kwargs


def _derived_seed(seed: int | None, *key: int) -> int:
    """A 63-bit seed derived from ``seed`` and ``key`` (fresh OS entropy when ``seed`` is None)."""
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1, dtype=np.uint64)[0] >> 1)


class RCL:
    """Reinforced communication learning: PPO or A2C (SB3) with message bits as actions, one shared policy.

    ``RCL(env, ...)`` builds a :class:`baselines.sb3_vecenv.CommVecEnv` (N worlds × K agents = N·K SB3 slots) and an
    SB3 model whose actor (:class:`~baselines.rcl.extractors.GridCommExtractor`) sees only the agent's observation
    and received messages, and whose critic (:class:`~baselines.rcl.extractors.StateExtractor`) sees the global state
    from the agent's vantage.

    Budgets: ``learn(t)`` trains exactly ``t`` env-steps (steps of one world) when ``t`` is a multiple of N; otherwise
    the largest multiple of N below ``t`` plus what earlier calls left over (every world steps together), so a sequence
    of calls trains the largest multiple of N not above their sum. Rollouts are ``n_steps`` long except a call's last,
    which collects only the steps its budget leaves (see :mod:`baselines.rcl.learners`); a budget below one rollout
    thus trains one short rollout instead of a whole one (so ``learn(a); learn(b)`` is not ``learn(a + b)`` unless
    ``a`` is a multiple of the rollout ``n_steps·N``). SB3's own counter (``model.num_timesteps``,
    ``time/total_timesteps`` in its logs) counts slots, K per env-step; :attr:`num_timesteps` counts env-steps.

    Entropy bonus: ``ent_coef`` weighs the move's entropy and ``message_ent_coef`` the message bits' (default 0, as
    in the paper's original code); SB3's ``train/entropy_loss`` logs minus their weighted sum.

    No communication (``no_comm=True``): the policy has no message actions (``MultiDiscrete([5])``); the env sends
    all-zero messages and every received message given to the policy is replaced by zeros, so nothing passes between
    agents even over a noisy channel; ``predict`` returns all-False messages.

    Randomness: RCL leaves the global python, numpy and torch generators as they were. SB3 draws from numpy's and
    torch's (weight initialisation, action sampling, minibatch shuffling), so RCL swaps in its own copies of their
    states around SB3's construction and training and puts the caller's back after
    (:class:`~baselines.rcl.randomness.PrivateRandomness`; callbacks run inside, on RCL's copies); SB3 never gets the
    seed, so it never reseeds them or python's. The sampled :meth:`predict` draws from RCL's own ``torch.Generator``.
    ``seed`` derives all of them and seeds the env's first reset; the same seed gives the same parameters and actions,
    whatever the caller does with the global generators. (CPU generators: on a CUDA device, torch's CUDA generators
    are not isolated.)

    Threads: torch runs with ``num_threads`` threads inside ``learn`` and ``predict`` (the previous count is restored
    after); small networks on 2 cores run fastest single-threaded. ``None`` leaves torch's setting alone.

    Args:
        env: a comm id of :data:`commgrid.ALL_COMM_IDS` (built with ``commgrid.make_vector(env, n_envs,
            **env_kwargs)``) or a :class:`wrappers.VectorCommChannel`.
        algo: ``"ppo"`` or ``"a2c"``.
        recurrent: use sb3-contrib's ``RecurrentPPO`` with an LSTM policy (for the search task; PPO only).
        n_envs: number of worlds N (default 16 for an id; for a VectorCommChannel, None or its ``num_envs``).
        seed: None or an int in [0, 2⁶⁴ − 1].
        policy_kwargs: merged over RCL's defaults (``features_extractor_class=GridCommExtractor``,
            ``critic_extractor_class=StateExtractor``, ``net_arch={"pi": [], "vf": []}``: the heads sit on the
            extractors' last layer as in the paper; ``lstm_hidden_size=128`` when recurrent).
        verbose: SB3 verbosity.
        tensorboard_log: SB3 tensorboard folder, or None.
        no_comm: the no-communication baseline (see above).
        centralised_critic: give the critic the global state; otherwise it reads the actor's inputs.
        env_kwargs: keyword arguments for ``commgrid.make_vector`` (only with an id).
        num_threads: torch threads during ``learn``/``predict`` (default 1), or None.
        device: torch device.
        ent_coef: entropy coefficient of the move (the paper's 0.01).
        message_ent_coef: entropy coefficient of the message bits, summed over the bits (the original code's 0).
        **algo_kwargs: SB3 algorithm arguments over RCL's defaults (γ = 0.95; PPO ``n_steps=128``, ``n_epochs=4``
            and ``batch_size`` an eighth of the rollout ``n_steps·N·K``, i.e. 512 for 16 worlds of 2 agents, or the
            whole rollout if 8 does not divide it; A2C ``n_steps=16``).

    Raises:
        TypeError: for an ``env``, ``algo``, seed or number of another type.
        ValueError: for an unknown ``algo`` or id, recurrent A2C, bad sizes, or arguments that do not fit ``env``.

    Example:
        >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=2, seed=0, env_kwargs={"size": 5, "message_bits": 4},
        ...             policy_kwargs={"features_extractor_kwargs": {"conv_channels": 4, "features_dim": 16}},
        ...             n_steps=8, batch_size=16)
        >>> model.learn(10).num_timesteps  # 5 steps of the 2 worlds: one short rollout
        10
        >>> obs, _ = model.env.venv.reset(seed=1)
        >>> action, _ = model.predict(obs, deterministic=True)
        >>> action["action"].shape, action["message"].shape, action["message"].dtype
        ((2, 2), (2, 2, 4), dtype('bool'))
        >>> RCL("commgrid/HiddenGoalComm-v0", algo="sac")
        Traceback (most recent call last):
        ...
        ValueError: algo must be one of 'ppo', 'a2c', got 'sac'
    """

    def __init__(
        self,
        env: str | VectorCommChannel,
        algo: str = "ppo",
        recurrent: bool = False,
        n_envs: int | None = None,
        seed: int | None = None,
        policy_kwargs: Mapping[str, Any] | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        no_comm: bool = False,
        centralised_critic: bool = True,
        env_kwargs: Mapping[str, Any] | None = None,
        num_threads: int | None = 1,
        device: str = "cpu",
        ent_coef: float = 0.01,
        message_ent_coef: float = 0.0,
        **algo_kwargs: Any,
    ) -> None:
        _algo_class(algo, recurrent)
        clash = sorted(set(_ENTROPY_WEIGHTS) & set(policy_kwargs or {}))
        if clash:
            raise ValueError(f"policy_kwargs may not set {clash}: RCL sets them from ent_coef and message_ent_coef")
        self.config = {
            "algo": algo,
            "recurrent": bool(recurrent),
            "no_comm": bool(no_comm),
            "centralised_critic": bool(centralised_critic),
            "num_threads": None if num_threads is None else positive_int("num_threads", num_threads),
            "seed": check_seed("seed", seed),
            "ent_coef": check_real("ent_coef", ent_coef, minimum=0.0),
            "message_ent_coef": check_real("message_ent_coef", message_ent_coef, minimum=0.0),
            "verbose": verbose,
            "tensorboard_log": None if tensorboard_log is None else os.fspath(tensorboard_log),
            **_env_config(env, n_envs, env_kwargs),
        }
        self.env: CommVecEnv | None = _build_env(env, self.config)
        self.config.update(num_agents=self.env.num_agents, message_bits=self.env.message_bits)
        algo_settings = {**_default_algo_kwargs(algo), **algo_kwargs}
        if algo == "ppo" and "batch_size" not in algo_settings:
            rollout = algo_settings["n_steps"] * self.env.num_envs
            algo_settings["batch_size"] = rollout // 8 if rollout % 8 == 0 else rollout
        policy_settings = {**_default_policy_kwargs(centralised_critic, recurrent), **(policy_kwargs or {})}
        self._setup(self.env, policy_settings, algo_settings, device)

    def _setup(
        self, vec_env: VecEnv, policy_settings: dict[str, Any], algo_settings: dict[str, Any], device: str
    ) -> None:
        """Build the SB3 model on ``vec_env`` with RCL's own generators (derived from ``config["seed"]``)."""
        config = self.config
        seed = config["seed"]
        self.policy_settings, self.algo_settings = policy_settings, algo_settings
        self._randomness = PrivateRandomness(seed)
        self._predict_generator = th.Generator().manual_seed(_derived_seed(seed, 1))
        self._carried_env_steps = 0  # a budget left below one step of every world, for the next learn
        self._saved_episodes = 0
        policy_class = RecurrentRCLPolicy if config["recurrent"] else RCLPolicy
        entropy_weights = dict(zip(_ENTROPY_WEIGHTS, (config["ent_coef"], config["message_ent_coef"]), strict=True))
        with self._randomness.active(), torch_threads(config["num_threads"]):
            self.model = _algo_class(config["algo"], config["recurrent"])(
                policy_class,
                vec_env,
                policy_kwargs={**policy_settings, **entropy_weights},
                verbose=config["verbose"],
                tensorboard_log=config["tensorboard_log"],
                device=device,
                ent_coef=1.0,  # the policy weighs the move's and the bits' entropies itself
                **algo_settings,
            )
        window = self.model._stats_window_size  # SB3 makes its episode buffers at the first learn: make them now
        self.model.ep_info_buffer, self.model.ep_success_buffer = deque(maxlen=window), deque(maxlen=window)
        if seed is not None and isinstance(vec_env, CommVecEnv):
            vec_env.seed(seed)

    @property
    def num_agents(self) -> int:
        """K, agents per world."""
        return self.config["num_agents"]

    @property
    def num_timesteps(self) -> int:
        """Env-steps (steps of one world) trained so far."""
        return self.model.num_timesteps // self.num_agents

    @property
    def num_episodes(self) -> int:
        """Episodes (of whole worlds) finished in training so far."""
        return self._saved_episodes if self.env is None else self.env.episodes_finished

    @property
    def message_bits(self) -> int:
        """Bits each agent sends per step."""
        return self.config["message_bits"]

    @property
    def policy(self) -> RCLPolicy | RecurrentRCLPolicy:
        """The SB3 policy (actor and critic)."""
        return self.model.policy

    @property
    def logger(self) -> Any:
        """SB3's logger (set up at the first ``learn``)."""
        return self.model.logger

    def set_logger(self, logger: Any) -> None:
        """Log through ``logger`` (an SB3 ``Logger``, e.g. from ``stable_baselines3.common.logger.configure``).

        Args:
            logger: the logger.

        Example:
            >>> import tempfile
            >>> from stable_baselines3.common.logger import configure
            >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=1)
            >>> model.set_logger(configure(tempfile.mkdtemp(), ["csv"]))
        """
        self.model.set_logger(logger)

    def learn(
        self,
        total_timesteps: int | None = None,
        callback: Any = None,
        progress_bar: bool = False,
        log_interval: int = 1,
        total_episodes: int | None = None,
    ) -> RCL:
        """Train for ``total_timesteps`` more env-steps (world-steps), exactly, and/or ``total_episodes`` more episodes.

        With ``total_timesteps``, the budget is trained exactly (see the class's "Budgets"). With ``total_episodes``,
        training stops at the first update (rollout boundary) by which that many more episodes have finished (so it
        overshoots by the episodes of one rollout at most); :attr:`num_episodes` is the exact count. With both, it
        stops at whichever comes first.

        Args:
            total_timesteps: env-steps to add (≥ 1), or None.
            callback: an SB3 callback, a callable ``(locals, globals) -> bool`` (SB3's convention), an object with
                ``on_step()`` that is called once per update with the RCL (as the trainers' callbacks, e.g.
                :class:`baselines.callbacks.PeriodicCheckpoint`: it gets ``init_callback(rcl)`` first; False stops
                training at that update; a checkpoint saved there resumes exactly), or a list of these; they run
                beside RCL's :class:`~baselines.rcl.callbacks.RCLMetricsCallback`.
            progress_bar: show SB3's progress bar (of env-steps: unbounded with an episode budget alone).
            log_interval: write the logs every this many rollouts (SB3's A2C default of 100 suits its 5-step
                rollouts, not RCL's).
            total_episodes: finished episodes (of whole worlds) to add (≥ 1), or None.

        Returns:
            self.

        Raises:
            TypeError / ValueError: for a budget or interval that is not a positive int, or no budget at all.
            ValueError: for a model loaded without an env.

        Example:
            >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=2, env_kwargs={"size": 5}, n_steps=4, batch_size=8)
            >>> model.learn(7).num_timesteps, model.learn(1).num_timesteps  # 3 steps of 2 worlds, then the 4th
            (6, 8)
            >>> model.learn(total_episodes=3).num_episodes >= 3
            True
        """
        if total_timesteps is None and total_episodes is None:
            raise ValueError("learn needs a budget: total_timesteps, total_episodes or both, got neither")
        if total_timesteps is not None:
            total_timesteps = positive_int("total_timesteps", total_timesteps)
        if total_episodes is not None:
            total_episodes = positive_int("total_episodes", total_episodes)
        log_interval = positive_int("log_interval", log_interval)
        if self.env is None:
            raise ValueError("this RCL has no env (loaded without one); load it again with env=...")
        if total_timesteps is None:
            batch_steps, carried = _UNBOUNDED_STEPS, self._carried_env_steps
        else:
            batch_steps, carried = divmod(self._carried_env_steps + total_timesteps, self.env.num_worlds)
        if batch_steps == 0:
            self._carried_env_steps = carried
            return self
        callbacks: list[BaseCallback] = [RCLMetricsCallback(self.env)]
        per_update = []
        for item in callback if isinstance(callback, list | tuple) else [] if callback is None else [callback]:
            if isinstance(item, BaseCallback):
                callbacks.append(item)
            elif hasattr(item, "on_step"):
                per_update.append(item)
            elif callable(item):
                callbacks.append(ConvertCallback(item))
            else:
                raise TypeError(
                    f"callback must be an SB3 callback, an object with on_step() or a callable, got {item!r}"
                )
        name = f"RCL_{self.config['algo']}{'_lstm' if self.config['recurrent'] else ''}"
        target = None if total_episodes is None else self.env.episodes_finished + total_episodes
        hooks = _UpdateHooks(self, per_update, target)
        self.model.stop_before_rollout = hooks.before_rollout
        try:
            with self._randomness.active(), torch_threads(self.config["num_threads"]):
                self.model.learn(
                    batch_steps * self.env.num_envs,
                    callback=CallbackList(callbacks),
                    progress_bar=progress_bar,
                    log_interval=log_interval,
                    reset_num_timesteps=False,
                    tb_log_name=name,
                )
            hooks.after_last_update()
        finally:
            self.model.stop_before_rollout = None
        self._carried_env_steps = carried
        return self

    def predict(
        self,
        obs: Mapping[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """Act for every agent of N worlds from the batched comm face's observation (no global state needed).

        Sampled actions (``deterministic=False``) come from the RCL's own generator, never torch's global one: two
        RCLs built with one seed sample the same actions for the same calls.

        Args:
            obs: ``{"observation": (N, K, C, S, S), "messages": (N, K, (K-1)·bits)}`` as
                :class:`wrappers.VectorCommChannel` returns it (other keys are ignored).
            state: the recurrent policy's LSTM state returned by the previous call (None at the start).
            episode_start: (N,) bool, worlds whose episode starts at this observation (recurrent policy only;
                resets their LSTM state).
            deterministic: take the most likely move and bits.

        Returns:
            ``({"action": (N, K) int64, "message": (N, K, bits) bool}, state)``.

        Raises:
            ValueError: for missing keys or shapes that do not fit the policy.

        Example:
            >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=1, env_kwargs={"size": 5})
            >>> obs, _ = commgrid.make_vector("commgrid/HiddenGoalComm-v0", 3, size=5).reset(seed=0)
            >>> model.predict(obs)[0]["action"].shape
            (3, 2)
        """
        return self.act(obs, state, episode_start, deterministic, self._predict_generator)

    def act(
        self,
        obs: Mapping[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None,
        episode_start: np.ndarray | None,
        deterministic: bool,
        generator: th.Generator,
    ) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """:meth:`predict`, sampling from ``generator`` (a :class:`ParallelPolicy` passes its own)."""
        slot_obs, worlds = self._slot_obs(obs)
        k = self.num_agents
        if episode_start is not None:
            episode_start = np.asarray(episode_start, dtype=bool)
            if episode_start.shape != (worlds,):
                raise ValueError(f"episode_start must have shape ({worlds},), got {episode_start.shape}")
            episode_start = np.repeat(episode_start, k)
        distribution = self.policy.action_dist
        # SB3's predict draws nothing but the sampled actions, which come from ``generator``: no swap needed
        with torch_threads(self.config["num_threads"]):
            distribution.generator = generator
            try:
                actions, state = self.model.predict(slot_obs, state, episode_start, deterministic)
            finally:
                distribution.generator = None
        actions = actions.reshape(worlds, k, -1)
        if self.config["no_comm"]:
            messages = np.zeros((worlds, k, self.message_bits), dtype=bool)
        else:
            messages = actions[..., 1:].astype(bool)
        return {"action": actions[..., 0].astype(np.int64), "message": messages}, state

    def policy_for_parallel(
        self, agents: Sequence[str] | None = None, deterministic: bool = True, seed: int | None = None
    ) -> ParallelPolicy:
        """A policy that acts on a PettingZoo ``ParallelEnv``'s per-agent observation dicts (one world).

        Args:
            agents: the env's ``possible_agents`` (default ``agent_0`` … ``agent_{K-1}``), in agent order.
            deterministic: take the most likely move and bits; otherwise sample from the policy's own generator.
            seed: seed of that generator (None: OS entropy).

        Returns:
            A :class:`~baselines.rcl.parallel.ParallelPolicy`: ``reset()`` at each episode's start, then
            ``act(observations) -> actions`` every step.

        Example:
            >>> import pettingzoo
            >>> env = pettingzoo.make("parallel", "commgrid/HiddenGoalComm-v0", size=3)
            >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=1, seed=0, env_kwargs={"size": 3})
            >>> policy = model.policy_for_parallel(env.possible_agents)
            >>> observations, _ = env.reset(seed=0)
            >>> policy.reset()
            >>> actions = policy.act(observations)
            >>> sorted(actions), actions["agent_0"]["message"].shape
            (['agent_0', 'agent_1'], (40,))
        """
        agents = [f"agent_{i}" for i in range(self.num_agents)] if agents is None else agents
        return ParallelPolicy(self, agents, deterministic=deterministic, seed=seed)

    def _slot_obs(self, obs: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
        if not isinstance(obs, Mapping) or not {"observation", "messages"} <= set(obs):
            keys = list(obs) if isinstance(obs, Mapping) else type(obs).__name__
            raise ValueError(f"obs must be a dict with 'observation' and 'messages', got {keys}")
        space = self.model.observation_space
        observation, messages = np.asarray(obs["observation"]), np.asarray(obs["messages"])
        k = self.num_agents
        expected = {"observation": space["observation"].shape, "messages": space["messages"].shape}
        for key, array in (("observation", observation), ("messages", messages)):
            if array.ndim != 2 + len(expected[key]) or array.shape[1:] != (k, *expected[key]):
                raise ValueError(f"obs[{key!r}] must have shape (N, {k}, *{expected[key]}), got {array.shape}")
        if observation.shape[0] != messages.shape[0]:
            raise ValueError(f"obs arrays disagree on N: {observation.shape[0]} and {messages.shape[0]}")
        worlds = observation.shape[0]
        slot_messages = messages.reshape(worlds * k, -1)
        if self.config["no_comm"]:
            slot_messages = np.zeros_like(slot_messages)
        slot_observation = observation.reshape(worlds * k, *expected["observation"])
        return {"observation": slot_observation, "messages": slot_messages}, worlds

    def save(self, path: str | os.PathLike) -> Path:
        """Save weights, optimiser, settings, counters and generator states as a commgrid checkpoint.

        The file (:func:`baselines.checkpoint.save_checkpoint`, written atomically) holds JSON data and tensors only,
        sealed by a checksum; it is written to ``path`` exactly (no suffix is added; missing folders are made). Once
        the model has trained, the file also holds the run: the env's live state (worlds, generators, channel, through
        :mod:`baselines.snapshot`) and what SB3 carries between rollouts (the last observations, episode starts and
        LSTM states), so a loaded model trains on as if it had never stopped.

        Args:
            path: the file.

        Returns:
            The path written.

        Raises:
            TypeError: if a setting cannot be saved as data (a learning-rate schedule function, a custom class).

        Example:
            >>> import pathlib, tempfile
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "rcl.pt"
            >>> RCL("commgrid/HiddenGoalComm-v0", n_envs=1).save(path).exists()
            True
        """
        config = {**self.config, "env_kwargs": env_kwargs_to_json(self.config["env_kwargs"])}
        randomness, torch_random = self._randomness.to_json()  # as they are now, also when saved during learn
        meta = {
            "format": _FORMAT,
            "config": encode_classes(config, "config"),
            "policy_kwargs": encode_classes(self.policy_settings, "policy_kwargs"),
            "algo_kwargs": encode_classes(self.algo_settings, "algo_kwargs"),
            "spaces": {
                "observation": space_to_json(self.model.observation_space),
                "action": space_to_json(self.model.action_space),
            },
            "progress": {
                "num_timesteps": int(self.model.num_timesteps),
                "n_updates": int(self.model._n_updates),
                "episodes": int(self.num_episodes),
                "carried_env_steps": int(self._carried_env_steps),
                "recent_episodes": [
                    {key: float(value) for key, value in info.items() if key in ("r", "l", "t")}
                    for info in self.model.ep_info_buffer or ()
                ],
                "recent_successes": [bool(success) for success in self.model.ep_success_buffer or ()],
            },
            "randomness": randomness,
            "run": None,
        }
        tensors = {
            "policy": self.policy.state_dict(),
            "optimizer": self.policy.optimizer.state_dict(),
            "torch_random": torch_random,
            "predict_generator": self._predict_generator.get_state(),
        }
        if self.env is not None and self.model._last_obs is not None:
            meta["run"], tensors["run"] = self._capture_run()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return save_checkpoint(path, CHECKPOINT_KIND, meta, tensors)

    def _capture_run(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """The env's live state and SB3's carry-over between rollouts, as JSON data and tensors."""
        env_tree, env_arrays = capture_state(self.env)
        carry: dict[str, Any] = {
            "env": env_arrays,
            "last_obs": {key: th.from_numpy(np.array(value)) for key, value in self.model._last_obs.items()},
            "episode_starts": th.from_numpy(np.array(self.model._last_episode_starts, dtype=bool)),
        }
        lstm = getattr(self.model, "_last_lstm_states", None)
        if lstm is not None:
            carry["lstm"] = {"pi": list(lstm.pi), "vf": list(lstm.vf)}
        return {"env": env_tree}, carry

    def _restore_run(self, run: dict[str, Any], carry: dict[str, Any]) -> None:
        """Put the env and SB3's carry-over back as :meth:`save` found them."""
        restore_state(self.env, run["env"], carry["env"])
        last_obs = {key: value.numpy().copy() for key, value in carry["last_obs"].items()}
        if set(last_obs) != set(self.env.observation_space.spaces) or any(
            last_obs[key].shape != (self.env.num_envs, *space.shape)
            for key, space in self.env.observation_space.spaces.items()
        ):
            raise ValueError(
                f"the saved run's observations {_shapes(last_obs)} do not fit the env's {self.env.num_envs} slots of "
                f"{self.env.observation_space}"
            )
        self.model._last_obs = last_obs
        self.model._last_episode_starts = carry["episode_starts"].numpy().copy()
        if "lstm" in carry:
            self.model._last_lstm_states = RNNStates(
                tuple(state.clone() for state in carry["lstm"]["pi"]),
                tuple(state.clone() for state in carry["lstm"]["vf"]),
            )

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        env: str | VectorCommChannel | None = None,
        device: str = "cpu",
        resume: bool | None = None,
    ) -> RCL:
        """Load a model saved by :meth:`save`; nothing in the file is unpickled or run.

        Weights, optimiser, counters, generators and the last 100 training episodes' statistics are always restored.
        The run (the env's live state and SB3's carry-over) is restored when ``resume`` is True, or by default when
        the env is rebuilt from the file (``env`` is None); then ``learn`` continues bit for bit as if the model had
        never been saved. Otherwise training starts new episodes (seeded from the saved seed and the steps trained).

        Args:
            path: the saved file.
            env: the env to continue training on (a comm id or a VectorCommChannel); None rebuilds the saved id
                with its saved arguments, or, for a model trained on a VectorCommChannel, loads it without an env
                (``predict`` works, ``learn`` needs an env).
            device: torch device.
            resume: restore the run (True), start the env afresh (False), or decide as above (None).

        Returns:
            The RCL.

        Raises:
            CheckpointError: (a ValueError) naming the file, for a file that is not a whole RCL checkpoint: damaged,
                truncated, foreign, another trainer's, or a stable-baselines3 zip (RCL's format before checkpoints),
                which is refused unread because its ``:serialized:`` entries are pickles that can run code.
            ValueError: if ``env`` does not fit the model's spaces.

        Example:
            >>> import pathlib, tempfile
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "rcl.pt"
            >>> _ = RCL("commgrid/HiddenGoalNoisyComm-v0", n_envs=2, algo="a2c").save(path)
            >>> loaded = RCL.load(path)
            >>> loaded.config["algo"], loaded.env.num_worlds
            ('a2c', 2)
        """
        source = Path(path)
        _refuse_zip(source)
        checkpoint = load_checkpoint(source, kind=CHECKPOINT_KIND)
        with _file_errors(source):
            saved = _SavedModel.read(checkpoint.meta)
        resume = env is None if resume is None else bool(resume)
        self = cls.__new__(cls)
        self.config = saved.config_for(env)
        env = saved.config["env_id"] if env is None else env
        self.env = None if env is None else _build_env(env, self.config)
        if self.env is None:
            vec_env = _SpacesOnly(saved.observation_space, saved.action_space, self.config["n_envs"] * self.num_agents)
        else:
            saved.check_fits(self.env)
            self.config.update(num_agents=self.env.num_agents, message_bits=self.env.message_bits)
            vec_env = self.env
        self._setup(vec_env, saved.policy_settings, saved.algo_settings, device)
        with _file_errors(source):
            self._restore(saved.progress, saved.randomness, checkpoint.tensors)
            if resume and self.env is not None and saved.run is not None:
                self._restore_run(saved.run, checkpoint.tensors["run"])
            elif self.env is not None and self.config["seed"] is not None:  # new episodes, not the first ones again
                self.env.seed(_derived_seed(self.config["seed"], 2, self.model.num_timesteps))
        return self

    def _restore(self, progress: dict[str, Any], randomness: dict[str, Any], tensors: dict[str, Any]) -> None:
        with self._randomness.active():
            self.policy.load_state_dict(tensors["policy"])
            self.policy.optimizer.load_state_dict(tensors["optimizer"])
        self._randomness.load(randomness, tensors["torch_random"])
        self._predict_generator.set_state(tensors["predict_generator"])
        self.model.num_timesteps = int(progress["num_timesteps"])
        self.model._n_updates = int(progress["n_updates"])
        self._carried_env_steps = int(progress["carried_env_steps"])
        self._saved_episodes = int(progress["episodes"])
        window = self.model._stats_window_size
        self.model.ep_info_buffer = deque(
            ({"r": info["r"], "l": int(info["l"]), "t": info["t"]} for info in progress["recent_episodes"]), window
        )
        self.model.ep_success_buffer = deque((bool(success) for success in progress["recent_successes"]), window)
        if self.env is not None:
            self.env.episodes_finished = self._saved_episodes


class _UpdateHooks:
    """What RCL asks between an update and the next rollout: per-update callbacks, then the episode budget.

    SB3's loop alternates rollout and update; ``before_rollout`` runs at the start of each rollout, so after every
    update but a call's last, which :meth:`after_last_update` covers.
    """

    def __init__(self, model: RCL, per_update: list[Any], episode_target: int | None) -> None:
        self.model, self.per_update, self.episode_target = model, per_update, episode_target
        self.rollouts = self.noticed = 0
        self.stopped = False
        for item in per_update:
            if hasattr(item, "init_callback"):
                item.init_callback(model)

    def _notice_update(self) -> None:
        if self.noticed < self.rollouts:  # an update happened since the last notice
            self.noticed = self.rollouts
            for item in self.per_update:
                if item.on_step() is False:
                    self.stopped = True

    def before_rollout(self) -> bool:
        """True to stop training here (a callback said so, or the episode budget is reached)."""
        self._notice_update()
        if self.stopped or (
            self.episode_target is not None and self.model.env.episodes_finished >= self.episode_target
        ):
            return True
        self.rollouts += 1
        return False

    def after_last_update(self) -> None:
        """Tell the per-update callbacks about the call's last update."""
        self._notice_update()


@contextlib.contextmanager
def _file_errors(path: Path) -> Iterator[None]:
    """Report what a checksummed but unreadable checkpoint raises as one CheckpointError naming the file."""
    try:
        yield
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as error:
        raise CheckpointError(f"{path}: not a loadable RCL checkpoint ({type(error).__name__}: {error})") from None


@dataclass
class _SavedModel:
    """The data of an RCL checkpoint's header, decoded."""

    config: dict[str, Any]
    policy_settings: dict[str, Any]
    algo_settings: dict[str, Any]
    observation_space: spaces.Space
    action_space: spaces.Space
    progress: dict[str, Any]
    randomness: dict[str, Any]
    run: dict[str, Any] | None

    @classmethod
    def read(cls, meta: dict[str, Any]) -> _SavedModel:
        if meta["format"] != _FORMAT:
            raise ValueError(f"format {meta['format']!r}, this RCL reads format {_FORMAT}")
        config = decode_classes(meta["config"])
        config["env_kwargs"] = env_kwargs_from_json(config["env_kwargs"])
        return cls(
            config=config,
            policy_settings=decode_classes(meta["policy_kwargs"]),
            algo_settings=decode_classes(meta["algo_kwargs"]),
            observation_space=space_from_json(meta["spaces"]["observation"]),
            action_space=space_from_json(meta["spaces"]["action"]),
            progress=dict(meta["progress"]),
            randomness=dict(meta["randomness"]),
            run=meta["run"],
        )

    def config_for(self, env: Any) -> dict[str, Any]:
        """The saved configuration, with ``env``'s settings (a comm id or a VectorCommChannel) over the saved env's."""
        config = dict(self.config)
        if isinstance(env, str):
            env_kwargs = config["env_kwargs"] if env == config["env_id"] else None
            config.update(_env_config(env, config["n_envs"], env_kwargs))
        elif env is not None:
            config.update(_env_config(env, None, None))
        return config

    def check_fits(self, env: CommVecEnv) -> None:
        """Raise ValueError if ``env``'s spaces are not the saved ones."""
        if env.observation_space != self.observation_space or env.action_space != self.action_space:
            raise ValueError(
                f"env does not fit the model: it observes {env.observation_space} and acts in {env.action_space}; "
                f"the model was trained on {self.observation_space} and {self.action_space}"
            )


def _shapes(arrays: Mapping[str, np.ndarray]) -> dict[str, tuple[int, ...]]:
    return {key: tuple(value.shape) for key, value in arrays.items()}


def _refuse_zip(path: Path) -> None:
    """Refuse a zip (stable-baselines3's format) before anything reads it."""
    try:
        with path.open("rb") as handle:
            head = handle.read(len(_ZIP_MAGIC))
    except OSError:
        return  # load_checkpoint names the file and the reason
    if head == _ZIP_MAGIC:
        raise CheckpointError(
            f"{path}: a zip archive (stable-baselines3's format, used by RCL.save before checkpoints); RCL does not "
            "load it, because SB3 unpickles its ':serialized:' entries, which can run code. Retrain, or load it with "
            "stable-baselines3 yourself only if you trust where it came from."
        )


class _SpacesOnly(VecEnv):
    """A stand-in VecEnv with the saved spaces, for a model loaded without an env (it cannot step)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, num_envs: int) -> None:
        super().__init__(num_envs, observation_space, action_space)

    def _no_env(self, *args: Any, **kwargs: Any) -> Any:
        raise ValueError("this RCL has no env (loaded without one); load it again with env=...")

    reset = step_async = step_wait = set_attr = env_method = _no_env

    def close(self) -> None:
        """Nothing to close."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """``render_mode`` is None; nothing else exists."""
        if attr_name == "render_mode":
            return [None] * len(list(self._get_indices(indices)))
        raise AttributeError(attr_name)

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """Never wrapped."""
        return [False] * len(list(self._get_indices(indices)))


def _env_config(env: Any, n_envs: int | None, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """What :func:`_build_env` needs and :meth:`RCL.save` stores about the env."""
    if isinstance(env, str):
        if env not in commgrid.ALL_COMM_IDS:
            raise ValueError(f"env must be one of the comm ids {list(commgrid.ALL_COMM_IDS)}, got {env!r}")
        n_envs = DEFAULT_N_ENVS if n_envs is None else positive_int("n_envs", n_envs)
        return {"env_id": env, "env_kwargs": dict(env_kwargs or {}), "n_envs": n_envs}
    if isinstance(env, VectorCommChannel):
        if n_envs is not None and n_envs != env.num_envs:
            raise ValueError(f"n_envs={n_envs!r} disagrees with the VectorCommChannel's num_envs={env.num_envs}")
        if env_kwargs:
            raise ValueError(f"env_kwargs go with an env id, not a built VectorCommChannel, got {dict(env_kwargs)!r}")
        return {"env_id": None, "env_kwargs": {}, "n_envs": env.num_envs}
    raise TypeError(f"env must be a comm env id or a wrappers.VectorCommChannel, got {type(env).__name__}")


def _build_env(env: Any, config: Mapping[str, Any]) -> CommVecEnv:
    venv = env if isinstance(env, VectorCommChannel) else None
    if venv is None:
        venv = commgrid.make_vector(config["env_id"], config["n_envs"], **config["env_kwargs"])
    return CommVecEnv(venv, centralised_state=config["centralised_critic"], no_comm=config["no_comm"])
