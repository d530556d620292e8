"""Benchmark: training env-steps per second of the differentiable trainer, per estimator and torch thread count.

Also reports the share of the time spent inside the environment (the batched comm face's ``step``), so a slow
trainer can be told apart from a slow environment.

    python examples/benchmark_training.py
    python examples/benchmark_training.py --estimators dither real --threads 1 2 --network paper
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from baselines import DiffComm
from baselines.cli import parse_script_args


@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalComm-v0"
    """task to train on (10×10, the paper's size)"""
    estimators: list[str] = field(default_factory=lambda: ["dither", "noisy_dither", "real", "none", "gumbel", "dru"])
    """estimators to time"""
    threads: list[int] = field(default_factory=lambda: [1])
    """torch thread counts to time"""
    network: str = "default"
    """network preset"""
    n_envs: int = 32
    """worlds per rollout"""
    n_steps: int = 8
    """rollout length"""
    timesteps: int = 40_960
    """env-steps timed per configuration (after a warm-up of one tenth)"""


class TimedStep:
    """Wraps a batched comm face's ``step`` and accumulates the seconds spent in it."""

    def __init__(self, env) -> None:
        self.inner = env.step
        self.seconds = 0.0
        env.step = self

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        out = self.inner(*args, **kwargs)
        self.seconds += time.perf_counter() - start
        return out


def measure(args: Args, estimator: str, threads: int) -> tuple[float, float]:
    """Return (env-steps/s, fraction of the time inside the env) for one configuration."""
    model = DiffComm(args.env_id, estimator=estimator, n_envs=args.n_envs, n_steps=args.n_steps,
                     network=args.network, num_threads=threads, seed=0)
    model.learn(max(args.timesteps // 10, 1))
    timer = TimedStep(model.env)
    start = time.perf_counter()
    model.learn(args.timesteps)
    elapsed = time.perf_counter() - start
    return args.timesteps / elapsed, timer.seconds / elapsed


def main(args: Args) -> None:
    print(f"torch {torch.__version__}, {args.env_id}, network={args.network}, N={args.n_envs}, T={args.n_steps}")
    print(f"{'estimator':<14} {'threads':>7} {'env-steps/s':>12} {'env share':>10}")
    for estimator in args.estimators:
        for threads in args.threads:
            rate, env_share = measure(args, estimator, threads)
            print(f"{estimator:<14} {threads:>7} {rate:>12,.0f} {env_share:>9.1%}", flush=True)


if __name__ == "__main__":
    main(parse_script_args(Args, __doc__.split("\n\n")[0]))
