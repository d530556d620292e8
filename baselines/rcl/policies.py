"""RCL's SB3 policies: the actor on its own extractor, the critic on another, and an entropy bonus per action group.

:class:`RCLPolicy` (SB3's ``MultiInputPolicy``) and :class:`RecurrentRCLPolicy` (sb3-contrib's
``MultiInputLstmPolicy``) act in ``MultiDiscrete([moves] + [2] * bits)`` through
:class:`~baselines.rcl.distributions.GroupedMultiCategoricalDistribution`. The entropy they hand the algorithm's loss
(``evaluate_actions``) is ``move_entropy_weight · H(move) + message_entropy_weight · H(bits)``, which SB3 multiplies
by the algorithm's ``ent_coef``: RCL sets ``ent_coef=1`` and the two weights to its move and message coefficients.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentMultiInputActorCriticPolicy
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from baselines.rcl.distributions import GroupedMultiCategoricalDistribution, MessageEntropyMeter
from baselines.rcl.extractors import StateExtractor
from wrappers._checks import check_real

__all__ = ["RCLPolicy", "RecurrentRCLPolicy"]


class _SplitCriticMixin:
    """An SB3 actor-critic policy whose critic has its own extractor class, never shared with the actor.

    Also measures the message bits' entropy while a :class:`MessageEntropyMeter` is attached as
    ``message_entropy_meter`` (the metrics callback attaches one for each rollout), and weighs the move's and the
    bits' entropies separately in the entropy it returns for the loss.
    """

    def __init__(
        self,
        *args: Any,
        critic_extractor_class: type[BaseFeaturesExtractor] = StateExtractor,
        critic_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = False,
        move_entropy_weight: float = 1.0,
        message_entropy_weight: float = 1.0,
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
        self.move_entropy_weight = check_real("move_entropy_weight", move_entropy_weight, minimum=0.0)
        self.message_entropy_weight = check_real("message_entropy_weight", message_entropy_weight, minimum=0.0)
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

    @property
    def entropy_weights(self) -> tuple[float, ...]:
        """The weights of the move's and (when the policy sends bits) the bits' entropies in the loss's entropy."""
        return (self.move_entropy_weight, self.message_entropy_weight)[: 1 + bool(self.num_message_bits)]

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> Any:
        distribution = super()._get_action_dist_from_latent(latent_pi)
        if self.message_entropy_meter is not None and self.num_message_bits:
            with th.no_grad():
                self.message_entropy_meter.add(distribution.log_probs[1])
        return distribution

    def evaluate_actions(self, obs: Any, actions: th.Tensor, *args: Any) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """SB3's ``evaluate_actions`` (values, log-probabilities), with the entropy weighted per action group.

        Returns:
            ``(values, log_prob, move_entropy_weight · H(move) + message_entropy_weight · H(bits))``.
        """
        values, log_prob, _ = super().evaluate_actions(obs, actions, *args)
        return values, log_prob, self.action_dist.weighted_entropy(self.entropy_weights)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            critic_extractor_class=self.critic_extractor_class,
            critic_extractor_kwargs=self.critic_extractor_kwargs,
            move_entropy_weight=self.move_entropy_weight,
            message_entropy_weight=self.message_entropy_weight,
        )
        return data


class RCLPolicy(_SplitCriticMixin, MultiInputActorCriticPolicy):
    """SB3's ``MultiInputPolicy`` with the actor on ``features_extractor_class``, the critic on its own extractor.

    Takes SB3's ``MultiInputActorCriticPolicy`` arguments plus ``critic_extractor_class`` (default
    :class:`StateExtractor`) and ``critic_extractor_kwargs``; ``share_features_extractor`` must stay False.

    Example:
        >>> import commgrid
        >>> from baselines.rcl.extractors import GridCommExtractor
        >>> from baselines.sb3_vecenv import CommVecEnv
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
        >>> from baselines.rcl.extractors import GridCommExtractor
        >>> from baselines.sb3_vecenv import CommVecEnv
        >>> env = CommVecEnv(commgrid.make_vector("commgrid/CoordinatedSearchComm-v0", 1, size=5, message_bits=4))
        >>> policy = RecurrentRCLPolicy(env.observation_space, env.action_space, lambda _: 1e-3,
        ...                             features_extractor_class=GridCommExtractor, lstm_hidden_size=8)
        >>> policy.lstm_actor.hidden_size, type(policy.vf_features_extractor).__name__
        (8, 'StateExtractor')
    """
