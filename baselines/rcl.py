"""Reinforced communication learning (RCL) on Stable-Baselines3: message bits are actions, learnt by policy gradient.

Every agent of every world is one slot of a :class:`baselines.sb3_vecenv.CommVecEnv` and all share one policy. The
actor reads only the agent's own observation and the messages it received (:class:`GridCommExtractor`); the critic
reads the global state from the agent's vantage (:class:`StateExtractor`): centralised training, decentralised
execution. SB3 builds separate actor and critic extractors (``share_features_extractor=False``), so no gradient and no
input passes from the state to the actor.

Example:
    >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=2, seed=0, env_kwargs={"size": 5, "message_bits": 4},
    ...             policy_kwargs={"features_extractor_kwargs": {"conv_channels": 4, "features_dim": 16}},
    ...             n_steps=8, batch_size=16)
    >>> model = model.learn(16)
    >>> obs, _ = model.env.venv.reset(seed=1)
    >>> action, _ = model.predict(obs, deterministic=True)
    >>> action["action"].shape, action["message"].shape, action["message"].dtype
    ((2, 2), (2, 2, 4), dtype('bool'))
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentMultiInputActorCriticPolicy
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.distributions import MultiCategoricalDistribution
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.utils import safe_mean
from torch import nn

import commgrid
from baselines.sb3_vecenv import CommVecEnv
from baselines.threads import torch_threads
from wrappers.vector import VectorCommChannel

__all__ = [
    "ALGOS",
    "RCL",
    "GridCommExtractor",
    "GroupedMultiCategoricalDistribution",
    "MessageEntropyMeter",
    "RCLMetricsCallback",
    "RCLPolicy",
    "RecurrentRCLPolicy",
    "StateExtractor",
]

ALGOS = ("ppo", "a2c")
DEFAULT_N_ENVS = 16


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


class _PlanesAndMessagesExtractor(BaseFeaturesExtractor):
    """Conv 3×3 (same padding) ×2 over stacked grid planes (or none: ``conv_channels=0``) → flatten; messages → FC;
    concat → FC, all ReLU."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        plane_keys: tuple[str, ...],
        use_messages: bool,
        conv_channels: int,
        message_dim: int,
        features_dim: int,
    ) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise TypeError(f"observation_space must be a gymnasium Dict, got {observation_space!r}")
        for key in (*plane_keys, *(("messages",) if use_messages else ())):
            if key not in observation_space.spaces:
                raise ValueError(
                    f"{type(self).__name__} reads key {key!r}, missing from the observation space "
                    f"with keys {list(observation_space.spaces)}"
                )
        grid_shapes = {observation_space[key].shape[1:] for key in plane_keys}
        if any(len(observation_space[key].shape) != 3 for key in plane_keys) or len(grid_shapes) != 1:
            raise ValueError(
                f"keys {plane_keys} must be (C, S, S) planes of one grid, got "
                f"{[observation_space[key].shape for key in plane_keys]}"
            )
        if isinstance(conv_channels, bool) or not isinstance(conv_channels, int | np.integer) or conv_channels < 0:
            raise ValueError(f"conv_channels must be a non-negative int, got {conv_channels!r}")
        message_dim = _check_positive_int("message_dim", message_dim)
        super().__init__(observation_space, _check_positive_int("features_dim", features_dim))
        self.plane_keys = plane_keys
        self.use_messages = use_messages
        planes = sum(observation_space[key].shape[0] for key in plane_keys)
        (rows, cols) = grid_shapes.pop()
        if conv_channels:
            self.conv = nn.Sequential(
                nn.Conv2d(planes, conv_channels, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(conv_channels, conv_channels, 3, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            )
        else:  # the one-hot planes straight to the FC layer, as DiffComm's default network
            self.conv = nn.Flatten()
        width = (conv_channels or planes) * rows * cols
        if use_messages:
            self.message_net = nn.Sequential(nn.Linear(observation_space["messages"].n, message_dim), nn.ReLU())
            width += message_dim
        self.head = nn.Sequential(nn.Linear(width, features_dim), nn.ReLU())

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """Features (B, features_dim) of a batch of preprocessed observations."""
        planes = [observations[key] for key in self.plane_keys]
        parts = [self.conv(planes[0] if len(planes) == 1 else th.cat(planes, dim=1))]
        if self.use_messages:
            parts.append(self.message_net(observations["messages"]))
        return self.head(th.cat(parts, dim=1))


class GridCommExtractor(_PlanesAndMessagesExtractor):
    """The actor's features: the agent's own ``observation`` planes and its received ``messages``, nothing else.

    Conv 3×3 (same padding, ReLU) ×2 over the planes → flatten; messages → FC(``message_dim``, ReLU); concat →
    FC(``features_dim``, ReLU) (the paper's actor with 128 channels, 100 and 512 units).

    Args:
        observation_space: a ``Dict`` with ``"observation"`` (C, S, S) and ``"messages"`` (MultiBinary) keys; any
            other key (``"state"``) is ignored.
        conv_channels: channels of both conv layers; 0 (the default, as DiffComm's default network) feeds the
            flattened one-hot planes straight to the FC layer.
        message_dim: width of the messages layer.
        features_dim: width of the output layer.

    Raises:
        TypeError / ValueError: for a space without those keys or non-positive sizes.

    Example:
        >>> space = spaces.Dict(observation=spaces.Box(0, 1, (2, 5, 5)), messages=spaces.MultiBinary(8))
        >>> extractor = GridCommExtractor(space, conv_channels=4, features_dim=16)
        >>> extractor({"observation": th.zeros(3, 2, 5, 5), "messages": th.zeros(3, 8)}).shape
        torch.Size([3, 16])
    """

    def __init__(
        self, observation_space: spaces.Dict, conv_channels: int = 0, message_dim: int = 64, features_dim: int = 128
    ) -> None:
        super().__init__(observation_space, ("observation",), True, conv_channels, message_dim, features_dim)


class StateExtractor(_PlanesAndMessagesExtractor):
    """The critic's features: the global ``state`` from the agent's vantage, optionally with its own view.

    Same layers as :class:`GridCommExtractor`, over the ``state`` planes (stacked with the ``observation`` planes
    when ``include_observation``), with the received ``messages`` when ``include_messages`` (the messages in flight
    are part of the system's Markov state: they drive the receivers' next moves).

    Args:
        observation_space: a ``Dict`` with a ``"state"`` (2K, S, S) key (and the keys the options read).
        conv_channels: channels of both conv layers.
        message_dim: width of the messages layer.
        features_dim: width of the output layer (SB3 needs the actor's width).
        include_observation: also read ``"observation"``.
        include_messages: also read ``"messages"``.

    Example:
        >>> space = spaces.Dict(observation=spaces.Box(0, 1, (2, 5, 5)), messages=spaces.MultiBinary(8),
        ...                     state=spaces.Box(0, 1, (4, 5, 5)))
        >>> critic = StateExtractor(space, conv_channels=4, features_dim=16, include_observation=True)
        >>> critic({"observation": th.zeros(3, 2, 5, 5), "messages": th.zeros(3, 8), "state": th.zeros(3, 4, 5, 5)}
        ...        ).shape
        torch.Size([3, 16])
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        conv_channels: int = 0,
        message_dim: int = 64,
        features_dim: int = 128,
        include_observation: bool = False,
        include_messages: bool = True,
    ) -> None:
        plane_keys = ("state", "observation") if include_observation else ("state",)
        super().__init__(observation_space, plane_keys, include_messages, conv_channels, message_dim, features_dim)


class MessageEntropyMeter:
    """Running mean of the binary entropy (bits) of a policy's message-bit distributions.

    Example:
        >>> meter = MessageEntropyMeter()
        >>> meter.add(th.log(th.tensor([[[0.5, 0.5], [1.0, 1e-30]]])))
        >>> round(meter.mean(), 3)
        0.5
    """

    def __init__(self) -> None:
        self.total = 0.0
        self.count = 0

    def add(self, log_probs: th.Tensor) -> None:
        """Add a batch of per-bit log-probabilities shaped (B, bits, 2).

        Args:
            log_probs: normalised log-probabilities of 0 and 1 for every bit.
        """
        entropy = -(log_probs.exp() * log_probs).sum(dim=-1) / math.log(2.0)
        self.total += float(entropy.sum())
        self.count += entropy.numel()

    def mean(self) -> float:
        """Mean entropy over every bit added (nan before any).

        Returns:
            The mean, in bits (0 deterministic, 1 a fair coin).
        """
        return self.total / self.count if self.count else float("nan")


class GroupedMultiCategoricalDistribution(MultiCategoricalDistribution):
    """SB3's MultiCategorical distribution computed per group of same-size dimensions, not per dimension.

    The same distribution as :class:`stable_baselines3.common.distributions.MultiCategoricalDistribution` (same
    logits layout, log-probabilities and entropies), but a group of G dimensions of n choices is one (B, G, n)
    tensor, so the move and 40 message bits cost two softmaxes instead of 41 ``Categorical`` objects.

    Args:
        action_dims: choices per dimension (``MultiDiscrete.nvec``).
        group_sizes: dimensions per group, in order, summing to ``len(action_dims)``; a group's dimensions must
            have the same number of choices.

    Raises:
        ValueError: for groups that do not tile the dimensions or mix sizes.

    Example:
        >>> dist = GroupedMultiCategoricalDistribution([5, 2, 2], [1, 2]).proba_distribution(th.zeros(1, 9))
        >>> round(dist.log_prob(th.tensor([[4, 0, 1]])).exp().item(), 6)  # 1/5 · 1/2 · 1/2
        0.05
        >>> [tuple(log_probs.shape) for log_probs in dist.log_probs]
        [(1, 1, 5), (1, 2, 2)]
    """

    def __init__(self, action_dims: list[int], group_sizes: list[int]) -> None:
        super().__init__(list(action_dims))
        if sum(group_sizes) != len(self.action_dims) or min(group_sizes, default=1) < 1:
            raise ValueError(f"group_sizes must tile the {len(self.action_dims)} action dims, got {group_sizes!r}")
        starts = np.cumsum([0, *group_sizes])[:-1]
        self.groups = []
        for start, count in zip(starts.tolist(), group_sizes, strict=True):
            sizes = set(self.action_dims[start : start + count])
            if len(sizes) != 1:
                raise ValueError(f"a group's dims must have one size, got sizes {sorted(sizes)} at dims {start}..")
            self.groups.append((start, count, sizes.pop()))
        self.log_probs: list[th.Tensor] = []

    def proba_distribution(self, action_logits: th.Tensor) -> GroupedMultiCategoricalDistribution:
        """Set the distribution from flat logits (B, Σ action_dims); returns self."""
        offsets = np.cumsum([0] + [count * size for _, count, size in self.groups])
        self.log_probs = [
            th.log_softmax(action_logits[:, lo:hi].reshape(-1, count, size), dim=-1)
            for lo, hi, (_, count, size) in zip(offsets[:-1].tolist(), offsets[1:].tolist(), self.groups, strict=True)
        ]
        return self

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """Log-probability (B,) of integer actions (B, D)."""
        actions = actions.long()
        return sum(
            log_probs.gather(-1, actions[:, start : start + count, None]).sum(dim=(1, 2))
            for log_probs, (start, count, _) in zip(self.log_probs, self.groups, strict=True)
        )

    def entropy(self) -> th.Tensor:
        """Entropy (B,) in nats, summed over dimensions."""
        return sum(-(log_probs.exp() * log_probs).sum(dim=(1, 2)) for log_probs in self.log_probs)

    def sample(self) -> th.Tensor:
        """Draw actions (B, D) (from torch's generator, as SB3's distributions do)."""
        return th.cat(
            [
                th.multinomial(log_probs.exp().reshape(-1, size), 1).reshape(-1, count)
                for log_probs, (_, count, size) in zip(self.log_probs, self.groups, strict=True)
            ],
            dim=1,
        )

    def mode(self) -> th.Tensor:
        """The most likely actions (B, D)."""
        return th.cat([log_probs.argmax(dim=-1) for log_probs in self.log_probs], dim=1)


class _SplitCriticMixin:
    """An SB3 actor-critic policy whose critic has its own extractor class, never shared with the actor.

    Also measures the message bits' entropy while a :class:`MessageEntropyMeter` is attached as
    ``message_entropy_meter`` (the metrics callback attaches one for each rollout).
    """

    def __init__(
        self,
        *args: Any,
        critic_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        critic_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = False,
        **kwargs: Any,
    ) -> None:
        if share_features_extractor:
            raise ValueError(
                "share_features_extractor must be False: the actor must never read the critic's inputs, got True"
            )
        critic_extractor_kwargs = dict(critic_extractor_kwargs or {})
        if "features_dim" in critic_extractor_kwargs:
            raise ValueError(
                "critic_extractor_kwargs may not set features_dim: SB3 gives actor and critic one width, set it in "
                f"features_extractor_kwargs (got {critic_extractor_kwargs['features_dim']!r})"
            )
        self.critic_extractor_class = critic_extractor_class
        self.critic_extractor_kwargs = critic_extractor_kwargs
        self.message_entropy_meter: MessageEntropyMeter | None = None
        super().__init__(*args, share_features_extractor=False, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        if not isinstance(self.action_space, spaces.MultiDiscrete):
            raise TypeError(f"RCL policies act in MultiDiscrete([moves] + [2] * bits), got {self.action_space}")
        dims = self.action_space.nvec.tolist()
        self.action_dist = GroupedMultiCategoricalDistribution(dims, [1] + ([len(dims) - 1] if len(dims) > 1 else []))
        self.vf_features_extractor = self.critic_extractor_class(
            self.observation_space, features_dim=self.features_dim, **self.critic_extractor_kwargs
        )
        super()._build(lr_schedule)

    @property
    def num_message_bits(self) -> int:
        """Message bits in the action (every action dimension after the move)."""
        return int(self.action_space.nvec.size) - 1

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Any:
        distribution = super()._get_action_dist_from_latent(latent_pi)
        if self.message_entropy_meter is not None and self.num_message_bits:
            with th.no_grad():
                self.message_entropy_meter.add(distribution.log_probs[1])
        return distribution

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            critic_extractor_class=self.critic_extractor_class, critic_extractor_kwargs=self.critic_extractor_kwargs
        )
        return data


class RCLPolicy(_SplitCriticMixin, MultiInputActorCriticPolicy):
    """SB3's ``MultiInputPolicy`` with the actor on ``features_extractor_class``, the critic on its own extractor.

    Takes SB3's ``MultiInputActorCriticPolicy`` arguments plus ``critic_extractor_class`` (default
    :class:`StateExtractor`) and ``critic_extractor_kwargs``; ``share_features_extractor`` must stay False.

    Example:
        >>> import commgrid
        >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 1, size=5, message_bits=4))
        >>> policy = RCLPolicy(env.observation_space, env.action_space, lambda _: 1e-3,
        ...                    features_extractor_class=GridCommExtractor)
        >>> type(policy.pi_features_extractor).__name__, type(policy.vf_features_extractor).__name__
        ('GridCommExtractor', 'StateExtractor')
    """


class RecurrentRCLPolicy(_SplitCriticMixin, RecurrentMultiInputActorCriticPolicy):
    """sb3-contrib's ``MultiInputLstmPolicy`` with the actor/critic split of :class:`RCLPolicy`.

    The actor's LSTM runs on the actor's features, the critic's own LSTM on the critic's features.

    Example:
        >>> import commgrid
        >>> env = CommVecEnv(commgrid.make_vector("commgrid/CoordinatedSearchComm-v0", 1, size=5, message_bits=4))
        >>> policy = RecurrentRCLPolicy(env.observation_space, env.action_space, lambda _: 1e-3,
        ...                             features_extractor_class=GridCommExtractor, lstm_hidden_size=8)
        >>> policy.lstm_actor.hidden_size, type(policy.vf_features_extractor).__name__
        (8, 'StateExtractor')
    """


class RCLMetricsCallback(BaseCallback):
    """Record RCL's metrics through SB3's logger at the end of every rollout.

    Keys: ``rollout/ep_rew_mean`` (team return), ``rollout/ep_len_mean``, ``rollout/success_rate`` (over SB3's
    buffer of the last 100 episodes, the values SB3 itself logs), ``rollout/env_steps`` (world-steps so far),
    ``train/message_bit_entropy`` (mean binary entropy, in bits, of the policy's message-bit distributions at every
    observation of the rollout; not recorded without message actions) and ``train/corrupted_symbol_fraction``
    (fraction of the symbols delivered during the rollout that differ from what was sent; 0 on noise-free channels).

    Args:
        env: the :class:`CommVecEnv` the model trains on (its symbol counters are read).

    Example:
        >>> import commgrid
        >>> callback = RCLMetricsCallback(CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 1)))
        >>> callback.env.num_envs
        2
    """

    def __init__(self, env: CommVecEnv) -> None:
        super().__init__()
        if not isinstance(env, CommVecEnv):
            raise TypeError(f"env must be a CommVecEnv, got {type(env).__name__}")
        self.env = env
        self._meter = MessageEntropyMeter()
        self._symbols_at_start = (0, 0)

    def _on_rollout_start(self) -> None:
        self._meter = MessageEntropyMeter()
        self.model.policy.message_entropy_meter = self._meter
        self._symbols_at_start = (self.env.symbols_delivered, self.env.symbols_corrupted)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.model.policy.message_entropy_meter = None  # also when a callback stopped a rollout early

    def _on_rollout_end(self) -> None:
        self.model.policy.message_entropy_meter = None
        record = self.logger.record
        episodes = self.model.ep_info_buffer
        if episodes:
            record("rollout/ep_rew_mean", safe_mean([episode["r"] for episode in episodes]))
            record("rollout/ep_len_mean", safe_mean([episode["l"] for episode in episodes]))
        if self.model.ep_success_buffer:
            record("rollout/success_rate", safe_mean(self.model.ep_success_buffer))
        record("rollout/env_steps", self.model.num_timesteps // self.env.num_agents)
        if self._meter.count:
            record("train/message_bit_entropy", self._meter.mean())
        delivered = self.env.symbols_delivered - self._symbols_at_start[0]
        corrupted = self.env.symbols_corrupted - self._symbols_at_start[1]
        if delivered:
            record("train/corrupted_symbol_fraction", corrupted / delivered)


def _algo_class(algo: Any, recurrent: bool) -> type[BaseAlgorithm]:
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if recurrent and algo != "ppo":
        raise ValueError(f"recurrent=True needs algo='ppo' (sb3-contrib has only RecurrentPPO), got algo={algo!r}")
    if recurrent:
        return RecurrentPPO
    return PPO if algo == "ppo" else A2C


def _default_algo_kwargs(algo: str) -> dict[str, Any]:
    """RCL's defaults: the paper's γ = 0.95, entropy 0.01 and 128-step rollouts (PPO), SB3's defaults otherwise."""
    common = {"gamma": 0.95, "ent_coef": 0.01}
    if algo == "ppo":
        return {**common, "n_steps": 128, "n_epochs": 4}
    return {**common, "n_steps": 16}


def _default_policy_kwargs(centralised_critic: bool, recurrent: bool) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "features_extractor_class": GridCommExtractor,
        "critic_extractor_class": StateExtractor if centralised_critic else GridCommExtractor,
        "net_arch": {"pi": [], "vf": []},
    }
    if recurrent:
        kwargs["lstm_hidden_size"] = 128
    return kwargs


class RCL:
    """Reinforced communication learning: PPO or A2C (SB3) with message bits as actions, one shared policy.

    ``RCL(env, ...)`` builds a :class:`baselines.sb3_vecenv.CommVecEnv` (N worlds × K agents = N·K SB3 slots) and an
    SB3 model whose actor (:class:`GridCommExtractor`) sees only the agent's observation and received messages, and
    whose critic (:class:`StateExtractor`) sees the global state from the agent's vantage.

    Timesteps: every budget here (``learn``'s ``total_timesteps``) counts env-steps, i.e. steps of one world; SB3's
    own counter (``model.num_timesteps``, ``time/total_timesteps`` in its logs) counts slots, K per world-step, so it
    reads K times higher. SB3 trains whole rollouts, so a run may overshoot the budget by up to one rollout.

    No communication (``no_comm=True``): the policy has no message actions (``MultiDiscrete([5])``); the env sends
    all-zero messages and every received message given to the policy is replaced by zeros, so nothing passes between
    agents even over a noisy channel; ``predict`` returns all-False messages.

    Seeding: ``seed`` goes to SB3, which seeds the env (at its first reset), the action space and, by SB3's design,
    the global python/numpy/torch generators; the same seed gives the same parameters and actions.

    Threads: torch runs with ``num_threads`` threads inside ``learn`` and ``predict`` (the previous count is restored
    after); small networks on 2 cores run fastest single-threaded. ``None`` leaves torch's setting alone.

    Args:
        env: a comm id of :data:`commgrid.COMM_ENV_IDS` (built with ``commgrid.make_vector(env, n_envs,
            **env_kwargs)``) or a :class:`wrappers.VectorCommChannel`.
        algo: ``"ppo"`` or ``"a2c"``.
        recurrent: use sb3-contrib's ``RecurrentPPO`` with an LSTM policy (for the search task; PPO only).
        n_envs: number of worlds N (default 16 for an id; for a VectorCommChannel, None or its ``num_envs``).
        seed: seed for SB3 and the env, or None.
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
        **algo_kwargs: SB3 algorithm arguments over RCL's defaults (γ = 0.95, ``ent_coef=0.01``; PPO ``n_steps=128``,
            ``n_epochs=4`` and ``batch_size`` an eighth of the rollout ``n_steps·N·K``, i.e. 512 for 16 worlds of
            2 agents, or the whole rollout if 8 does not divide it; A2C ``n_steps=16``).

    Raises:
        ValueError: for an unknown ``algo`` or id, recurrent A2C, bad sizes, or arguments that do not fit ``env``.
        TypeError: for an ``env`` of another type.

    Example:
        >>> RCL("commgrid/HiddenGoalComm-v0", algo="sac")
        Traceback (most recent call last):
        ...
        ValueError: algo must be one of ('ppo', 'a2c'), got 'sac'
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
        **algo_kwargs: Any,
    ) -> None:
        algo_class = _algo_class(algo, recurrent)
        if num_threads is not None:
            num_threads = _check_positive_int("num_threads", num_threads)
        self.config = {
            "algo": algo,
            "recurrent": bool(recurrent),
            "no_comm": bool(no_comm),
            "centralised_critic": bool(centralised_critic),
            "num_threads": num_threads,
            **_env_config(env, n_envs, env_kwargs),
        }
        self.env = _build_env(env, self.config)
        self.config.update(num_agents=self.env.num_agents, message_bits=self.env.message_bits)
        kwargs = {**_default_algo_kwargs(algo), **algo_kwargs}
        if algo == "ppo" and "batch_size" not in kwargs:
            rollout = kwargs["n_steps"] * self.env.num_envs
            kwargs["batch_size"] = rollout // 8 if rollout % 8 == 0 else rollout
        full_policy_kwargs = {**_default_policy_kwargs(centralised_critic, recurrent), **(policy_kwargs or {})}
        policy_class = RecurrentRCLPolicy if recurrent else RCLPolicy
        with torch_threads(num_threads):
            self.model = algo_class(
                policy_class,
                self.env,
                seed=seed,
                policy_kwargs=full_policy_kwargs,
                verbose=verbose,
                tensorboard_log=tensorboard_log,
                device=device,
                **kwargs,
            )

    @property
    def num_agents(self) -> int:
        """K, agents per world."""
        return self.config["num_agents"]

    @property
    def num_episodes(self) -> int:
        """Episodes (of whole worlds) finished in training so far."""
        return 0 if self.env is None else self.env.episodes_finished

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
        self, total_timesteps: int, callback: Any = None, progress_bar: bool = False, log_interval: int = 1
    ) -> RCL:
        """Train for ``total_timesteps`` more env-steps (world-steps; SB3 counts K per world-step).

        Args:
            total_timesteps: env-steps to add (≥ 1).
            callback: an SB3 callback, a list of them, or a callable ``(locals, globals) -> bool``; runs beside
                RCL's :class:`RCLMetricsCallback`.
            progress_bar: show SB3's progress bar.
            log_interval: write the logs every this many rollouts (SB3's A2C default of 100 suits its 5-step
                rollouts, not RCL's).

        Returns:
            self.

        Raises:
            ValueError: for a non-positive budget or a model loaded without an env.

        Example:
            >>> model = RCL("commgrid/HiddenGoalComm-v0", n_envs=1, env_kwargs={"size": 5}, n_steps=4,
            ...             batch_size=8)
            >>> model.learn(4).model.num_timesteps  # one rollout: 4 world-steps of 2 agents
            8
        """
        total_timesteps = _check_positive_int("total_timesteps", total_timesteps)
        log_interval = _check_positive_int("log_interval", log_interval)
        if self.env is None:
            raise ValueError("this RCL has no env (loaded without one); load it again with env=...")
        callbacks: list[BaseCallback] = [RCLMetricsCallback(self.env)]
        extra = callback if isinstance(callback, list) else [] if callback is None else [callback]
        for item in extra:
            callbacks.append(item if isinstance(item, BaseCallback) else ConvertCallback(item))
        algo = self.config["algo"]
        with torch_threads(self.config["num_threads"]):
            self.model.learn(
                total_timesteps * self.num_agents,
                callback=CallbackList(callbacks),
                progress_bar=progress_bar,
                log_interval=log_interval,
                reset_num_timesteps=False,
                tb_log_name=f"RCL_{algo}{'_lstm' if self.config['recurrent'] else ''}",
            )
        return self

    def predict(
        self,
        obs: Mapping[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """Act for every agent of N worlds from the batched comm face's observation (no global state needed).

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
        slot_obs, worlds = self._slot_obs(obs)
        k = self.num_agents
        if episode_start is not None:
            episode_start = np.asarray(episode_start, dtype=bool)
            if episode_start.shape != (worlds,):
                raise ValueError(f"episode_start must have shape ({worlds},), got {episode_start.shape}")
            episode_start = np.repeat(episode_start, k)
        with torch_threads(self.config["num_threads"]):
            actions, state = self.model.predict(slot_obs, state, episode_start, deterministic)
        actions = actions.reshape(worlds, k, -1)
        if self.config["no_comm"]:
            messages = np.zeros((worlds, k, self.message_bits), dtype=bool)
        else:
            messages = actions[..., 1:].astype(bool)
        return {"action": actions[..., 0].astype(np.int64), "message": messages}, state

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

    def save(self, path: str | os.PathLike) -> None:
        """Save the model and RCL's settings to a zip file (SB3's format).

        Args:
            path: file path (SB3 adds ``.zip`` if missing).

        Example:
            >>> import pathlib, tempfile
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "rcl"
            >>> RCL("commgrid/HiddenGoalComm-v0", n_envs=1).save(path)
            >>> path.with_suffix(".zip").exists()
            True
        """
        self.model.rcl_config = dict(self.config)
        self.model.save(path)

    @classmethod
    def load(
        cls, path: str | os.PathLike, env: str | VectorCommChannel | None = None, device: str = "cpu"
    ) -> RCL:
        """Load a model saved by :meth:`save`.

        Args:
            path: the saved zip file.
            env: the env to continue training on (a comm id or a VectorCommChannel); None rebuilds the saved id
                with its saved arguments, or, for a model trained on a VectorCommChannel, loads it without an env
                (``predict`` works, ``learn`` needs an env).
            device: torch device.

        Returns:
            The RCL.

        Raises:
            ValueError: if the file was not saved by :meth:`save` or ``env`` does not fit the model's spaces.

        Example:
            >>> import pathlib, tempfile
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "rcl.zip"
            >>> RCL("commgrid/HiddenGoalNoisyComm-v0", n_envs=2, algo="a2c").save(path)
            >>> loaded = RCL.load(path)
            >>> loaded.config["algo"], loaded.env.num_worlds
            ('a2c', 2)
        """
        data, _, _ = load_from_zip_file(path, device=device, print_system_info=False)
        if not data or "rcl_config" not in data:
            raise ValueError(f"{os.fspath(path)!r} was not saved by RCL.save (no rcl_config)")
        saved = dict(data["rcl_config"])
        algo_class = _algo_class(saved["algo"], saved["recurrent"])
        config = dict(saved)
        if isinstance(env, str):
            env_kwargs = saved["env_kwargs"] if env == saved["env_id"] else None
            config.update(_env_config(env, saved["n_envs"], env_kwargs))
        elif env is not None:
            config.update(_env_config(env, None, None))
        elif saved["env_id"] is not None:
            env = saved["env_id"]
        self = cls.__new__(cls)
        self.config = config
        self.env = None if env is None else _build_env(env, config)
        if self.env is not None:
            config.update(num_agents=self.env.num_agents, message_bits=self.env.message_bits)
        with torch_threads(config["num_threads"]):
            self.model = algo_class.load(path, env=self.env, device=device)
        return self


def _env_config(env: Any, n_envs: int | None, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """What :func:`_build_env` needs and :meth:`RCL.save` stores about the env."""
    if isinstance(env, str):
        if env not in commgrid.COMM_ENV_IDS:
            raise ValueError(f"env must be one of the comm ids {list(commgrid.COMM_ENV_IDS)}, got {env!r}")
        n_envs = DEFAULT_N_ENVS if n_envs is None else _check_positive_int("n_envs", n_envs)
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
