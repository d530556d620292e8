"""Benchmark: CPU instructions per env-step of the single-world faces, counted by valgrind (exact, unlike time).

On a host whose speed swings from minute to minute, timing cannot tell a 1% change from noise; a count of the
instructions a step executes does not swing. Each face runs the benchmark loop of ``benchmark_envs.py`` (pre-sampled
actions, reset when no agent is left) under ``valgrind --tool=cachegrind`` twice, for ``short`` and for ``long``
steps; the difference over ``long - short`` steps is one step's instructions (about 2,000 of them the loop's own and
the freeing of its actions at exit). The runs are made repeatable: the same actions for both lengths, GC off,
``PYTHONHASHSEED=0``, address randomisation off (``setarch -R`` where it exists) and ``OPENBLAS_NUM_THREADS=1``
(OpenBLAS's idle threads, counted too, made two identical runs differ by 2%; without them they agree to the
instruction).

    python examples/step_instructions.py
    python examples/step_instructions.py --faces hidden-goal-noisy --long 40000
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

FACES = (
    "hidden-goal",
    "hidden-goal-comm",
    "hidden-goal-noisy",
    "coordinated-search",
    "coordinated-search-comm",
    "coordinated-search-noisy",
)
"""The single-world faces: the task's ParallelEnv, with a 40-bit CommChannel, and with the paper's noise."""

MAX_STEPS = 100_000
"""Actions sampled for every run, of which a run takes the first ``steps``: both lengths see the same actions."""


@dataclass
class Args:
    faces: str = ",".join(FACES)
    """comma-separated faces to count, of FACES"""
    short: int = 2_000
    """steps of the shorter run"""
    long: int = 20_000
    """steps of the longer run (at most MAX_STEPS)"""
    child: str = ""
    """internal: run this face for ``steps`` steps, uncounted (what valgrind runs)"""
    steps: int = 0
    """internal: the steps of a child run"""


# ---------------------------------------------------------------------------------------------------------------
# the counted loop (a child process)
# ---------------------------------------------------------------------------------------------------------------
def make_face(face: str):
    """The env of ``face`` and the message bits its actions carry (None for the plain face)."""
    import commgrid
    from wrappers import BitFlip, CommChannel

    if face not in FACES:
        raise ValueError(f"face must be one of {FACES}, got {face!r}")
    search = face.startswith("coordinated-search")
    env = commgrid.CoordinatedSearch() if search else commgrid.HiddenGoal()
    if face.endswith("-comm"):
        return CommChannel(env, 40), 40
    if face.endswith("-noisy"):
        return CommChannel(env, 40, noise=BitFlip(0.02, 0.01) if search else BitFlip(0.1, 0.05)), 40
    return env, None


def run_face(face: str, steps: int) -> None:
    """``steps`` steps of ``face`` through the benchmark's loop, with GC off after setting up."""
    from examples.benchmark_envs import sample_parallel_actions

    if not 0 <= steps <= MAX_STEPS:
        raise ValueError(f"steps must be in [0, {MAX_STEPS}], got {steps}")
    env, bits = make_face(face)
    actions = sample_parallel_actions(env.possible_agents, MAX_STEPS, bits)[:steps]
    env.reset(seed=0)
    gc.collect()
    gc.disable()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()


# ---------------------------------------------------------------------------------------------------------------
# counting (the parent)
# ---------------------------------------------------------------------------------------------------------------
def instructions_of(text: str) -> int:
    """The instruction count (``I refs``) in cachegrind's report ``text``.

    Example:
        >>> instructions_of("==12== Collected : 1,497,124,341\\n==12== I   refs:      1,497,124,341\\n")
        1497124341
    """
    match = re.search(r"I\s+refs:\s+([\d,]+)", text)
    if match is None:
        raise ValueError(f"no 'I refs' line in valgrind's output: {text[-500:]!r}")
    return int(match.group(1).replace(",", ""))


def counted_run(face: str, steps: int) -> int:
    """Instructions of a child process running ``steps`` steps of ``face`` under cachegrind."""
    prefix = ["setarch", platform.machine(), "-R"] if shutil.which("setarch") else []
    command = [*prefix, "valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null",
               sys.executable, "-m", "examples.step_instructions", "--child", face, "--steps", str(steps)]
    environment = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    root = Path(__file__).resolve().parents[1]  # where ``-m examples.step_instructions`` and the packages resolve
    done = subprocess.run(command, capture_output=True, text=True, env=environment, check=True, cwd=root)
    return instructions_of(done.stderr)


def main(args: Args) -> None:
    if args.child:
        run_face(args.child, args.steps)
        return
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (e.g. apt-get install valgrind)")
    if not 0 < args.short < args.long <= MAX_STEPS:
        raise ValueError(f"need 0 < short < long <= {MAX_STEPS}, got short={args.short}, long={args.long}")
    print(f"instructions per env-step: (count of {args.long:,} steps - count of {args.short:,}) / "
          f"{args.long - args.short:,}")
    for face in args.faces.split(","):
        per_step = (counted_run(face, args.long) - counted_run(face, args.short)) / (args.long - args.short)
        print(f"{face:<26} {per_step:>10,.0f}", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
