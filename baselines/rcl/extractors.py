"""RCL's feature extractors: the actor's (own observation and received messages) and the critic's (global state).

SB3 builds separate actor and critic extractors (``share_features_extractor=False``), so nothing of the global state
reaches the actor: centralised training, decentralised execution.
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from wrappers._checks import check_int, positive_int

__all__ = ["GridCommExtractor", "StateExtractor"]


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
        conv_channels = check_int("conv_channels", conv_channels, minimum=0)
        message_dim = positive_int("message_dim", message_dim)
        super().__init__(observation_space, positive_int("features_dim", features_dim))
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
