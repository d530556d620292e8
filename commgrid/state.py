"""The global state's plane order, for centralised critics that see it from one agent's vantage.

``state()`` holds, for every agent in order, its position plane then its goal plane (2K planes), then any planes
every agent shares (e.g. an obstacle map), which stay last from every vantage.
"""

from __future__ import annotations

import numpy as np

from wrappers._checks import check_int
from wrappers.routing import sender_index

__all__ = ["vantage_plane_index"]


def vantage_plane_index(num_agents: int, shared_planes: int = 0) -> np.ndarray:
    """Plane order of the global state from each agent's vantage: its own position and goal, then the others'.

    Args:
        num_agents: K (≥ 1).
        shared_planes: planes after the 2K per-agent ones that every vantage keeps, in place, at the end.

    Returns:
        int array (K, 2K + shared_planes): row ``i`` lists the state planes in agent ``i``'s order.

    Example:
        >>> vantage_plane_index(3).tolist()
        [[0, 1, 2, 3, 4, 5], [2, 3, 0, 1, 4, 5], [4, 5, 0, 1, 2, 3]]
        >>> vantage_plane_index(2, shared_planes=1).tolist()
        [[0, 1, 2, 3, 4], [2, 3, 0, 1, 4]]
    """
    k = check_int("num_agents", num_agents, minimum=1)
    extra = check_int("shared_planes", shared_planes, minimum=0)
    order = np.concatenate([np.arange(k)[:, None], sender_index(k)], axis=1)
    per_agent = (2 * order[:, :, None] + np.arange(2)).reshape(k, 2 * k)
    return np.concatenate([per_agent, np.broadcast_to(2 * k + np.arange(extra), (k, extra))], axis=1)
