"""RCL's SB3 callback: team return, episode length, success, message entropy and channel corruption per rollout."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import safe_mean

from baselines.rcl.distributions import MessageEntropyMeter
from baselines.sb3_vecenv import CommVecEnv

__all__ = ["RCLMetricsCallback"]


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
