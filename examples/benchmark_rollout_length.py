"""DiffComm's training speed by rollout length: env-steps per second at n_steps 8 and 128, side by side in one process.

Long rollouts (the original code's 128 steps) let the recurrent search actor carry messages and memory; this prints
what they cost per env-step with the GRU actor on coordinated search (and the MLP actor on hidden goal).

    python examples/benchmark_rollout_length.py --timesteps 65536 --repeats 3
"""

from __future__ import annotations

import argparse
import time

from baselines import DiffComm


def steps_per_second(env_id: str, n_steps: int, n_envs: int, timesteps: int, estimator: str) -> float:
    """Env-steps per wall-clock second of ``learn`` (after one warm-up rollout)."""
    model = DiffComm(env_id, estimator=estimator, n_envs=n_envs, n_steps=n_steps, seed=0)
    model.learn(n_envs * n_steps)
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return timesteps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=32768)
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--estimator", default="dither")
    args = parser.parse_args()
    for env_id in ("commgrid/CoordinatedSearchComm-v0", "commgrid/HiddenGoalComm-v0"):
        for repeat in range(args.repeats):
            rates = {n_steps: steps_per_second(env_id, n_steps, args.n_envs, args.timesteps, args.estimator)
                     for n_steps in (8, 128)}
            print(f"{env_id:<36} N={args.n_envs} run {repeat}: n_steps 8: {rates[8]:>8,.0f}  n_steps 128: "
                  f"{rates[128]:>8,.0f} env-steps/s  (ratio 128/8 = {rates[128] / rates[8]:.2f})", flush=True)


if __name__ == "__main__":
    main()
