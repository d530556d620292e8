"""Train the models of the protocol analysis and regenerate its tables and plots (issue 17, points 1, 2 and 4).

    python examples/analyze_protocols.py --train        # train the missing models (one at a time, 1 torch thread)
    python examples/analyze_protocols.py                # sweep + protocol reports -> examples/results/analysis/

Every model uses the fastest hidden-goal configuration of the README ("Time to solve"): a GRU actor, 64 worlds,
learning rate 2e-3 and the original code's decay 1/sqrt(1 + 5e-5 · episodes), on 10×10 hidden goal, seed 0.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "analysis"
CLEAN = "commgrid/HiddenGoalComm-v0"
NOISY = "commgrid/HiddenGoalNoisyComm-v0"  # BitFlip(0.1, 0.05), the paper's

# name: (env id, estimator, message length, levels, env-steps of training)
MODELS = {
    "dither": (CLEAN, "dither", 10, 16, 3_000_000),
    "noisy_dither": (NOISY, "noisy_dither", 10, 16, 6_000_000),
    "real": (CLEAN, "real", 10, 16, 3_000_000),
    "none": (CLEAN, "none", 10, 16, 1_000_000),
    "reinforce": (CLEAN, "reinforce", 10, 16, 3_000_000),
    "dither_10x8": (CLEAN, "dither", 10, 8, 3_000_000),
    "dither_10x4": (CLEAN, "dither", 10, 4, 3_000_000),
    "dither_10x2": (CLEAN, "dither", 10, 2, 3_000_000),
    "dither_5x2": (CLEAN, "dither", 5, 2, 3_000_000),
    "dither_2x2": (CLEAN, "dither", 2, 2, 3_000_000),
}
FIGURE7 = {"10×16": "dither", "10×8": "dither_10x8", "10×4": "dither_10x4", "10×2": "dither_10x2",
           "5×2": "dither_5x2", "2×2": "dither_2x2"}


def train(name: str, seed: int = 0) -> Path:
    """Train model ``name`` of :data:`MODELS` and save it as ``results/analysis/<name>.pt``."""
    from baselines import DiffComm

    env_id, estimator, length, levels, timesteps = MODELS[name]
    model = DiffComm(env_id, estimator=estimator, message_length=length, levels=levels, n_envs=64,
                     learning_rate=2e-3, lr_decay=5e-5, recurrent=True, seed=seed)
    start = time.perf_counter()
    model.learn(timesteps)
    path = RESULTS / f"{name}.pt"
    partial = path.with_suffix(".pt.partial")
    model.save(partial)
    os.replace(partial, path)  # a model file is whole or absent
    stats = model.episode_statistics()
    print(f"{name}: {model.num_timesteps:,} env-steps, {model.num_episodes:,} episodes in "
          f"{time.perf_counter() - start:.0f} s; last 100 training episodes {stats['rollout/ep_len_mean']:.2f} steps",
          flush=True)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", nargs="*", metavar="NAME",
                        help="train these models (none named: every missing one), then stop")
    args = parser.parse_args()
    if args.train is not None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        for name in args.train or [name for name in MODELS if not (RESULTS / f"{name}.pt").exists()]:
            train(name)
        return


if __name__ == "__main__":
    main()
