"""The paper's differentiable-through-the-channel trainer: synchronous advantage actor-critic over N batched worlds.

Within a rollout of T steps, receiver j's message input at t+1 is the estimator's decoding of what sender i's actor
output at t, and it stays in the autograd graph, so the policy loss backpropagates through the messages across agents
and time (the message entering a rollout is a detached constant). The discrete estimators really send their bits
through the env's channel, noise included: the trainer encodes, the env carries and corrupts, the trainer decodes.
"""

from __future__ import annotations

import collections
import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.logger import Logger, configure
from torch import nn

import commgrid
from baselines.codec import SharedKey, bits_per_symbol
from baselines.estimators import KeyContext, MessageEstimator, make_estimator
from baselines.networks import Actor, CentralCritic, NetworkConfig, network_config
from baselines.threads import torch_threads
from commgrid.state import vantage_plane_index
from wrappers.noise import noise_from_config, noise_to_config
from wrappers.routing import route, sender_index
from wrappers.vector import VectorCommChannel

__all__ = ["DiffComm"]

EPISODE_STATS_WINDOW = 100
EXECUTION_STREAM = 1  # mixed with the seed for predict()'s sampling


@dataclass
class Rollout:
    """One rollout's tensors: the graph-carrying log-probs and the inputs the critic is evaluated on.

    Args:
        log_probs: (T, N, K) log π(a_t | o_t, m_t), in the graph through the messages.
        entropies: (T, N, K) policy entropies.
        states: (T, N, K, 2K, S, S) global states from each agent's vantage.
        other_actions: (T, N, K, K-1) the other agents' actions.
        rewards: (T, N, K) float32.
        dones: (T, N) bool, the world's episode ended at t.
        bootstrap: (T, N, K) value of the final state of episodes truncated at t (0 elsewhere).
        last_values: (N, K) value of the state after the rollout.
        sent_bits: (T, N, K, bits) what was put on the channel, or None.
        received_bits: (T, N, K, (K-1)·bits) what arrived, or None.
    """

    log_probs: torch.Tensor
    entropies: torch.Tensor
    states: torch.Tensor
    other_actions: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    bootstrap: torch.Tensor
    last_values: torch.Tensor
    sent_bits: np.ndarray | None
    received_bits: np.ndarray | None


@dataclass
class ExecutionState:
    """What :meth:`DiffComm.predict` carries between calls for N worlds (decentralised: per agent only).

    Args:
        episode: (N,) episode counter of each world (keys the shared randomness).
        step: (N,) step within the episode.
        hidden: (N·K, H) recurrent state, or None.
        sent: (N, K, out) the last messages z, used only by ``real`` (an analog link, not bits).
    """

    episode: np.ndarray
    step: np.ndarray
    hidden: torch.Tensor | None = None
    sent: torch.Tensor | None = None


class DiffComm:
    """Differentiable communication learning (Freed et al., AAAI-20) with any message estimator.

    Args:
        env: a comm env id (e.g. ``"commgrid/HiddenGoalComm-v0"``, built with ``n_envs`` worlds) or a
            :class:`wrappers.VectorCommChannel`.
        estimator: "dither" (the paper's noise-free codec), "noisy_dither" (noise-tolerant, encrypted), "real",
            "none", "gumbel" or "dru", or a :class:`~baselines.estimators.MessageEstimator`.
        message_length: L, message elements per agent.
        levels: |M|, symbols per element (discrete estimators).
        n_envs: N, worlds stepped together (when ``env`` is an id).
        n_steps: T, rollout length; gradients flow through messages within it.
        gamma: discount.
        gae_lambda: GAE λ.
        ent_coef: entropy bonus.
        vf_coef: weight of the critic's loss.
        learning_rate: actor learning rate (Adam).
        critic_learning_rate: critic learning rate (default twice the actor's, as in the original code).
        lr_decay: both learning rates are divided by ``sqrt(1 + lr_decay · episodes)``, episodes counted over all
            worlds (the original code's schedule with 5e-5; 0 keeps them constant).
        max_grad_norm: gradient-norm clip.
        normalize_advantage: standardise the advantages of each rollout.
        network: "default", "paper" (the original sizes), "tiny", or a :class:`~baselines.networks.NetworkConfig`.
        recurrent: GRU actor; None chooses it for the search task.
        seed: seeds the env, the channel key, the initial weights and action sampling; None draws one.
        num_threads: torch threads while learning (1 measured fastest for these networks on 2 cores).
        verbose: 0 silent, 1 log to stdout.
        tensorboard_log: folder for tensorboard and csv logs.
        env_kwargs: task arguments when ``env`` is an id (e.g. ``{"size": 5}``); ``message_bits`` is set to the
            estimator's width.
        estimator_kwargs: passed to :func:`~baselines.estimators.make_estimator`.

    Example:
        >>> model = DiffComm("commgrid/HiddenGoalComm-v0", n_envs=4, n_steps=4, network="tiny", seed=0,
        ...                  env_kwargs={"size": 4})
        >>> model = model.learn(total_timesteps=32)
        >>> model.num_timesteps
        32
    """

    def __init__(
        self,
        env: str | VectorCommChannel,
        estimator: str | MessageEstimator = "dither",
        message_length: int = 10,
        levels: int = 16,
        n_envs: int = 32,
        n_steps: int = 8,
        gamma: float = 0.95,
        gae_lambda: float = 0.95,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
        learning_rate: float = 1e-3,
        critic_learning_rate: float | None = None,
        lr_decay: float = 0.0,
        max_grad_norm: float = 1.0,
        normalize_advantage: bool = False,
        network: str | NetworkConfig | dict = "default",
        recurrent: bool | None = None,
        seed: int | None = None,
        num_threads: int = 1,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        env_kwargs: dict | None = None,
        estimator_kwargs: dict | None = None,
    ) -> None:
        if isinstance(estimator, str):
            estimator = make_estimator(estimator, message_length, levels, **(estimator_kwargs or {}))
        if not isinstance(estimator, MessageEstimator):
            raise TypeError(f"estimator must be a name or a MessageEstimator, got {estimator!r}")
        self.estimator = estimator
        self.env_id = env if isinstance(env, str) else None
        self.env_kwargs = dict(env_kwargs or {})
        self.env = self._make_env(env, n_envs)
        self.n_envs = self.env.num_envs
        for name, value in (("n_steps", n_steps), ("num_threads", num_threads)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name, value in (("gamma", gamma), ("gae_lambda", gae_lambda)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        self.n_steps = n_steps
        self.gamma = float(gamma)
        self.gae_lambda = float(gae_lambda)
        self.ent_coef = float(ent_coef)
        self.vf_coef = float(vf_coef)
        self.learning_rate = float(learning_rate)
        self.critic_learning_rate = float(2 * learning_rate if critic_learning_rate is None else critic_learning_rate)
        if isinstance(lr_decay, bool) or not isinstance(lr_decay, numbers.Real):
            raise TypeError(f"lr_decay must be a real number, got {lr_decay!r}")
        if not 0.0 <= lr_decay < math.inf:
            raise ValueError(f"lr_decay must be a finite number >= 0, got {lr_decay!r}")
        self.lr_decay = float(lr_decay)
        self.max_grad_norm = float(max_grad_norm)
        self.normalize_advantage = bool(normalize_advantage)
        self.network = network_config(network)
        world = self.env.venv.world
        self.recurrent = isinstance(world, commgrid.CoordinatedSearchWorld) if recurrent is None else bool(recurrent)
        self.seed = int(np.random.SeedSequence().entropy % 2**31) if seed is None else int(seed)
        self.num_threads = num_threads
        self.verbose = verbose
        self.tensorboard_log = tensorboard_log
        self.num_timesteps = 0
        self.num_episodes = 0
        self._logger: Logger | None = None
        self._setup_model()

    # ------------------------------------------------------------------------------------------------ setup
    def _make_env(self, env: str | VectorCommChannel, n_envs: int) -> VectorCommChannel:
        bits = self.estimator.bits if self.estimator.uses_bit_channel else None
        if isinstance(env, str):
            if env not in commgrid.COMM_ENV_IDS:
                raise ValueError(f"env must be one of the comm ids {list(commgrid.COMM_ENV_IDS)}, got {env!r}")
            kwargs = dict(self.env_kwargs)
            if bits is not None:
                kwargs["message_bits"] = bits
            return commgrid.make_vector(env, n_envs, **kwargs)
        if not isinstance(env, VectorCommChannel):
            raise TypeError(f"env must be a comm env id or a wrappers.VectorCommChannel, got {type(env).__name__}")
        if bits is not None and env.message_bits != bits:
            raise ValueError(
                f"the {self.estimator.name} estimator sends {bits} bits per agent but the channel carries "
                f"{env.message_bits}; build the env with message_bits={bits}"
            )
        return env

    def _setup_model(self) -> None:
        venv = self.env
        k = venv.num_agents
        self.num_agents = k
        obs_shape = venv.venv.single_observation_space.shape
        state_shape = venv.venv.state_space.shape
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.actor = Actor(
                obs_shape, (k - 1) * self.estimator.input_dim, self.estimator.output_dim, self.network, self.recurrent
            )
            self.critic = CentralCritic(state_shape, k, self.network)
        self.optimizer = torch.optim.Adam(
            [
                {"params": self.actor.parameters(), "lr": self.learning_rate},
                {"params": self.critic.parameters(), "lr": self.critic_learning_rate},
            ]
        )
        self.key = SharedKey(self.seed)
        self.generator = torch.Generator().manual_seed(self.seed)
        # predict() samples from a stream of its own, so evaluating between updates leaves training unchanged
        execution_seed = np.random.SeedSequence([self.seed, EXECUTION_STREAM]).generate_state(1, np.uint64)[0]
        self.execution_generator = torch.Generator().manual_seed(int(execution_seed))
        self._vantage_planes = vantage_plane_index(k)
        self._others = torch.from_numpy(sender_index(k).astype(np.int64))
        self._episode_stats: collections.deque = collections.deque(maxlen=EPISODE_STATS_WINDOW)
        self._last_obs: dict[str, np.ndarray] | None = None

    def _reset_env(self) -> None:
        n, k = self.n_envs, self.num_agents
        obs, _ = self.env.reset(seed=self.seed)
        self._last_obs = {"observation": obs["observation"].copy(), "messages": obs["messages"].copy()}
        self._messages_in = torch.zeros(n, k, (k - 1) * self.estimator.input_dim)
        self._hidden = torch.zeros(n * k, self.network.hidden) if self.recurrent else None
        self._episode = np.arange(n, dtype=np.int64)
        self._step = np.zeros(n, dtype=np.int64)
        self._silence = np.zeros((n, k, self.env.message_bits), dtype=bool)

    # ------------------------------------------------------------------------------------------------ rollouts
    def _vantage(self, state: np.ndarray) -> torch.Tensor:
        """(W, 2K, S, S) global states → (W, K, 2K, S, S), each agent's own planes first."""
        return torch.from_numpy(state[:, self._vantage_planes])

    def _sample(self, logits: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        generator = self.generator if generator is None else generator
        return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator).squeeze(1)

    def _values(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Critic values (…, K) of vantage states (…, K, 2K, S, S) given every agent's actions (…, K)."""
        lead = actions.shape
        others = actions[..., self._others]
        values = self.critic(states.reshape(-1, *states.shape[-3:]), others.reshape(-1, self.num_agents - 1))
        return values.reshape(lead)

    @torch.no_grad()
    def _bootstrap_values(
        self, grid: np.ndarray, messages: torch.Tensor, hidden: torch.Tensor | None, state: np.ndarray
    ) -> torch.Tensor:
        """V(s) of W worlds, sampling the others' actions from the actor as the critic needs them."""
        w, k = grid.shape[:2]
        logits, _, _ = self.actor(torch.from_numpy(grid).reshape(w * k, *grid.shape[2:]), messages.reshape(w * k, -1),
                                  hidden)
        return self._values(self._vantage(state), self._sample(logits).reshape(w, k))

    def collect_rollouts(self) -> Rollout:
        """Run T steps in all N worlds, keeping the graph through the messages; return the rollout."""
        if self._last_obs is None:
            self._reset_env()
        n, k, est = self.n_envs, self.num_agents, self.estimator
        log_probs, entropies, states, actions_taken, rewards, dones, bootstrap = [], [], [], [], [], [], []
        sent_log, received_log = [], []
        obs = self._last_obs
        messages_in, hidden = self._messages_in, self._hidden
        for _ in range(self.n_steps):
            grid = torch.from_numpy(obs["observation"]).reshape(n * k, *obs["observation"].shape[2:])
            logits, raw, hidden = self.actor(grid, messages_in.reshape(n * k, -1), hidden)
            z = est.head(raw.reshape(n, k, -1))
            actions = self._sample(logits.detach())
            log_softmax = torch.log_softmax(logits, dim=-1)
            log_probs.append(log_softmax.gather(1, actions[:, None]).reshape(n, k))
            entropies.append(-(log_softmax.exp() * log_softmax).sum(-1).reshape(n, k))
            states.append(self._vantage(self.env.venv.state()))
            ctx = KeyContext(self.key, self._episode, self._step, training=True, generator=self.generator)
            bits = est.encode(z, ctx)
            action_array = actions.reshape(n, k).numpy()
            next_obs, reward, terminated, truncated, info = self.env.step(
                action_array, self._silence if bits is None else bits
            )
            received = None
            if bits is not None:
                received = next_obs["messages"].astype(bool)
                if "final_index" in info:
                    received[info["final_index"]] = info["final_messages"]
                sent_log.append(bits)
                received_log.append(received)
            decoded = est.decode(z, received, ctx)
            done = terminated | truncated
            boot = torch.zeros(n, k)
            if truncated.any():
                rows = np.flatnonzero(truncated)
                at = np.searchsorted(info["final_index"], rows)
                final_hidden = None if hidden is None else hidden.reshape(n, k, -1)[rows].reshape(len(rows) * k, -1)
                boot[rows] = self._bootstrap_values(
                    info["final_obs"][at], decoded[rows].detach(), final_hidden, info["final_state"][at]
                )
            if "episode" in info:
                self._record_episodes(info["episode"])
                self._episode[info["final_index"]] = self._episode.max() + 1 + np.arange(len(info["final_index"]))
            self._step = np.where(done, 0, self._step + 1)
            keep = torch.from_numpy(~done).to(torch.float32)
            messages_in = decoded * keep[:, None, None]
            if hidden is not None:
                hidden = (hidden.reshape(n, k, -1) * keep[:, None, None]).reshape(n * k, -1)
            actions_taken.append(torch.from_numpy(action_array))
            rewards.append(torch.from_numpy(reward.astype(np.float32)))
            dones.append(torch.from_numpy(done))
            bootstrap.append(boot)
            obs = {"observation": next_obs["observation"].copy(), "messages": next_obs["messages"].copy()}
        last_values = self._bootstrap_values(obs["observation"], messages_in.detach(),
                                             None if hidden is None else hidden.detach(), self.env.venv.state())
        self._last_obs = obs
        self._messages_in = messages_in.detach()
        self._hidden = None if hidden is None else hidden.detach()
        self.num_timesteps += n * self.n_steps
        return Rollout(
            log_probs=torch.stack(log_probs),
            entropies=torch.stack(entropies),
            states=torch.stack(states),
            other_actions=torch.stack(actions_taken),
            rewards=torch.stack(rewards),
            dones=torch.stack(dones),
            bootstrap=torch.stack(bootstrap),
            last_values=last_values,
            sent_bits=np.stack(sent_log) if sent_log else None,
            received_bits=np.stack(received_log) if received_log else None,
        )

    def _record_episodes(self, episode: dict) -> None:
        for length, team_return, success in zip(episode["length"], episode["team_return"], episode["success"]):
            self._episode_stats.append((int(length), float(team_return), bool(success)))
        self.num_episodes += len(episode["length"])

    # ------------------------------------------------------------------------------------------------ training
    def _advantages(self, values: torch.Tensor, rollout: Rollout) -> torch.Tensor:
        """GAE over the rollout; truncated episodes bootstrap from their final state, terminated ones from 0."""
        values = values.detach()
        not_done = (~rollout.dones).to(torch.float32)[..., None]
        advantages = torch.zeros_like(values)
        running = torch.zeros_like(values[0])
        next_values = rollout.last_values
        for t in reversed(range(values.shape[0])):
            target = rollout.rewards[t] + self.gamma * (not_done[t] * next_values + rollout.bootstrap[t])
            delta = target - values[t]
            running = delta + self.gamma * self.gae_lambda * not_done[t] * running
            advantages[t] = running
            next_values = values[t]
        return advantages

    def _learning_rate_scale(self) -> float:
        return 1.0 / math.sqrt(1.0 + self.lr_decay * self.num_episodes)

    def train(self, rollout: Rollout) -> dict[str, float]:
        """One gradient step on the rollout: policy gradient through the messages, critic regression, entropy."""
        scale = self._learning_rate_scale()
        actor_group, critic_group = self.optimizer.param_groups
        actor_group["lr"], critic_group["lr"] = self.learning_rate * scale, self.critic_learning_rate * scale
        values = self._values(rollout.states, rollout.other_actions)
        advantages = self._advantages(values, rollout)
        returns = advantages + values.detach()
        if self.normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        policy_loss = -(rollout.log_probs * advantages).mean()
        value_loss = nn.functional.mse_loss(values, returns)
        entropy = rollout.entropies.mean()
        loss = policy_loss + self.vf_coef * value_loss - self.ent_coef * entropy
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_([*self.actor.parameters(), *self.critic.parameters()], self.max_grad_norm)
        self.optimizer.step()
        stats = {
            "train/policy_loss": policy_loss.item(),
            "train/value_loss": value_loss.item(),
            "train/entropy": entropy.item(),
            "train/grad_norm": float(grad_norm),
            "train/learning_rate": actor_group["lr"],
        }
        stats.update(self._message_stats(rollout))
        return stats

    def _message_stats(self, rollout: Rollout) -> dict[str, float]:
        if rollout.sent_bits is None:
            return {"train/message_bit_entropy": 0.0, "train/corrupted_symbol_fraction": 0.0}
        p = rollout.sent_bits.reshape(-1, rollout.sent_bits.shape[-1]).mean(axis=0).clip(1e-12, 1 - 1e-12)
        bit_entropy = float(np.mean(-(p * np.log2(p) + (1 - p) * np.log2(1 - p))))
        width = bits_per_symbol(self.estimator.levels) if self.estimator.levels else 1
        sent = route(rollout.sent_bits)
        received = rollout.received_bits.reshape(sent.shape)
        wrong = (sent != received).reshape(*sent.shape[:-1], -1, width).any(axis=-1)
        return {"train/message_bit_entropy": bit_entropy, "train/corrupted_symbol_fraction": float(wrong.mean())}

    def learn(
        self,
        total_timesteps: int,
        callback: Callable[[DiffComm], bool | None] | None = None,
        progress_bar: bool = False,
        log_interval: int = 10,
        reset_num_timesteps: bool = True,
    ) -> DiffComm:
        """Train for ``total_timesteps`` env-steps (world-steps, all agents of a world stepping once).

        Args:
            total_timesteps: env-steps to collect; rounded up to whole rollouts of N·T.
            callback: called as ``callback(model)`` after every update; returning False stops training.
            progress_bar: show a tqdm progress bar.
            log_interval: updates between logger dumps.
            reset_num_timesteps: start counting from zero.

        Returns:
            self.
        """
        if isinstance(total_timesteps, bool) or not isinstance(total_timesteps, int) or total_timesteps < 1:
            raise ValueError(f"total_timesteps must be a positive int, got {total_timesteps!r}")
        if reset_num_timesteps:
            self.num_timesteps = 0
        logger = self._get_logger()
        bar = None
        if progress_bar:
            from tqdm.auto import tqdm

            bar = tqdm(total=total_timesteps, unit="step", desc=f"DiffComm[{self.estimator.name}]")
        start, start_steps = time.perf_counter(), self.num_timesteps
        target = self.num_timesteps + total_timesteps
        updates = 0
        try:
            with torch_threads(self.num_threads):
                while self.num_timesteps < target:
                    stats = self.train(self.collect_rollouts())
                    updates += 1
                    if bar is not None:
                        bar.update(self.n_envs * self.n_steps)
                    if updates % log_interval == 0 or self.num_timesteps >= target:
                        fps = (self.num_timesteps - start_steps) / (time.perf_counter() - start)
                        self._log(logger, stats, fps)
                    if callback is not None and callback(self) is False:
                        break
        finally:
            if bar is not None:
                bar.close()
        return self

    def _get_logger(self) -> Logger:
        if self._logger is None:
            formats = (["stdout"] if self.verbose else []) + (["csv", "tensorboard"] if self.tensorboard_log else [])
            self._logger = configure(self.tensorboard_log, formats)
        return self._logger

    def set_logger(self, logger: Logger) -> None:
        """Log to an SB3 ``Logger`` of your own."""
        self._logger = logger

    def episode_statistics(self) -> dict[str, float]:
        """Mean length, team return and success rate of the last 100 finished training episodes."""
        if not self._episode_stats:
            return {"rollout/ep_len_mean": math.nan, "rollout/ep_rew_mean": math.nan, "rollout/success_rate": math.nan}
        lengths, returns, successes = np.array(self._episode_stats, dtype=np.float64).T
        return {
            "rollout/ep_len_mean": float(lengths.mean()),
            "rollout/ep_rew_mean": float(returns.mean()),
            "rollout/success_rate": float(successes.mean()),
        }

    def _log(self, logger: Logger, stats: dict[str, float], fps: float) -> None:
        for key, value in {**self.episode_statistics(), **stats}.items():
            logger.record(key, value)
        logger.record("time/episodes", self.num_episodes)
        logger.record("time/fps", int(fps))
        logger.record("time/total_timesteps", self.num_timesteps)
        logger.dump(step=self.num_timesteps)

    # ------------------------------------------------------------------------------------------------ execution
    def initial_state(self, num_worlds: int) -> ExecutionState:
        """The execution state of ``num_worlds`` worlds at the start of their first episode."""
        return ExecutionState(np.zeros(num_worlds, np.int64), np.zeros(num_worlds, np.int64))

    def predict(
        self,
        obs: dict[str, np.ndarray],
        state: ExecutionState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[dict[str, np.ndarray], ExecutionState]:
        """Act decentralised: each agent from its own observation and the bits it received, decoded with the key.

        Args:
            obs: the batched comm face's observation: ``"observation"`` (N, K, C, S, S) and ``"messages"``
                (N, K, (K-1)·bits).
            state: the :class:`ExecutionState` returned by the previous call (None at the start).
            episode_start: (N,) bool, worlds whose episode starts with this observation.
            deterministic: take the most likely action instead of sampling.

        Returns:
            ``({"action": (N, K) int64, "message": (N, K, bits) bool}, state)``: the env step's arguments.
        """
        with torch.no_grad(), torch_threads(self.num_threads):
            return self._predict(obs, state, episode_start, deterministic)

    def _predict(
        self, obs: dict[str, np.ndarray], state: ExecutionState | None, episode_start: np.ndarray | None,
        deterministic: bool,
    ) -> tuple[dict[str, np.ndarray], ExecutionState]:
        grid = np.asarray(obs["observation"], dtype=np.float32)
        n, k = grid.shape[:2]
        est = self.estimator
        if state is None:
            state = self.initial_state(n)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool)
            state.episode = np.where(start, state.episode + 1, state.episode)
            state.step = np.where(start, 0, state.step)
        first = state.step == 0
        previous = KeyContext(self.key, state.episode, np.maximum(state.step - 1, 0), training=False)
        if est.uses_bit_channel:
            placeholder = est.head(torch.ones(n, k, est.output_dim))
            messages_in = est.decode(placeholder, np.asarray(obs["messages"], dtype=bool), previous)
        else:
            sent = state.sent if state.sent is not None else est.head(torch.ones(n, k, est.output_dim))
            messages_in = est.decode(sent, None, previous)
        keep = torch.from_numpy(~first).to(torch.float32)
        messages_in = messages_in * keep[:, None, None]
        hidden = state.hidden
        if self.recurrent:
            if hidden is None:
                hidden = torch.zeros(n * k, self.network.hidden)
            hidden = (hidden.reshape(n, k, -1) * keep[:, None, None]).reshape(n * k, -1)
        logits, raw, hidden = self.actor(torch.from_numpy(grid).reshape(n * k, *grid.shape[2:]),
                                         messages_in.reshape(n * k, -1), hidden)
        actions = logits.argmax(-1) if deterministic else self._sample(logits, self.execution_generator)
        z = est.head(raw.reshape(n, k, -1))
        bits = est.encode(z, KeyContext(self.key, state.episode, state.step, training=False))
        message = np.zeros((n, k, self.env.message_bits), dtype=bool) if bits is None else bits
        new_state = ExecutionState(state.episode.copy(), state.step + 1, hidden, z)
        return {"action": actions.reshape(n, k).numpy().astype(np.int64), "message": message}, new_state

    # ------------------------------------------------------------------------------------------------ persistence
    def _config(self) -> dict[str, Any]:
        est = self.estimator
        return {
            "env_id": self.env_id,
            "env_kwargs": {key: noise_to_config(value) if key == "noise" else value
                           for key, value in self.env_kwargs.items()},
            "estimator": est.name,
            "message_length": est.message_length,
            "levels": est.levels if est.levels is not None else 16,
            "n_envs": self.n_envs,
            "n_steps": self.n_steps,
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
            "ent_coef": self.ent_coef,
            "vf_coef": self.vf_coef,
            "learning_rate": self.learning_rate,
            "critic_learning_rate": self.critic_learning_rate,
            "lr_decay": self.lr_decay,
            "max_grad_norm": self.max_grad_norm,
            "normalize_advantage": self.normalize_advantage,
            "network": self.network.to_dict(),
            "recurrent": self.recurrent,
            "seed": self.seed,
            "num_threads": self.num_threads,
        }

    def save(self, path: str | Path) -> Path:
        """Save the configuration and weights to ``path`` (a torch file of tensors and plain values)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "config": self._config(),
                "actor": self.actor.state_dict(),
                "critic": self.critic.state_dict(),
                "num_timesteps": self.num_timesteps,
                "num_episodes": self.num_episodes,
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: str | Path, env: str | VectorCommChannel | None = None, **overrides: Any) -> DiffComm:
        """Load a saved model (``torch.load(weights_only=True)``); ``env`` replaces the saved env id."""
        checkpoint = torch.load(Path(path), weights_only=True)
        config = {**checkpoint["config"], **overrides}
        env_kwargs = dict(config.get("env_kwargs") or {})
        if "noise" in env_kwargs:
            env_kwargs["noise"] = noise_from_config(env_kwargs["noise"])
        config["env_kwargs"] = env_kwargs
        env_id = config.pop("env_id")
        env = env if env is not None else env_id
        if env is None:
            raise ValueError(f"{path} was trained on a VectorCommChannel instance; pass env= to load it")
        model = cls(env, **config)
        model.actor.load_state_dict(checkpoint["actor"])
        model.critic.load_state_dict(checkpoint["critic"])
        model.num_timesteps = checkpoint["num_timesteps"]
        model.num_episodes = checkpoint.get("num_episodes", 0)
        return model
