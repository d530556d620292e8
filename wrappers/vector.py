"""The batched comm face: bitstring messages, optionally noisy, over N worlds of a batched env, arrays (N, K, ...)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from wrappers._checks import check_choice, positive_int
from wrappers.comm import MESSAGE_SPACES, bit_space, channel_noise, check_noise
from wrappers.noise import ChannelNoise
from wrappers.routing import channel_generator, check_distance_metric, link_distance, sender_index

__all__ = ["BatchedEnv", "VectorCommChannel"]

# module constants: CPython 3.11 does not specialise reads of numpy's module attributes (~340 instructions each)
_NDARRAY, _BOOL, _INT8 = np.ndarray, np.dtype(np.bool_), np.dtype(np.int8)


class BatchedEnv(Protocol):
    """What the batched comm face needs of a batched env (``commgrid.GridVectorEnv`` is one)."""

    num_envs: int
    num_agents: int

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]: ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]: ...


class VectorCommChannel:
    """Give every agent of N worlds a ``bits``-bit message per step and deliver it, through ``noise`` if given.

    It takes the channel arguments :class:`wrappers.CommChannel` takes, routes in the same sender order, corrupts
    with the same drawn-ahead model (:func:`wrappers.comm.channel_noise`) and derives its generator from the reset
    seed with the same :func:`wrappers.routing.channel_generator`, so one world here and the PettingZoo face deliver
    the same bits for the same seed, and N worlds here what :func:`wrappers.routing.deliver` does (both tested).

    Observations are a dict: ``"observation"`` the env's (N, K, ...) observation and ``"messages"`` the received bits
    (N, K, (K-1)·bits) int8, sender-major, a new array every step (one kept from an earlier step never changes; the
    env's ``"observation"`` may be its own buffer). What agent i sends at step t is received in the observation step t
    returns; a world that finished resets with zero messages, and the messages delivered on its last step are in
    ``info["final_messages"]`` beside ``info["final_obs"]``. Noise-dependent on distance reads the positions after the
    move, as the PettingZoo face does.

    Args:
        venv: a batched env (see :class:`BatchedEnv`) whose step info marks finished worlds with ``final_index``.
        message_bits: bits per agent per step (≥ 1).
        noise: a :class:`wrappers.noise.ChannelNoise`, or None for a noise-free channel.
        distance_metric: "manhattan" or "chebyshev", for noise that depends on the sender–receiver distance (read
            from ``venv.positions()``).
        message_space: "multibinary" (default) or "multidiscrete": the type of :attr:`single_message_space` and
            :attr:`single_messages_space`, as for the PettingZoo face (the arrays are the same either way).

    Raises:
        TypeError: if ``venv`` is not a batched env (no ``num_envs``, ``num_agents``, ``reset`` and ``step``), or
            for a bad type of ``message_bits``, ``noise``, ``distance_metric`` or ``message_space``.
        ValueError: for a bad value of those, or fewer than two agents.

    Example:
        >>> import commgrid
        >>> from wrappers import BitFlip
        >>> venv = VectorCommChannel(commgrid.make_vector("commgrid/HiddenGoal-v0", 4), 8, noise=BitFlip(0.1, 0.05))
        >>> obs, info = venv.reset(seed=0)
        >>> obs["messages"].shape
        (4, 2, 8)
        >>> obs, rewards, terminated, truncated, info = venv.step(np.zeros((4, 2), int), np.ones((4, 2, 8), bool))
        >>> bool(obs["messages"].mean() > 0.8)
        True
    """

    def __init__(
        self,
        venv: BatchedEnv,
        message_bits: int = 40,
        noise: ChannelNoise | None = None,
        distance_metric: str = "manhattan",
        message_space: str = "multibinary",
    ) -> None:
        missing = [name for name in ("num_envs", "num_agents", "reset", "step") if not hasattr(venv, name)]
        if missing or not (callable(venv.reset) and callable(venv.step)):
            raise TypeError(
                f"venv must be a batched env such as commgrid.GridVectorEnv (num_envs, num_agents, reset, step), "
                f"got {type(venv).__name__} {venv!r:.80}"
            )
        self.message_bits = positive_int("message_bits", message_bits)
        self.noise = check_noise(noise)
        self.distance_metric = check_distance_metric(distance_metric)
        self.message_space = check_choice("message_space", message_space, MESSAGE_SPACES)
        self.venv = venv
        self._noise = channel_noise(noise)
        self.num_envs = positive_int("venv.num_envs", venv.num_envs)
        self.num_agents = positive_int("venv.num_agents", venv.num_agents)
        if self.num_agents < 2:
            raise ValueError(f"a channel needs at least two agents, got venv.num_agents = {self.num_agents}")
        self.single_message_space = bit_space(self.message_space, self.message_bits)
        self.single_messages_space = bit_space(self.message_space, (self.num_agents - 1) * self.message_bits)
        self._shape = (self.num_envs, self.num_agents, self.message_bits)
        self._link_shape = (self.num_envs, self.num_agents, self.num_agents - 1)
        self._messages_shape = (self.num_envs, self.num_agents, (self.num_agents - 1) * self.message_bits)
        self._links_shape = (*self._link_shape, self.message_bits)
        self._senders = sender_index(self.num_agents).reshape(-1)  # the links' senders, receiver-major
        self._received = np.zeros(self._messages_shape, np.int8)
        self._rng: np.random.Generator | None = None

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.venv, name)

    def reset(self, seed: int | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Reset every world with zero messages; ``seed`` seeds the env and, derived from it, the channel.

        Raises:
            TypeError, ValueError: for a seed that is not None or an int in [0, 2**64 - 1], before anything changes.
        """
        rng = channel_generator(seed, self._rng)  # checks the seed before anything changes
        obs, info = self.venv.reset(seed=seed)
        self._rng = rng
        if self._noise is not None:
            self._noise.reset(self._rng, self._link_shape)
        self._received = np.zeros(self._messages_shape, np.int8)  # what was delivered last (read by some tests)
        return {"observation": obs, "messages": self._received}, info

    def step(
        self, actions: np.ndarray, messages: np.ndarray
    ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step the env with (N, K) actions and send (N, K, bits) messages (bool, or integers 0/1).

        Returns:
            ``(obs, rewards, terminated, truncated, info)`` with the received bits in ``obs["messages"]``.
        """
        rng, noise = self._rng, self._noise  # locals: the class's __getattr__ keeps CPython from specialising self.x
        if rng is None:
            raise ValueError("step() called before reset()")
        sent = self._check_messages(messages)
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        # wrappers.routing.deliver with its shapes worked out once: route (a new array, (N, K·(K-1), B): for K = 2
        # the messages' shape), corrupt it in place, lay each receiver's links end to end
        received = sent.take(self._senders, axis=1)
        if noise is not None and not noise.flip_in_place(received, rng):
            received = self._corrupted(received, noise, rng)
        elif self.num_agents > 2:
            received = received.reshape(self._messages_shape)
        received = received.view(_INT8)
        if "final_index" in info:
            index = info["final_index"]
            info["final_messages"] = received[index]  # indexing by an index array copies
            received[index] = 0
            if noise is not None and not noise.memoryless:  # a memoryless model has nothing to reset
                mask = np.zeros(self.num_envs, dtype=bool)
                mask[index] = True
                noise.reset(rng, self._link_shape, mask)
        self._received = received
        return {"observation": obs, "messages": received}, rewards, terminated, truncated, info

    def _corrupted(self, routed: np.ndarray, noise: ChannelNoise, rng: np.random.Generator) -> np.ndarray:
        """The routed copy ``(N, K·(K-1), B)`` passed through ``noise`` on the links, as the messages array."""
        distance = link_distance(self.venv.positions(), self.distance_metric) if noise.requires_distance else None
        received = noise(routed.reshape(self._links_shape), rng, distance, overwrite=True)
        if not noise.memoryless and not received.flags.writeable:  # a model of its own may hand one back
            received = received.copy()
        return received.reshape(self._messages_shape)

    def _check_messages(self, messages: np.ndarray) -> np.ndarray:
        if type(messages) is _NDARRAY and messages.dtype is _BOOL and messages.shape == self._shape:
            return messages  # bool messages of the right shape, as a policy's sampler hands them over
        messages = np.asarray(messages)
        if messages.shape != self._shape:
            raise ValueError(f"messages must have shape {self._shape}, got {messages.shape}")
        if messages.dtype == np.bool_:
            return messages
        if messages.dtype.kind not in "iu":
            raise TypeError(f"messages must be bool or integer 0/1, got dtype {messages.dtype}")
        if ((messages != 0) & (messages != 1)).any():
            raise ValueError(f"messages must hold only 0 and 1, got values {np.unique(messages).tolist()}")
        return messages.astype(bool)
