"""Benchmark: env-steps per second of every face of the tasks, with and without the (noisy) channel.

An env-step is one step of one world (all K agents act once). Actions and messages are sampled before the timed loop;
the PettingZoo faces are driven through their full API (dicts in, five dicts out, reset when the episode ends).

    python examples/benchmark_envs.py
    python examples/benchmark_envs.py --steps 100000 --num-envs 1024
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import commgrid
from wrappers import BitFlip, CommChannel, NoisyChannel, VectorCommChannel


@dataclass
class Args:
    steps: int = 100_000
    """env-steps timed for the PettingZoo faces"""
    batched_steps: int = 200
    """batched steps timed for the batched faces (each steps every world)"""
    num_envs: int = 1024
    """N, worlds of the batched faces"""
    message_bits: int = 40
    """bits per agent per step on the channel"""
    repeats: int = 3
    """best of this many runs is reported"""


def best_rate(run: Callable[[], float], repeats: int) -> float:
    """Best env-steps/s over ``repeats`` runs of ``run`` (which returns env-steps/s)."""
    return max(run() for _ in range(repeats))


# ---------------------------------------------------------------------------------------------------------------
# PettingZoo faces
# ---------------------------------------------------------------------------------------------------------------
def sample_parallel_actions(agents: list[str], steps: int, message_bits: int | None) -> list[dict]:
    """``steps`` action dicts of random moves (and random int8 messages when ``message_bits`` is given)."""
    rng = np.random.default_rng(0)
    moves = rng.integers(0, 5, (steps, len(agents))).tolist()
    if message_bits is None:
        return [dict(zip(agents, row)) for row in moves]
    bits = (rng.random((steps, len(agents), message_bits)) < 0.5).astype(np.int8)
    return [
        {a: {"action": m, "message": b} for a, m, b in zip(agents, row, step_bits)}
        for row, step_bits in zip(moves, bits)
    ]


def parallel_rate(env, steps: int, message_bits: int | None) -> float:
    return timed_rollout(env, sample_parallel_actions(env.possible_agents, steps, message_bits))


def timed_rollout(env, actions: list[dict]) -> float:
    """env-steps/s of ``env`` (reset with seed 0, and again whenever no agent is left) over ``actions``."""
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


# ---------------------------------------------------------------------------------------------------------------
# batched faces
# ---------------------------------------------------------------------------------------------------------------
def batched_rate(venv, steps: int, message_bits: int | None) -> float:
    rng = np.random.default_rng(0)
    n, k = venv.num_envs, venv.num_agents
    moves = rng.integers(0, 5, (steps, n, k))
    bits = None if message_bits is None else rng.random((8, n, k, message_bits)) < 0.5
    venv.reset(seed=0)
    start = time.perf_counter()
    for t in range(steps):
        if bits is None:
            venv.step(moves[t])
        else:
            venv.step(moves[t], bits[t % 8])
    return steps * n / (time.perf_counter() - start)


def faces(task: type, noise: BitFlip, args: Args) -> list[tuple[str, Callable[[], float]]]:
    """Every face of ``task`` with the benchmark that measures it."""
    bits = args.message_bits
    return [
        ("ParallelEnv", lambda: parallel_rate(task(), args.steps, None)),
        ("ParallelEnv + CommChannel", lambda: parallel_rate(CommChannel(task(), bits), args.steps, bits)),
        (f"ParallelEnv + CommChannel + {noise!r}",
         lambda: parallel_rate(NoisyChannel(CommChannel(task(), bits), noise), args.steps, bits)),
        (f"batched N={args.num_envs}",
         lambda: batched_rate(commgrid.GridVectorEnv(task, args.num_envs), args.batched_steps, None)),
        (f"batched N={args.num_envs} + {noise!r}",
         lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, args.num_envs), bits, noise=noise),
                              args.batched_steps, bits)),
    ]


def main(args: Args) -> None:
    print(f"{'task':<18} {'face':<56} {'env-steps/s':>12}")
    for name, noise in (("HiddenGoal", BitFlip(0.1, 0.05)), ("CoordinatedSearch", BitFlip(0.02, 0.01))):
        for face, run in faces(getattr(commgrid, name), noise, args):
            print(f"{name:<18} {face:<56} {best_rate(run, args.repeats):>12,.0f}", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
