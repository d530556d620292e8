"""The paper's differentiable-through-the-channel trainer: synchronous advantage actor-critic over N batched worlds.

Within a rollout of T steps, receiver j's message input at t+1 is the estimator's decoding of what sender i's actor
output at t, and it stays in the autograd graph, so the policy loss backpropagates through the messages across agents
and time (the message entering a rollout is a detached constant). The discrete estimators really send their bits
through the env's channel, noise included: the trainer encodes, the env carries and corrupts, the trainer decodes.
The ``reinforce`` estimator (the paper's RCL) instead samples its bits and trains them by REINFORCE with the
receivers' advantage one step later (:meth:`DiffComm.receiver_credit`).

A checkpoint (:meth:`DiffComm.save`) holds everything a run needs to continue exactly as if never interrupted:
weights, optimiser state, counters, the torch generators, the env's worlds and numpy generators
(:mod:`baselines.snapshot`) and the rollout carry-over (observations, messages in flight, recurrent state).
"""

from __future__ import annotations

import collections
import inspect
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

import commgrid
from baselines.callbacks import as_callback
from baselines.checkpoint import load_checkpoint, save_checkpoint
from baselines.estimators import KeyContext, MessageEstimator, estimator_arguments, make_estimator
from baselines.key import SharedKey
from baselines.logger import TrainingLogger, make_logger
from baselines.networks import Actor, CentralCritic, NetworkConfig, network_config
from baselines.policy import ParallelPolicy
from baselines.snapshot import capture_state, restore_state
from baselines.threads import torch_threads
from commgrid.state import vantage_plane_index
from wrappers._checks import check_int, check_real, check_seed, positive_int
from wrappers.noise import noise_from_config, noise_to_config
from wrappers.routing import route, sender_index
from wrappers.vector import VectorCommChannel

__all__ = ["DiffComm"]


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be a bool, got {value!r} of type {type(value).__name__}")
    return bool(value)

EPISODE_STATS_WINDOW = 100
EXECUTION_STREAM = 1  # mixed with the seed for predict()'s sampling
CHECKPOINT_KIND = "DiffComm"
# constructor arguments that shape the env or the messages: changing one on load starts the env afresh
_RUN_ARGUMENTS = frozenset({"n_envs", "env_kwargs", "estimator", "message_length", "levels", "estimator_kwargs",
                            "seed", "network", "recurrent"})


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
        message_log_probs: (T, N, K) log p(bits_t) of the sampled bits, in the graph (``reinforce`` only).
        message_entropies: (T, N, K) entropies of the bits' distributions (``reinforce`` only).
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
    message_log_probs: torch.Tensor | None = None
    message_entropies: torch.Tensor | None = None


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
            "none", "gumbel", "dru" or "reinforce" (the paper's RCL: sampled bits trained by REINFORCE), or a
            :class:`~baselines.estimators.MessageEstimator` (any key of ``baselines.estimators.ESTIMATORS``).
        message_length: L, message elements per agent.
        levels: |M|, symbols per element (discrete estimators; ``reinforce`` sends L·ceil(log2 |M|) bits).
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
        seed: seeds the env, the channel key, the initial weights and action sampling: None (draws one) or an int in
            [0, 2**64 - 1].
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
        self.n_steps = positive_int("n_steps", n_steps)
        self.num_threads = positive_int("num_threads", num_threads)
        self.gamma = check_real("gamma", gamma, 0.0, 1.0)
        self.gae_lambda = check_real("gae_lambda", gae_lambda, 0.0, 1.0)
        self.ent_coef = check_real("ent_coef", ent_coef, minimum=0.0)
        self.vf_coef = check_real("vf_coef", vf_coef, minimum=0.0)
        self.learning_rate = check_real("learning_rate", learning_rate, minimum=0.0, exclusive_minimum=True)
        self.critic_learning_rate = (
            2 * self.learning_rate if critic_learning_rate is None
            else check_real("critic_learning_rate", critic_learning_rate, minimum=0.0, exclusive_minimum=True)
        )
        self.lr_decay = check_real("lr_decay", lr_decay, minimum=0.0)
        self.max_grad_norm = check_real("max_grad_norm", max_grad_norm, minimum=0.0, exclusive_minimum=True)
        self.normalize_advantage = _check_bool("normalize_advantage", normalize_advantage)
        self.verbose = check_int("verbose", verbose, minimum=0)
        if tensorboard_log is not None and not isinstance(tensorboard_log, str | os.PathLike):
            raise TypeError(f"tensorboard_log must be a folder path or None, got {tensorboard_log!r}")
        self.tensorboard_log = None if tensorboard_log is None else os.fspath(tensorboard_log)
        seed = check_seed("seed", seed)
        self.seed = int(np.random.SeedSequence().entropy % 2**31) if seed is None else seed
        for name, value in (("env_kwargs", env_kwargs), ("estimator_kwargs", estimator_kwargs)):
            if value is not None and not isinstance(value, dict):
                raise TypeError(f"{name} must be a dict or None, got {value!r}")
        if isinstance(estimator, str):
            estimator = make_estimator(estimator, message_length, levels, **(estimator_kwargs or {}))
        if not isinstance(estimator, MessageEstimator):
            raise TypeError(f"estimator must be a name or a MessageEstimator, got {estimator!r}")
        self.estimator = estimator
        self.network = network_config(network)
        self.env_id = env if isinstance(env, str) else None
        self.env_kwargs = dict(env_kwargs or {})
        self.env = self._make_env(env, n_envs)
        self.n_envs = self.env.num_envs
        world = self.env.venv.world
        if recurrent is not None:
            recurrent = _check_bool("recurrent", recurrent)
        self.recurrent = isinstance(world, commgrid.CoordinatedSearchWorld) if recurrent is None else recurrent
        self.num_timesteps = 0
        self.num_episodes = 0
        self._logger: TrainingLogger | None = None
        self._setup_model()

    # ------------------------------------------------------------------------------------------------ setup
    def _make_env(self, env: str | VectorCommChannel, n_envs: int) -> VectorCommChannel:
        bits = self.estimator.bits if self.estimator.uses_bit_channel else None
        if isinstance(env, str):
            n_envs = positive_int("n_envs", n_envs)
            if env not in commgrid.ALL_COMM_IDS:
                raise ValueError(f"env must be one of the comm ids {list(commgrid.ALL_COMM_IDS)}, got {env!r}")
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
        self._vantage_planes = vantage_plane_index(k, shared_planes=state_shape[0] - 2 * k)  # obstacles stay last
        self._others = torch.from_numpy(sender_index(k).astype(np.int64))
        self._episode_stats: collections.deque = collections.deque(maxlen=EPISODE_STATS_WINDOW)
        self._last_obs: dict[str, np.ndarray] | None = None
        self._silence = np.zeros((self.n_envs, k, self.env.message_bits), dtype=bool)

    def _reset_env(self) -> None:
        n, k = self.n_envs, self.num_agents
        obs, _ = self.env.reset(seed=self.seed)
        self._last_obs = {"observation": obs["observation"].copy(), "messages": obs["messages"].copy()}
        self._messages_in = torch.zeros(n, k, (k - 1) * self.estimator.input_dim)
        self._hidden = torch.zeros(n * k, self.network.hidden) if self.recurrent else None
        self._episode = np.arange(n, dtype=np.int64)
        self._step = np.zeros(n, dtype=np.int64)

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
        sent_log, received_log, message_log_probs, message_entropies = [], [], [], []
        scored = getattr(est, "score_function", False)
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
            if scored:
                message_log_probs.append(est.log_prob(z, bits))
                message_entropies.append(est.entropy(z))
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
            message_log_probs=torch.stack(message_log_probs) if scored else None,
            message_entropies=torch.stack(message_entropies) if scored else None,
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

    @staticmethod
    def receiver_credit(advantages: torch.Tensor, dones: torch.Tensor) -> torch.Tensor:
        """What REINFORCE credits the bits sent at each step with: the receivers' advantages one step later.

        The bits agent i sends at t reach its partners' observations at t+1 and act through their actions there, so
        they are credited with ``Σ_{j≠i} A_j(t+1)``. Bits sent on the last step of an episode (``dones[t]``) are
        never received and get 0; bits sent on the last step of the rollout have no receiver step in it and are
        dropped (the credit covers steps 0..T-2), a fraction 1/T of the messages.

        Args:
            advantages: (T, N, K) advantages of every agent's action.
            dones: (T, N) bool, the world's episode ended at t.

        Returns:
            (T-1, N, K) credit of the bits sent at steps 0..T-2.

        Example:
            >>> advantages = torch.tensor([[[1.0, 2.0]], [[3.0, 4.0]], [[5.0, 6.0]]])
            >>> DiffComm.receiver_credit(advantages, torch.tensor([[False], [True], [False]])).tolist()
            [[[4.0, 3.0]], [[0.0, 0.0]]]
        """
        later = advantages[1:]
        credit = later.sum(-1, keepdim=True) - later
        return credit * (~dones[:-1]).to(advantages.dtype)[..., None]

    def loss(self, rollout: Rollout) -> tuple[torch.Tensor, dict[str, float]]:
        """The rollout's loss: policy gradient (through the messages), critic regression, entropy bonuses, and for
        ``reinforce`` the bits' REINFORCE term ``−Σ log p(bits_t)·A_receiver(t+1)`` (:meth:`receiver_credit`).

        Every term is a mean over the T·N·K agent-steps.

        Returns:
            ``(loss, stats)``.
        """
        values = self._values(rollout.states, rollout.other_actions)
        advantages = self._advantages(values, rollout)
        returns = advantages + values.detach()
        if self.normalize_advantage:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        policy_loss = -(rollout.log_probs * advantages).mean()
        value_loss = nn.functional.mse_loss(values, returns)
        entropy = rollout.entropies.mean()
        loss = policy_loss + self.vf_coef * value_loss - self.ent_coef * entropy
        stats = {"train/policy_loss": policy_loss.item(), "train/value_loss": value_loss.item(),
                 "train/entropy": entropy.item()}
        if rollout.message_log_probs is not None:
            credit = self.receiver_credit(advantages, rollout.dones)
            message_loss = -(rollout.message_log_probs[:-1] * credit).sum() / rollout.message_log_probs.numel()
            message_entropy = rollout.message_entropies.mean()
            loss = loss + message_loss - self.estimator.entropy_coef * message_entropy
            stats.update({"train/message_loss": message_loss.item(), "train/message_entropy": message_entropy.item()})
        return loss, stats

    def train(self, rollout: Rollout) -> dict[str, float]:
        """One gradient step on the rollout's :meth:`loss`, at the learning rates of the schedule."""
        scale = self._learning_rate_scale()
        actor_group, critic_group = self.optimizer.param_groups
        actor_group["lr"], critic_group["lr"] = self.learning_rate * scale, self.critic_learning_rate * scale
        loss, stats = self.loss(rollout)
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_([*self.actor.parameters(), *self.critic.parameters()], self.max_grad_norm)
        self.optimizer.step()
        stats.update({"train/grad_norm": float(grad_norm), "train/learning_rate": actor_group["lr"]})
        stats.update(self._message_stats(rollout))
        return stats

    def _message_stats(self, rollout: Rollout) -> dict[str, float]:
        if rollout.sent_bits is None:
            return {"train/message_bit_entropy": 0.0, "train/corrupted_symbol_fraction": 0.0}
        p = rollout.sent_bits.reshape(-1, rollout.sent_bits.shape[-1]).mean(axis=0).clip(1e-12, 1 - 1e-12)
        bit_entropy = float(np.mean(-(p * np.log2(p) + (1 - p) * np.log2(1 - p))))
        width = self.estimator.symbol_bits
        sent = route(rollout.sent_bits)
        received = rollout.received_bits.reshape(sent.shape)
        wrong = (sent != received).reshape(*sent.shape[:-1], -1, width).any(axis=-1)
        return {"train/message_bit_entropy": bit_entropy, "train/corrupted_symbol_fraction": float(wrong.mean())}

    def learn(
        self,
        total_timesteps: int | None = None,
        callback: Any = None,
        progress_bar: bool = False,
        log_interval: int = 10,
        reset_num_timesteps: bool = True,
        total_episodes: int | None = None,
    ) -> DiffComm:
        """Train for ``total_timesteps`` env-steps or ``total_episodes`` episodes, whichever comes first.

        Both budgets count from where this call starts and are checked after every update (one rollout of N·T
        env-steps and one gradient step), so training stops at the first update that reaches either.

        Args:
            total_timesteps: env-steps (world-steps, all agents of a world stepping once) to collect; rounded up to
                whole rollouts of N·T.
            callback: called after every update: ``callback(model)``, or an SB3-style callback object (``on_step()``,
                e.g. a ``BaseCallback``), or a list of them (see :mod:`baselines.callbacks`); False stops training.
            progress_bar: show a tqdm progress bar.
            log_interval: updates between logger dumps.
            reset_num_timesteps: start counting env-steps from zero (False continues the count, as after
                :meth:`load`; the episode count always continues).
            total_episodes: finished training episodes (over all worlds) to train for; the last update may finish a
                few more (at most one rollout's worth).

        Returns:
            self.

        Raises:
            ValueError: if neither budget is given, or one is not positive.
        """
        if total_timesteps is None and total_episodes is None:
            raise ValueError("learn() needs a budget: total_timesteps or total_episodes")
        if total_timesteps is not None:
            total_timesteps = positive_int("total_timesteps", total_timesteps)
        if total_episodes is not None:
            total_episodes = positive_int("total_episodes", total_episodes)
        log_interval = positive_int("log_interval", log_interval)
        if reset_num_timesteps:
            self.num_timesteps = 0
        target_steps = None if total_timesteps is None else self.num_timesteps + total_timesteps
        target_episodes = None if total_episodes is None else self.num_episodes + total_episodes

        def reached() -> bool:
            return (target_steps is not None and self.num_timesteps >= target_steps) or (
                target_episodes is not None and self.num_episodes >= target_episodes)

        logger = self.logger
        callback = as_callback(callback)
        bar = self._progress_bar(total_timesteps, total_episodes) if progress_bar else None
        start, start_steps, start_episodes = time.perf_counter(), self.num_timesteps, self.num_episodes
        updates = 0
        try:
            if callback is not None:
                callback.start(self, {"self": self, "total_timesteps": total_timesteps,
                                      "total_episodes": total_episodes})
            with torch_threads(self.num_threads):
                while not reached():
                    stats = self.train(self.collect_rollouts())
                    updates += 1
                    if bar is not None:
                        bar.update(self.num_timesteps - start_steps - bar.n if total_timesteps is not None
                                   else self.num_episodes - start_episodes - bar.n)
                    if updates % log_interval == 0 or reached():
                        fps = (self.num_timesteps - start_steps) / (time.perf_counter() - start)
                        self._log(logger, stats, fps)
                    if callback is not None and not callback.step(self, {"self": self, "stats": stats}):
                        break
        finally:
            if callback is not None:
                callback.end()
            if bar is not None:
                bar.close()
        return self

    def _progress_bar(self, total_timesteps: int | None, total_episodes: int | None) -> Any:
        from tqdm.auto import tqdm

        if total_timesteps is not None:
            return tqdm(total=total_timesteps, unit="step", desc=f"DiffComm[{self.estimator.name}]")
        return tqdm(total=total_episodes, unit="episode", desc=f"DiffComm[{self.estimator.name}]")

    @property
    def logger(self) -> TrainingLogger:
        """The logger (stable-baselines3's for a ``tensorboard_log`` folder, else a stdout table or nothing)."""
        if self._logger is None:
            self._logger = make_logger(self.tensorboard_log, self.verbose)
        return self._logger

    def set_logger(self, logger: TrainingLogger) -> None:
        """Log to a logger of your own (an SB3 ``Logger`` or anything with ``record`` and ``dump``)."""
        self._logger = logger

    def get_env(self) -> VectorCommChannel:
        """The training env (SB3's name, for callbacks)."""
        return self.env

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

    def _log(self, logger: TrainingLogger, stats: dict[str, float], fps: float) -> None:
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
            messages_in = est.decode_bits(np.asarray(obs["messages"], dtype=bool), previous)
        elif state.sent is not None:
            messages_in = est.decode(state.sent, None, previous)
        else:
            messages_in = torch.zeros(n, k, (k - 1) * est.input_dim)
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
        generator = None if deterministic else self.execution_generator
        bits = est.encode(z, KeyContext(self.key, state.episode, state.step, training=False, generator=generator))
        message = np.zeros((n, k, self.env.message_bits), dtype=bool) if bits is None else bits
        new_state = ExecutionState(state.episode.copy(), state.step + 1, hidden, z)
        return {"action": actions.reshape(n, k).numpy().astype(np.int64), "message": message}, new_state

    def policy(self, agents: list[str] | None = None, deterministic: bool = True) -> ParallelPolicy:
        """A policy for a PettingZoo ``ParallelEnv`` of this task: ``reset()`` per episode, ``act(observations)``.

        Args:
            agents: the env's ``possible_agents`` (default commgrid's ``agent_0 … agent_{K-1}``).
            deterministic: most likely actions (True) or sampled from the model's execution generator.

        Returns:
            A :class:`baselines.policy.ParallelPolicy`.
        """
        return ParallelPolicy(self, agents, deterministic)

    # ------------------------------------------------------------------------------------------------ persistence
    def _config(self) -> dict[str, Any]:
        """Every constructor argument but ``env``, read through the signature, as JSON (what :meth:`load` passes)."""
        arguments = estimator_arguments(self.estimator)
        signature = inspect.signature(type(self).__init__).parameters
        resolved = {
            "estimator": self.estimator.name,
            "message_length": arguments["message_length"],
            "levels": arguments.get("levels", signature["levels"].default),
            "estimator_kwargs": {key: value for key, value in arguments.items()
                                 if key not in ("message_length", "levels")},
            "network": self.network.to_dict(),
            "env_kwargs": _env_kwargs_to_config(self.env_kwargs),
        }
        # every other argument is kept, checked, under its own name
        return {name: resolved[name] if name in resolved else getattr(self, name)
                for name in signature if name not in ("self", "env")}

    def save(self, path: str | os.PathLike) -> Path:
        """Write a checkpoint from which :meth:`load` continues the run exactly (see the module docstring).

        The file is written atomically through :func:`baselines.checkpoint.save_checkpoint`: JSON (configuration,
        counters, numpy generator states) and tensors (weights, optimiser, torch generators, env arrays), sealed by
        a checksum; nothing in it is code.

        Args:
            path: the file (its folder is created).

        Returns:
            The path written.
        """
        path = Path(path)
        meta: dict[str, Any] = {
            "env_id": self.env_id,
            "config": self._config(),
            "num_timesteps": self.num_timesteps,
            "num_episodes": self.num_episodes,
            "episode_stats": [list(entry) for entry in self._episode_stats],
            "run": None,
        }
        tensors: dict[str, Any] = {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generators": {"sampling": self.generator.get_state(), "execution": self.execution_generator.get_state()},
        }
        if self._last_obs is not None:
            env_tree, env_arrays = capture_state(self.env)
            meta["run"] = {"env": env_tree, "episode": self._episode.tolist(), "step": self._step.tolist()}
            carry = {"env": env_arrays, "messages_in": self._messages_in,
                     **{key: torch.from_numpy(value.copy()) for key, value in self._last_obs.items()}}
            if self._hidden is not None:
                carry["hidden"] = self._hidden
            tensors["run"] = carry
        path.parent.mkdir(parents=True, exist_ok=True)
        return save_checkpoint(path, CHECKPOINT_KIND, meta, tensors)

    @classmethod
    def load(
        cls, path: str | os.PathLike, env: str | VectorCommChannel | None = None, resume: bool | None = None,
        **overrides: Any,
    ) -> DiffComm:
        """Load a checkpoint written by :meth:`save`.

        Weights, optimiser state, counters, the learning-rate schedule's position and the torch generators are always
        restored. The run (the env's worlds and generators, the observations and messages in flight, the recurrent
        state) is restored when ``resume`` is True, or by default when the env is rebuilt from the file (``env`` is
        None) and no override changes the env or the messages; then ``learn(..., reset_num_timesteps=False)``
        continues bit for bit as if the run had not stopped.

        Args:
            path: the checkpoint.
            env: an env id or a :class:`~wrappers.VectorCommChannel` to use instead of the saved id.
            resume: restore the run (True), start the env afresh (False), or decide as above (None).
            **overrides: constructor arguments that replace the saved ones (e.g. ``tensorboard_log``).

        Raises:
            baselines.checkpoint.CheckpointError: if the file is not a whole, unaltered DiffComm checkpoint.
            ValueError: if the model was trained on an env instance and ``env`` is not given, or the run does not fit
                the env given.
        """
        checkpoint = load_checkpoint(path, CHECKPOINT_KIND)
        meta, tensors = checkpoint.meta, checkpoint.tensors
        config = dict(meta["config"])
        config["env_kwargs"] = _env_kwargs_from_config(config.get("env_kwargs") or {})
        config.update(overrides)
        if env is None and meta["env_id"] is None:
            raise ValueError(f"{path} was trained on a VectorCommChannel instance; pass env= to load it")
        model = cls(meta["env_id"] if env is None else env, **config)
        model.actor.load_state_dict(tensors["actor"])
        model.critic.load_state_dict(tensors["critic"])
        model.optimizer.load_state_dict(tensors["optimizer"])
        model.generator.set_state(tensors["generators"]["sampling"])
        model.execution_generator.set_state(tensors["generators"]["execution"])
        model.num_timesteps = int(meta["num_timesteps"])
        model.num_episodes = int(meta["num_episodes"])
        model._episode_stats.extend((int(a), float(b), bool(c)) for a, b, c in meta["episode_stats"])
        if resume is None:
            resume = env is None and not _RUN_ARGUMENTS & overrides.keys()
        if resume and meta["run"] is not None:
            model._restore_run(meta["run"], tensors["run"])
        return model

    def _restore_run(self, run: dict, carry: dict) -> None:
        """Put the env and the rollout carry-over back as :meth:`save` found them."""
        restore_state(self.env, run["env"], carry["env"])
        self._last_obs = {key: carry[key].numpy().copy() for key in ("observation", "messages")}
        self._messages_in = carry["messages_in"].clone()
        self._hidden = carry["hidden"].clone() if "hidden" in carry else None
        self._episode = np.asarray(run["episode"], dtype=np.int64)
        self._step = np.asarray(run["step"], dtype=np.int64)
        expected = (self.n_envs, self.num_agents)
        if self._last_obs["observation"].shape[:2] != expected or self._episode.shape != (self.n_envs,):
            raise ValueError(f"the saved run has {self._last_obs['observation'].shape[:2]} worlds x agents, "
                             f"the env {expected}")


def _env_kwargs_to_config(env_kwargs: dict) -> dict:
    """Env arguments as JSON, the noise model as its description."""
    config = {}
    for key, value in env_kwargs.items():
        if key == "noise":
            value = noise_to_config(value)
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError):
            raise TypeError(f"env_kwargs[{key!r}] = {value!r} cannot be saved in a checkpoint (not JSON)") from None
        config[key] = value
    return config


def _env_kwargs_from_config(config: dict) -> dict:
    """Inverse of :func:`_env_kwargs_to_config`."""
    env_kwargs = dict(config)
    if "noise" in env_kwargs:
        env_kwargs["noise"] = noise_from_config(env_kwargs["noise"])
    return env_kwargs
