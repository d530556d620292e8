"""Benchmark: how fast the noisy PettingZoo channel face could be with no wrapper layers at all.

One function does only the work of ``NoisyChannel(CommChannel(HiddenGoal()), BitFlip(0.1, 0.05))`` for plain-int
moves and int8 messages: it checks the actions, steps the world, routes and corrupts the messages, counts the
corrupted bits and builds the five PettingZoo dicts. It handles no other env, no partial agent set and no error
message, so it is a lower bound on the layered wrappers' cost, not a replacement for them. It shows how far
numpy's per-call cost lets the single-world face go.

    python examples/benchmark_channel_floor.py
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

import commgrid
from wrappers import BitFlip, CommChannel, NoisyChannel, sender_index


@dataclass
class Args:
    steps: int = 100_000
    """env-steps timed"""
    message_bits: int = 40
    """bits per agent per step"""
    repeats: int = 3
    """best of this many runs is reported"""


# ---------------------------------------------------------------------------------------------------------------
# the whole noisy channel step in one function, HiddenGoal only
# ---------------------------------------------------------------------------------------------------------------
class FusedNoisyHiddenGoal:
    """The work of one noisy channel step on one HiddenGoal world, with every layer flattened into one method."""

    def __init__(self, message_bits: int, seed: int = 0) -> None:
        self.env = commgrid.HiddenGoal()
        self.agents = self.env.possible_agents
        self.noise = BitFlip(0.1, 0.05)
        self.rng = np.random.default_rng(seed)
        self.routes = sender_index(len(self.agents)).reshape(-1)
        self.link_shape = (len(self.agents), len(self.agents) - 1, message_bits)
        self.count_weights = np.ones((len(self.agents) - 1) * message_bits, dtype=np.uint8)
        self.world_obs = self.env.world.obs[0]
        self.env.reset(seed=seed)

    def step(self, actions: dict) -> bool:
        moves, messages = [], []
        for agent in self.agents:
            action = actions[agent]
            moves.append(action["action"])
            messages.append(action["message"])
        if any(type(move) is not int or not 0 <= move < 5 for move in moves):
            raise ValueError(f"bad moves {moves}")
        sent = np.array(messages)
        if sent.tobytes().translate(None, b"\x00\x01"):
            raise ValueError("messages must be 0/1")
        result = self.env.world.step(np.array([moves]))
        clean = sent.view(np.bool_).take(self.routes, axis=0).reshape(self.link_shape)
        received = self.noise(clean, self.rng)
        counts = (received ^ clean).reshape(len(self.agents), -1).view(np.uint8).dot(self.count_weights).tolist()
        rows = received.reshape(len(self.agents), -1).view(np.int8)
        obs = self.world_obs.copy()
        observations = {a: {"observation": obs[i], "messages": rows[i]} for i, a in enumerate(self.agents)}
        rewards = dict.fromkeys(self.agents, result.team_rewards.item())
        terminated, truncated = result.terminated.item(), result.truncated.item()
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        infos = {a: {"corrupted_bits": counts[i]} for i, a in enumerate(self.agents)}
        del observations, rewards, terminations, truncations, infos  # built as the API would return them
        if terminated or truncated:
            self.env.reset()
        return terminated or truncated


# ---------------------------------------------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------------------------------------------
def sampled_actions(agents: list[str], steps: int, bits: int) -> list[dict]:
    rng = np.random.default_rng(0)
    moves = rng.integers(0, 5, (steps, len(agents))).tolist()
    messages = (rng.random((steps, len(agents), bits)) < 0.5).astype(np.int8)
    return [
        {a: {"action": m, "message": b} for a, m, b in zip(agents, row, step)} for row, step in zip(moves, messages)
    ]


def layered_rate(actions: list[dict], bits: int) -> float:
    env = NoisyChannel(CommChannel(commgrid.HiddenGoal(), bits), BitFlip(0.1, 0.05))
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def fused_rate(actions: list[dict], bits: int) -> float:
    fused = FusedNoisyHiddenGoal(bits)
    start = time.perf_counter()
    for action in actions:
        fused.step(action)
    return len(actions) / (time.perf_counter() - start)


def main(args: Args) -> None:
    actions = sampled_actions(commgrid.HiddenGoal().possible_agents, args.steps, args.message_bits)
    for name, rate in (("NoisyChannel(CommChannel(HiddenGoal()))", layered_rate), ("one fused function", fused_rate)):
        best = max(rate(actions, args.message_bits) for _ in range(args.repeats))
        print(f"{name:<42} {best:>10,.0f} env-steps/s", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
