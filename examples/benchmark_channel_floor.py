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
from dataclasses import dataclass

import numpy as np
from benchmark_envs import sample_parallel_actions, timed_rollout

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

    def __init__(self, message_bits: int) -> None:
        self.env = commgrid.HiddenGoal()
        self.possible_agents = self.env.possible_agents
        self.noise = BitFlip(0.1, 0.05)
        self.rng = np.random.default_rng(0)
        self.routes = sender_index(len(self.possible_agents)).reshape(-1)
        self.link_shape = (len(self.possible_agents), len(self.possible_agents) - 1, message_bits)
        self.count_weights = np.ones((len(self.possible_agents) - 1) * message_bits, dtype=np.uint8)
        self.world_obs = self.env.world.obs[0]

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    def reset(self, seed: int | None = None) -> None:
        self.env.reset(seed=seed)

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        agents = self.possible_agents
        moves, messages = [], []
        for agent in agents:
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
        counts = (received ^ clean).reshape(len(agents), -1).view(np.uint8).dot(self.count_weights).tolist()
        rows = received.reshape(len(agents), -1).view(np.int8)
        obs = self.world_obs.copy()
        observations = {a: {"observation": obs[i], "messages": rows[i]} for i, a in enumerate(agents)}
        rewards = dict.fromkeys(agents, result.team_rewards.item())
        terminated, truncated = result.terminated.item(), result.truncated.item()
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        infos = {a: {"corrupted_bits": counts[i]} for i, a in enumerate(agents)}
        if terminated or truncated:
            self.env.agents = []
        return observations, rewards, terminations, truncations, infos


# ---------------------------------------------------------------------------------------------------------------
# timing, with benchmark_envs's actions and loop
# ---------------------------------------------------------------------------------------------------------------
def main(args: Args) -> None:
    envs = {
        "NoisyChannel(CommChannel(HiddenGoal()))": lambda: NoisyChannel(
            CommChannel(commgrid.HiddenGoal(), args.message_bits), BitFlip(0.1, 0.05)
        ),
        "one fused function": lambda: FusedNoisyHiddenGoal(args.message_bits),
    }
    actions = sample_parallel_actions(commgrid.HiddenGoal().possible_agents, args.steps, args.message_bits)
    for name, make in envs.items():
        best = max(timed_rollout(make(), actions) for _ in range(args.repeats))
        print(f"{name:<42} {best:>10,.0f} env-steps/s", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
