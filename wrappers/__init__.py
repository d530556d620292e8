"""Message routing, channel noise models and PettingZoo channel wrappers (numpy, gymnasium, pettingzoo only).

Part of the commgrid distribution (``import commgrid`` checks this line to tell it from PyPI's unrelated
``wrappers``): __distribution__ = "commgrid"
"""

from wrappers.comm import CommChannel, NoisyChannel
from wrappers.flatten import FlattenComm
from wrappers.noise import BitFlip, ChannelNoise, Compose, DistanceBitFlip, DrawnAhead, GilbertElliott, MessageDrop
from wrappers.routing import (
    channel_generator,
    corrupt,
    corrupt_links,
    deliver,
    flatten_links,
    join_on_links,
    link_distance,
    route,
    sender_index,
    stack_on_links,
    unflatten_links,
    unroute,
)
from wrappers.vector import VectorCommChannel

__distribution__ = "commgrid"

__all__ = [
    "BitFlip",
    "ChannelNoise",
    "CommChannel",
    "Compose",
    "DistanceBitFlip",
    "DrawnAhead",
    "FlattenComm",
    "GilbertElliott",
    "MessageDrop",
    "NoisyChannel",
    "VectorCommChannel",
    "channel_generator",
    "corrupt",
    "corrupt_links",
    "deliver",
    "flatten_links",
    "join_on_links",
    "link_distance",
    "route",
    "sender_index",
    "stack_on_links",
    "unflatten_links",
    "unroute",
]
