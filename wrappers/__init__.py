"""Message routing, channel noise models and PettingZoo channel wrappers (numpy, gymnasium, pettingzoo only)."""

from wrappers.comm import CommChannel, NoisyChannel
from wrappers.flatten import FlattenComm
from wrappers.noise import BitFlip, ChannelNoise, Compose, DistanceBitFlip, GilbertElliott, MessageDrop
from wrappers.routing import corrupt, deliver, flatten_links, link_distance, route, sender_index, unflatten_links
from wrappers.vector import VectorCommChannel

__all__ = [
    "BitFlip",
    "ChannelNoise",
    "CommChannel",
    "Compose",
    "DistanceBitFlip",
    "FlattenComm",
    "GilbertElliott",
    "MessageDrop",
    "NoisyChannel",
    "VectorCommChannel",
    "corrupt",
    "deliver",
    "flatten_links",
    "link_distance",
    "route",
    "sender_index",
    "unflatten_links",
]
