"""Time to solve: train the paper's method until its evaluated mean episode length is within 20% of the oracle's.

Every ``--eval-every`` env-steps the policy is evaluated decentralised on fresh episodes, sampling its actions as in
training (greedy agents that cannot see each other can block each other for good); training stops at the first
evaluation within ``--tolerance`` of the oracle or at ``--max-minutes``. The defaults are the paper's method with a
GRU actor, 64 worlds, learning rate 2e-3 and the original code's decay 1/sqrt(1 + 5e-5 · episodes): the fastest
configuration measured (README, "Time to solve").

    python examples/time_to_solve.py                                  # 10×10 hidden-goal, dither 10×16
    python examples/time_to_solve.py --estimator noisy_dither --env-id commgrid/HiddenGoalNoisyComm-v0
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from baselines import DiffComm, evaluate
from baselines.cli import parse_script_args
from commgrid.oracle import simulate_oracle


@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalComm-v0"
    """task"""
    estimator: str = "dither"
    """message estimator"""
    seed: int = 0
    """training seed"""
    n_envs: int = 64
    """worlds stepped together"""
    n_steps: int = 8
    """rollout length T (gradients flow through the messages within it)"""
    lr_decay: float = 5e-5
    """learning rates divided by sqrt(1 + lr_decay · episodes), as in the original code"""
    learning_rate: float = 2e-3
    """actor learning rate (the critic's is twice it)"""
    ent_coef: float = 0.01
    """entropy bonus"""
    recurrent: bool = True
    """GRU actor: an agent can then notice that it is blocked (a memoryless one walks into its partner for good)"""
    tolerance: float = 0.2
    """solved when the mean episode length is at most (1 + tolerance) × the oracle's"""
    eval_every: int = 250_000
    """env-steps between evaluations"""
    eval_episodes: int = 500
    """episodes per evaluation"""
    max_minutes: float = 10.0
    """give up after this much wall time"""


def main(args: Args) -> None:
    # ----------------------------------------------------------------------------------------------- reference
    oracle = float(simulate_oracle(10, 2, episodes=2000, seed=0).mean())
    target = (1 + args.tolerance) * oracle
    print(f"oracle mean episode length {oracle:.2f}; target ≤ {target:.2f}", flush=True)
    # ----------------------------------------------------------------------------------------------- training
    model = DiffComm(args.env_id, estimator=args.estimator, n_envs=args.n_envs, n_steps=args.n_steps,
                     lr_decay=args.lr_decay,
                     learning_rate=args.learning_rate, ent_coef=args.ent_coef, recurrent=args.recurrent,
                     seed=args.seed)
    start, train_seconds, train_cpu = time.perf_counter(), 0.0, 0.0
    while True:
        tick, cpu = time.perf_counter(), time.process_time()
        model.learn(args.eval_every, reset_num_timesteps=False)
        train_seconds += time.perf_counter() - tick
        train_cpu += time.process_time() - cpu
        # ------------------------------------------------------------------------------------------- evaluation
        result = evaluate(model, args.env_id, n_episodes=args.eval_episodes, seed=args.seed + 1000,
                          message_bits=model.env.message_bits)
        wall = (time.perf_counter() - start) / 60
        solved_mean = result.lengths[result.successes].mean() if result.successes.any() else float("nan")
        print(f"{model.num_timesteps:>10,} env-steps  {model.num_episodes:>8,} episodes  {wall:5.1f} min  "
              f"mean length {result.mean_length:6.2f} ± {result.std_length / args.eval_episodes**0.5:.2f} "
              f"(success {result.success_rate:.1%}; {solved_mean:.2f} over the solved episodes; "
              f"{train_cpu / 60:.1f} CPU-min of training)", flush=True)
        if result.mean_length <= target:
            print(f"solved: mean length {result.mean_length:.2f} ≤ {target:.2f} after {model.num_episodes:,} episodes, "
                  f"{train_seconds / 60:.1f} min of training, {train_cpu / 60:.1f} CPU-min "
                  f"({wall:.1f} min with evaluations)")
            return
        if wall >= args.max_minutes:
            print(f"not solved within {args.max_minutes} min: last mean length {result.mean_length:.2f}")
            return


if __name__ == "__main__":
    main(parse_script_args(Args, __doc__.split("\n\n")[0]))
