"""Benchmark: env-steps per second of every face of the tasks, and the ratios of issue 16 measured side by side.

An env-step is one step of one world (all K agents act once); rates are per CPU-second of this process (the
machine may be shared). Actions and messages are sampled before the timed loop;
the PettingZoo faces are driven through their full API (dicts in, five dicts out, reset when the episode ends).
Each face's rate is its best of ``--repeats`` runs, the runs of all faces interleaved (every face once, then again).

The ratios (K = 4 vs K = 2, 40×40 vs 10×10, noisy vs plain, N = 16384 vs 1024) are measured in one process over
``--rounds`` rounds, each running the setting and its reference once, in alternating order. Each round gives one
ratio; the median of those is reported, with their quartiles. On a host whose speed swings from minute to minute, a
ratio of the two best rates can pair one setting's fast minute with the other's slow one; a round's two runs share
their minute.

    python examples/benchmark_envs.py
    python examples/benchmark_envs.py --steps 30000 --repeats 5 --skip-faces
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import commgrid
from wrappers import BitFlip, CommChannel, NoisyChannel, VectorCommChannel


def clock() -> float:
    """CPU seconds of this process: on a machine shared with other work, wall time would count their turns too."""
    return time.process_time()


@dataclass
class Args:
    steps: int = 50_000
    """env-steps timed for the PettingZoo faces"""
    batched_steps: int = 300
    """batched steps timed for the batched faces, after 256 untimed (each steps every world; > 256 so that every
    world resets once)"""
    num_envs: int = 1024
    """N, worlds of the batched faces"""
    large_num_envs: int = 16384
    """N of the large-N ratio"""
    message_bits: int = 40
    """bits per agent per step on the channel"""
    repeats: int = 3
    """best of this many runs is reported for each face"""
    rounds: int = 7
    """rounds of each ratio: the median of the per-round ratios is reported, with their quartiles"""
    skip_faces: bool = False
    """only print the ratios"""
    skip_peers: bool = False
    """do not measure MPE / VMAS even when installed"""


def best_rate(run: Callable[[], float], repeats: int) -> float:
    """Best env-steps/s over ``repeats`` runs of ``run`` (which returns env-steps/s)."""
    return max(run() for _ in range(repeats))


def side_by_side(runs: list[Callable[[], float]], repeats: int) -> list[float]:
    """The best rate of each of ``runs``, their repeats interleaved (a, b, a, b, ...)."""
    best = [0.0] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            best[i] = max(best[i], run())
    return best


@dataclass
class PairedRates:
    """The rates of a setting and of its reference, one of each per round."""

    rates: list[float]
    references: list[float]

    def ratio_quartiles(self) -> tuple[float, float, float]:
        """The lower quartile, median and upper quartile of the per-round ratios setting / reference."""
        ratios = np.array(self.rates) / np.array(self.references)
        low, median, high = np.percentile(ratios, [25, 50, 75])
        return float(low), float(median), float(high)


def paired_rounds(run: Callable[[], float], reference: Callable[[], float], rounds: int) -> PairedRates:
    """Run ``run`` and ``reference`` once per round, in alternating order (a b, b a, ...), so that a change of the
    host's speed within a round falls on both runs of that round in turn."""
    rates, references = [], []
    for round_index in range(rounds):
        if round_index % 2:
            references.append(reference())
            rates.append(run())
        else:
            rates.append(run())
            references.append(reference())
    return PairedRates(rates, references)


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
    start = clock()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    return len(actions) / (clock() - start)


def reset_rate(task: type, resets: int) -> float:
    """resets/s of ``task``'s ParallelEnv, each after one step (so that every reset clears an episode), the steps
    not timed."""
    env = task()
    env.reset(seed=0)
    actions = dict.fromkeys(env.possible_agents, 0)
    elapsed = 0.0
    for _ in range(resets):
        env.step(actions)
        start = clock()
        env.reset()
        elapsed += clock() - start
    return resets / elapsed


# ---------------------------------------------------------------------------------------------------------------
# batched faces
# ---------------------------------------------------------------------------------------------------------------
def batched_rate(venv, steps: int, message_bits: int | None, warm_up_steps: int = 256) -> float:
    """env-steps/s of ``steps`` batched steps after ``warm_up_steps`` untimed ones.

    The warm-up passes the first synchronized truncation (at step 256), whose fresh memory a training run pays once;
    the timed steps then hold the next one (at step 512), as every later 256 steps of a run do.
    """
    rng = np.random.default_rng(0)
    n, k = venv.num_envs, venv.num_agents
    moves = rng.integers(0, 5, (8, n, k))
    bits = None if message_bits is None else rng.random((8, n, k, message_bits)) < 0.5
    venv.reset(seed=0)
    start = 0.0
    for t in range(warm_up_steps + steps):
        if t == warm_up_steps:
            start = clock()
        if bits is None:
            venv.step(moves[t % 8])
        else:
            venv.step(moves[t % 8], bits[t % 8])
    return steps * n / (clock() - start)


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


# ---------------------------------------------------------------------------------------------------------------
# the ratios of issue 16
# ---------------------------------------------------------------------------------------------------------------
Run = tuple[str, Callable[[], float]]


def ratio_pairs(args: Args) -> list[tuple[str, float, Run, Run]]:
    """(what, target, (name, run) of the setting, (name, run) of its reference), all on HiddenGoal."""
    task, n, bits, steps = commgrid.HiddenGoal, args.num_envs, args.message_bits, args.batched_steps
    noise = BitFlip(0.1, 0.05)

    def single(**kwargs):
        return lambda: parallel_rate(task(**kwargs), args.steps, None)

    def batched(num_envs=n, batched_steps=steps, **kwargs):
        return lambda: batched_rate(commgrid.GridVectorEnv(task, num_envs, **kwargs), batched_steps, None)

    def comm(noise=None):
        return lambda: batched_rate(VectorCommChannel(commgrid.GridVectorEnv(task, n), bits, noise=noise), steps, bits)

    large_steps = max(1, steps * n // args.large_num_envs) + 256  # every world resets once here too
    return [
        ("single world K=4 / K=2 (10x10)", 0.4, ("K=4", single(num_agents=4)), ("K=2", single())),
        ("single world K=8 / K=2 (10x10)", 0.0, ("K=8", single(num_agents=8)), ("K=2", single())),
        (f"batched N={n} K=4 / K=2 (10x10)", 0.5, ("K=4", batched(num_agents=4)), ("K=2", batched())),
        (f"batched N={n} K=8 / K=2 (10x10)", 0.0, ("K=8", batched(num_agents=8)), ("K=2", batched())),
        (f"batched N={n} 40x40 / 10x10 (K=2)", 0.5, ("40x40", batched(size=40)), ("10x10", batched())),
        (f"batched N={n} 40x40 K=8 / 10x10 K=2", 0.0, ("40x40 K=8", batched(size=40, num_agents=8)),
         ("10x10 K=2", batched())),
        (f"batched N={n} + {noise!r} / plain env", 0.6, ("noisy comm", comm(noise)), ("plain", batched())),
        (f"batched N={n} + {noise!r} / noise-free comm", 0.0, ("noisy comm", comm(noise)), ("comm", comm())),
        (f"per world, N={args.large_num_envs} / N={n}", 0.85,
         (f"N={args.large_num_envs}", batched(args.large_num_envs, large_steps)), (f"N={n}", batched())),
    ]


def bytes_per_world() -> list[tuple[str, str, int]]:
    """Observation bytes per world (all agents' planes) for each dtype and a few settings."""
    rows = []
    for task in (commgrid.HiddenGoal, commgrid.CoordinatedSearch):
        for size, k in ((10, 2), (40, 8)):
            for dtype in commgrid.core.OBS_DTYPES:
                world = task.world_class(1, size=size, num_agents=k, obs_dtype=dtype)
                rows.append((f"{task.__name__} {size}x{size} K={k}", dtype, world.obs.nbytes))
    return rows


# ---------------------------------------------------------------------------------------------------------------
# peers, when installed
# ---------------------------------------------------------------------------------------------------------------
def peer_runs(args: Args) -> list[tuple[str, Callable[[], float]]]:
    runs = []
    if importlib.util.find_spec("mpe2") is not None:
        from mpe2 import simple_speaker_listener_v4

        runs.append(("MPE speaker-listener (ParallelEnv)",
                     lambda: mpe_rate(simple_speaker_listener_v4, args.steps // 5)))
    if importlib.util.find_spec("vmas") is not None:
        runs.append((f"VMAS simple_speaker_listener, N={args.num_envs}",
                     lambda: vmas_rate("simple_speaker_listener", args.num_envs, 100)))
    return runs


def mpe_rate(module, steps: int) -> float:
    env = module.parallel_env(max_cycles=25, continuous_actions=False)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [{agent: int(rng.integers(env.action_space(agent).n)) for agent in env.possible_agents}
               for _ in range(steps)]
    return timed_rollout(env, actions)


def vmas_rate(scenario: str, num_envs: int, steps: int) -> float:
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env(scenario, num_envs=num_envs, device="cpu", continuous_actions=False, seed=0)
    env.reset()
    actions = [[torch.randint(0, int(space.n), (num_envs,)) for space in env.action_space] for _ in range(8)]
    start = clock()
    for t in range(steps):
        env.step(actions[t % 8])
    return steps * num_envs / (clock() - start)


def main(args: Args) -> None:
    if not args.skip_faces:
        rows = []
        for name, noise in (("HiddenGoal", BitFlip(0.1, 0.05)), ("CoordinatedSearch", BitFlip(0.02, 0.01))):
            task = getattr(commgrid, name)
            rows += [(name, face, run) for face, run in faces(task, noise, args)]
            rows.append((name, "ParallelEnv reset() (resets/s, us per reset)",
                         functools.partial(reset_rate, task, args.steps // 25)))
        print(f"faces: best of {args.repeats} runs each, every face's runs interleaved with the others'")
        print(f"{'task':<18} {'face':<56} {'env-steps/s':>12} {'us/step':>9}")
        for (name, face, _), rate in zip(rows, side_by_side([run for *_, run in rows], args.repeats)):
            print(f"{name:<18} {face:<56} {rate:>12,.0f} {1e6 / rate:>9.3f}")
        print()
    pairs = ratio_pairs(args)
    width = max(len(what) for what, *_ in pairs)
    print(f"ratios over {args.rounds} rounds: median of the per-round ratios, with their quartiles; median rates")
    print(f"{'ratio (HiddenGoal, side by side)':<{width}} {'setting':>14} {'reference':>14} {'ratio':>7} "
          f"{'quartiles':>11} {'target':>7}")
    for what, target, (_, run), (_, reference) in pairs:
        paired = paired_rounds(run, reference, args.rounds)
        low, median, high = paired.ratio_quartiles()
        print(f"{what:<{width}} {np.median(paired.rates):>14,.0f} {np.median(paired.references):>14,.0f} "
              f"{median:>7.2f} {f'{low:.2f}-{high:.2f}':>11} {f'>= {target}' if target else '':>7}", flush=True)
    print()
    print(f"{'observation bytes per world':<40} {'dtype':>8} {'bytes':>10}")
    for setting, dtype, nbytes in bytes_per_world():
        print(f"{setting:<40} {dtype:>8} {nbytes:>10,}")
    if not args.skip_peers:
        runs = peer_runs(args)
        print()
        if not runs:
            print("peers: neither mpe2 nor vmas is installed; skipped")
        for name, run in runs:
            rate = best_rate(run, args.repeats)
            print(f"{'peer':<18} {name:<56} {rate:>12,.0f} {1e6 / rate:>9.3f}", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        flag = f"--{name.replace('_', '-')}"
        if isinstance(default, bool):
            parser.add_argument(flag, action="store_true")
        else:
            parser.add_argument(flag, type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
