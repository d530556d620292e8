"""SB3's PPO, A2C and sb3-contrib's RecurrentPPO, trained for exactly the steps asked.

SB3 collects whole rollouts of ``n_steps`` per env and checks the budget only between them, so ``learn(b)`` trains up
to a rollout more than ``b`` (one rollout even for ``b = 1``). These subclasses end on the budget: when fewer than
``n_steps`` steps per env remain, the last rollout collects just those, into a rollout buffer of that length, and the
algorithm trains on it as on any rollout (a shorter rollout: the same bootstrapping at its end). Every rollout but a
budget's last is ``n_steps`` long, as in SB3.

Example:
    >>> import commgrid
    >>> from baselines.rcl.policies import RCLPolicy
    >>> from baselines.sb3_vecenv import CommVecEnv
    >>> env = CommVecEnv(commgrid.make_vector("commgrid/HiddenGoalComm-v0", 2, size=3, message_bits=2))
    >>> model = ExactPPO(RCLPolicy, env, n_steps=8, batch_size=8, n_epochs=1)
    >>> model.learn(3 * env.num_envs).num_timesteps  # 3 steps of each of the 4 slots, not a rollout of 8
    12
"""

from __future__ import annotations

from collections.abc import Callable

from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentDictRolloutBuffer, RecurrentRolloutBuffer
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["ExactA2C", "ExactPPO", "ExactRecurrentPPO"]


class _ExactBudgetMixin:
    """Collect no more steps than the budget of the current ``learn`` call leaves.

    ``stop_before_rollout``, when set, is asked before each rollout (that is, after each update): True ends
    training there, as an exhausted budget does (RCL's episode budgets).
    """

    stop_before_rollout: Callable[[], bool] | None = None

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        """SB3's ``collect_rollouts``, for ``min(n_rollout_steps, steps left per env)`` steps; False if none is left
        or ``stop_before_rollout()`` says stop."""
        steps = min(n_rollout_steps, (self._total_timesteps - self.num_timesteps) // env.num_envs)
        if steps < 1 or (self.stop_before_rollout is not None and self.stop_before_rollout()):
            return False
        self.rollout_buffer = self._buffer_of_length(steps)  # train() reads self.rollout_buffer
        return super().collect_rollouts(env, callback, self.rollout_buffer, steps)

    def _buffer_of_length(self, steps: int) -> RolloutBuffer:
        buffers = vars(self).setdefault("_buffers_by_length", {})
        buffers.setdefault(self.rollout_buffer.buffer_size, self.rollout_buffer)
        if steps not in buffers:
            for length in [length for length in buffers if length != self.n_steps]:
                del buffers[length]  # keep at most one short buffer beside the full one
            buffers[steps] = self._make_rollout_buffer(steps)
        return buffers[steps]

    def _make_rollout_buffer(self, steps: int) -> RolloutBuffer:
        return self.rollout_buffer_class(
            steps,
            self.observation_space,
            self.action_space,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
            **self.rollout_buffer_kwargs,
        )


class ExactPPO(_ExactBudgetMixin, PPO):
    """SB3's PPO, whose ``learn(b)`` trains exactly ``b`` timesteps when ``b`` is a multiple of ``n_envs``."""


class ExactA2C(_ExactBudgetMixin, A2C):
    """SB3's A2C, whose ``learn(b)`` trains exactly ``b`` timesteps when ``b`` is a multiple of ``n_envs``."""


class ExactRecurrentPPO(_ExactBudgetMixin, RecurrentPPO):
    """sb3-contrib's RecurrentPPO, whose ``learn(b)`` trains exactly ``b`` timesteps when ``b`` is a multiple of
    ``n_envs``."""

    def _make_rollout_buffer(self, steps: int) -> RolloutBuffer:
        lstm = self.policy.lstm_actor
        buffer_class = (
            RecurrentDictRolloutBuffer if isinstance(self.rollout_buffer, RecurrentDictRolloutBuffer) else
            RecurrentRolloutBuffer
        )
        return buffer_class(
            steps,
            self.observation_space,
            self.action_space,
            (steps, lstm.num_layers, self.n_envs, lstm.hidden_size),
            self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
        )


ALGORITHM_CLASSES: dict[tuple[str, bool], type[OnPolicyAlgorithm]] = {
    ("ppo", False): ExactPPO,
    ("a2c", False): ExactA2C,
    ("ppo", True): ExactRecurrentPPO,
}
