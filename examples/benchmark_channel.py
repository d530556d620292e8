"""Benchmark: what the message channel adds to a step, on both faces, measured side by side in one process.

For HiddenGoal (10×10, K = 2, 40-bit messages) it times the plain env, the noise-free channel and the noisy channel
(``BitFlip(0.1, 0.05)``), on the PettingZoo face (one world, full dict API) and on the batched face (N worlds), the
runs interleaved and the best of ``--repeats`` kept, so that load from other processes hits all of them alike. It
prints env-steps per CPU-second, µs per step and the ratios to the plain env (issue 16 asks for >= 80k env-steps/s of
the noisy PettingZoo face and >= 0.6 of the plain batched env for the noisy batched face at N = 1024).

The last two batched lines are floors, not channels. The first is the same noisy face with its flip positions drawn
before the run and served again and again (:class:`PredrawnBitFlip`), so that a step pays for placing its points and
writing the flips but draws nothing. The second is a bound on any sampler that writes its flips as positions
(:class:`ScatterOnlyBitFlip`): a step writes as many fixed positions as the model draws on average, in one scatter,
and draws, places and reads nothing.

    python -m examples.benchmark_channel
    python -m examples.benchmark_channel --steps 50000 --repeats 5 --num-envs 1024

Run it with ``-m`` from the root of the checkout to be measured: ``python examples/...`` would import whichever
``commgrid`` and ``wrappers`` are installed instead.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import commgrid
from examples.benchmark_envs import batched_rate, sample_parallel_actions, side_by_side, timed_rollout
from wrappers import BitFlip, CommChannel, VectorCommChannel
from wrappers.noise import SPARSE_BLOCK_BITS, SparseFlipBlock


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


class PredrawnBitFlip(BitFlip):
    """A BitFlip whose one block of flip positions is drawn at construction and served for every block after.

    The channel runs its own code path (:class:`wrappers.noise.DrawnAhead` asks for a block every
    :data:`wrappers.noise.SPARSE_BLOCK_BITS` bits' worth of calls, places each call's points and writes its flips),
    but nothing is drawn while it runs: the time of placing the points and of the flips' gathers and scatters alone,
    the floor of this sampler. The flips repeat every block, so this is a benchmark, not a channel.

    Args:
        p01, p10: as for BitFlip (in its sparse regime).
        size: bits per call, ``N·K·(K-1)·B``.
    """

    def __init__(self, p01: float, p10: float, size: int) -> None:
        super().__init__(p01, p10)
        self._block = super().sparse_block(size, max(1, SPARSE_BLOCK_BITS // size), np.random.default_rng(0))

    def sparse_block(self, size: int, calls: int, rng: np.random.Generator) -> SparseFlipBlock | None:
        return self._block


class ScatterOnlyBitFlip(BitFlip):
    """A BitFlip stand-in whose every call writes True at the same fixed positions in one scatter: a lower bound.

    Its block (:class:`ScatterOnlyBlock`) holds as many positions as the model's processes draw per call on average
    (``size · Σ -log(1 - p)``), uniform over the call's bits, drawn once at construction. Every exact sampler that
    writes its flips as positions pays at least this one scatter; it also has to draw, place and (for flips of both
    kinds) read them. A benchmark, not a channel.

    Args:
        p01, p10: as for BitFlip (in its sparse regime).
        size: bits per call, ``N·K·(K-1)·B``.
    """

    def __init__(self, p01: float, p10: float, size: int) -> None:
        super().__init__(p01, p10)
        points = round(size * sum(-math.log1p(-p) for p in self.position_probabilities))
        self._block = ScatterOnlyBlock(np.random.default_rng(0).integers(0, size, points), size)

    def sparse_block(self, size: int, calls: int, rng: np.random.Generator) -> ScatterOnlyBlock:
        return self._block


class ScatterOnlyBlock:
    """What :class:`ScatterOnlyBitFlip` serves in place of a :class:`wrappers.noise.SparseFlipBlock`."""

    def __init__(self, points: np.ndarray, size: int) -> None:
        self.points, self.size, self.calls = points.astype(np.intp), size, max(1, SPARSE_BLOCK_BITS // size)

    def deliver(self, bits: np.ndarray, call: int, *, overwrite: bool = False) -> np.ndarray:
        received = bits if overwrite else bits.copy()  # the batched face always hands over its routed copy
        self.flip(received.reshape(-1), call)
        return received

    def flip(self, flat: np.ndarray, call: int) -> None:
        flat[self.points] = True


def runs(args: Args) -> list[tuple[str, Callable[[], float]]]:
    """(name, run returning env-steps/s) of the six faces (plain, noise-free and noisy, single and batched) and the
    two floors of the noisy batched face."""
    task, bits, n = commgrid.HiddenGoal, args.message_bits, args.num_envs
    noise = BitFlip(0.1, 0.05)
    predrawn = PredrawnBitFlip(noise.p01, noise.p10, n * 2 * bits)
    scatter_only = ScatterOnlyBitFlip(noise.p01, noise.p10, n * 2 * bits)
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
        (f"batched N={n} + ... + flips drawn before the run (floor)",
         lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, n), bits, noise=predrawn),
                              args.batched_steps, bits)),
        (f"batched N={n} + ... + one scatter of fixed points (bound)",
         lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, n), bits, noise=scatter_only),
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
          f"{1e6 * n / rates[5] - 1e6 * n / rates[3]:.1f} us noisy, "
          f"{1e6 * n / rates[6] - 1e6 * n / rates[3]:.1f} us with nothing drawn, "
          f"{1e6 * n / rates[7] - 1e6 * n / rates[3]:.1f} us with one scatter alone, per step of all worlds")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
