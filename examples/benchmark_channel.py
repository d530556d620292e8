"""Benchmark: what the message channel adds to a step, on both faces, measured side by side in one process.

For HiddenGoal (10×10, K = 2, 40-bit messages) it times the plain env, the noise-free channel and the noisy channel
(``BitFlip(0.1, 0.05)``), on the PettingZoo face (one world, full dict API) and on the batched face (N worlds), the
runs interleaved and the best of ``--repeats`` kept, so that load from other processes hits all of them alike. It
prints env-steps per CPU-second, µs per step and the ratios to the plain env (issue 16 asks for >= 80k env-steps/s of
the noisy PettingZoo face and >= 0.6 of the plain batched env for the noisy batched face at N = 1024).

    python -m examples.benchmark_channel
    python -m examples.benchmark_channel --steps 50000 --repeats 5 --num-envs 1024

Run it with ``-m`` from the root of the checkout to be measured: ``python examples/...`` would import whichever
``commgrid`` and ``wrappers`` are installed instead.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

import commgrid
from examples.benchmark_envs import batched_rate, sample_parallel_actions, side_by_side, timed_rollout
from wrappers import BitFlip, CommChannel, VectorCommChannel


@dataclass
class Args:
    steps: int = 30_000
    """env-steps timed for the PettingZoo faces"""
    batched_steps: int = 300
    """batched steps timed for the batched faces (> 256, so that every world resets once)"""
    num_envs: int = 1024
    """N, worlds of the batched faces"""
    message_bits: int = 40
    """bits per agent per step"""
    repeats: int = 5
    """best of this many interleaved runs is reported"""


def runs(args: Args) -> list[tuple[str, Callable[[], float]]]:
    """(name, run returning env-steps/s) of the six faces: plain, noise-free and noisy, single and batched."""
    task, bits, n = commgrid.HiddenGoal, args.message_bits, args.num_envs
    noise = BitFlip(0.1, 0.05)
    agents = task().possible_agents
    moves = sample_parallel_actions(agents, args.steps, None)
    comm_actions = sample_parallel_actions(agents, args.steps, bits)
    return [
        ("PettingZoo plain", lambda: timed_rollout(task(), moves)),
        ("PettingZoo + CommChannel", lambda: timed_rollout(CommChannel(task(), bits), comm_actions)),
        (f"PettingZoo + CommChannel + {noise!r}",
         lambda: timed_rollout(CommChannel(task(), bits, noise=noise), comm_actions)),
        (f"batched N={n} plain", lambda: batched_rate(commgrid.GridVectorEnv(task, n), args.batched_steps, None)),
        (f"batched N={n} + VectorCommChannel",
         lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, n), bits), args.batched_steps, bits)),
        (f"batched N={n} + VectorCommChannel + {noise!r}",
         lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, n), bits, noise=noise),
                              args.batched_steps, bits)),
    ]


def main(args: Args) -> None:
    named = runs(args)
    rates = side_by_side([run for _, run in named], args.repeats)
    print(f"{'face (HiddenGoal 10x10, K=2)':<62} {'env-steps/s':>12} {'us/step':>9} {'/ plain':>8}")
    for i, ((name, _), rate) in enumerate(zip(named, rates, strict=True)):
        plain = rates[0] if i < 3 else rates[3]
        per_step = 1e6 / rate if i < 3 else 1e6 * args.num_envs / rate  # batched: µs per step of all N worlds
        print(f"{name:<62} {rate:>12,.0f} {per_step:>9.2f} {rate / plain:>8.3f}")
    print(f"channel overhead, PettingZoo: {1e6 / rates[1] - 1e6 / rates[0]:.2f} us noise-free, "
          f"{1e6 / rates[2] - 1e6 / rates[0]:.2f} us noisy per env-step")
    n = args.num_envs
    print(f"channel overhead, batched N={n}: {1e6 * n / rates[4] - 1e6 * n / rates[3]:.1f} us noise-free, "
          f"{1e6 * n / rates[5] - 1e6 * n / rates[3]:.1f} us noisy per step of all worlds")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
