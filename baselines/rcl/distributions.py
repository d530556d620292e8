"""RCL's action distribution (the move and the message bits as grouped categoricals) and a message-entropy meter."""

from __future__ import annotations

import math

import numpy as np
import torch as th
from stable_baselines3.common.distributions import MultiCategoricalDistribution

__all__ = ["GroupedMultiCategoricalDistribution", "MessageEntropyMeter"]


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

    :meth:`sample` draws from :attr:`generator` when one is set (RCL's ``predict`` sets its own), else from torch's
    default generator.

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
        self.generator: th.Generator | None = None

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

    def group_entropies(self) -> list[th.Tensor]:
        """Entropy (B,) in nats of each group, summed over its dimensions (RCL: the move's, then the bits')."""
        return [-(log_probs.exp() * log_probs).sum(dim=(1, 2)) for log_probs in self.log_probs]

    def entropy(self) -> th.Tensor:
        """Entropy (B,) in nats, summed over dimensions."""
        return sum(self.group_entropies())

    def weighted_entropy(self, weights: tuple[float, ...]) -> th.Tensor:
        """Σ_g weights[g] · entropy of group g, (B,): an entropy bonus with a coefficient per group.

        Example:
            >>> dist = GroupedMultiCategoricalDistribution([4, 2, 2], [1, 2]).proba_distribution(th.zeros(1, 8))
            >>> [round(h.item() / math.log(2), 6) for h in dist.group_entropies()]  # 2 bits, then 2 × 1 bit
            [2.0, 2.0]
            >>> round(dist.weighted_entropy((1.0, 0.0)).item() / math.log(2), 6)
            2.0
        """
        if len(weights) != len(self.groups):
            raise ValueError(f"weights must have one entry per group ({len(self.groups)}), got {weights!r}")
        return sum(weight * entropy for weight, entropy in zip(weights, self.group_entropies(), strict=True))

    def sample(self) -> th.Tensor:
        """Draw actions (B, D) from :attr:`generator` (torch's default generator while it is None, as in SB3)."""
        return th.cat(
            [
                th.multinomial(log_probs.exp().reshape(-1, size), 1, generator=self.generator).reshape(-1, count)
                for log_probs, (_, count, size) in zip(self.log_probs, self.groups, strict=True)
            ],
            dim=1,
        )

    def mode(self) -> th.Tensor:
        """The most likely actions (B, D)."""
        return th.cat([log_probs.argmax(dim=-1) for log_probs in self.log_probs], dim=1)
