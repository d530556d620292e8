"""How fast DiffComm learns per CPU-second and per episode with N worlds stepped together, one setting after another.

Figure 6's configuration was chosen with this: on coordinated search (dither 10×16, GRU actor, rollouts of 32 steps,
learning rate 2e-3 with the original decay) 128 worlds learned faster than 32 both per CPU-second (about 3.5× the
episodes) and per episode. Rates are CPU-seconds of this process (``time.process_time``), so other work on the
machine does not distort them; run two settings as two processes to use two cores.

    python examples/learning_speed_by_worlds.py --worlds 32 128 --cpu-minutes 8
"""

from __future__ import annotations

import dataclasses
import time

import torch

from baselines import DiffComm
from baselines.cli import parse_script_args


@dataclasses.dataclass
class Args:
    worlds: list[int] = dataclasses.field(default_factory=lambda: [32, 128])
    """numbers of worlds N to compare, trained one after the other"""
    env_id: str = "commgrid/CoordinatedSearchComm-v0"
    """task"""
    estimator: str = "dither"
    """message estimator"""
    n_steps: int = 32
    """rollout length T"""
    learning_rate: float = 2e-3
    """actor learning rate (the critic's is twice it)"""
    lr_decay: float = 5e-5
    """learning rates divided by sqrt(1 + lr_decay · episodes), as in the original code"""
    cpu_minutes: float = 8.0
    """CPU minutes of training per setting"""
    report_every: int = 2000
    """training episodes between report lines"""
    seed: int = 0
    """training seed"""


def train(args: Args, worlds: int) -> None:
    """Train one setting for ``args.cpu_minutes`` and print the learning curve against CPU time and episodes."""
    model = DiffComm(args.env_id, estimator=args.estimator, n_envs=worlds, n_steps=args.n_steps, recurrent=True,
                     learning_rate=args.learning_rate, lr_decay=args.lr_decay, seed=args.seed)
    start = time.process_time()
    while time.process_time() - start < 60 * args.cpu_minutes:
        model.learn(total_episodes=args.report_every)
        stats = model.episode_statistics()
        length, success = stats["rollout/ep_len_mean"], stats["rollout/success_rate"]
        print(f"N={worlds:<5} CPU-s {time.process_time() - start:7.1f}  episodes {model.num_episodes:8,d}  "
              f"mean length (last 100) {length:6.1f}  success {success:.2f}", flush=True)


def main(args: Args) -> None:
    torch.set_num_threads(1)
    for worlds in args.worlds:
        train(args, worlds)


if __name__ == "__main__":
    main(parse_script_args(Args, __doc__))
