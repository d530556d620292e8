"""Stable-Baselines3 PPO on a noisy commgrid id through SuperSuit: one policy shared by both agents.

The path: the registered id → ``wrappers.FlattenComm`` (SB3 takes no Dict actions: the action becomes
``MultiDiscrete([5] + [2]*bits)``, the move then the bits to send, and the observation a flat Box, the grid planes
then the received bits) → ``supersuit.pettingzoo_env_to_vec_env_v1`` (one vector slot per agent, so one SB3 policy
acts for every agent) → ``supersuit.concat_vec_envs_v1`` (several worlds side by side) → SB3.

Why :class:`baselines.sb3_vecenv.SupersuitVecEnv` sits between SuperSuit and SB3: supersuit's own SB3 output
(``base_class="stable_baselines3"``) cannot be seeded (``PPO(seed=...)`` raises AttributeError) and never marks
truncation, so SB3 would treat every time limit as a terminal state and never bootstrap there. We build the
gymnasium-style concat env and wrap it in ``SupersuitVecEnv``, which does both.

Why SuperSuit rather than :class:`baselines.sb3_vecenv.CommVecEnv`: this is the route for any PettingZoo env, and
it is the one SB3 users know. ``CommVecEnv`` (what ``baselines.RCL`` trains on) steps all worlds at once on the
batched face and can add a centralised state; prefer it for long runs of commgrid's own ids.

Run:  python examples/sb3_supersuit.py  (100,352 agent-steps: 57 s here, the machine shared)

These runs show the wiring, not a solved task: plain RL learns to talk through a discrete channel slowly (RCL on
SB3 needs ~1.5M env steps on a 3×3 grid, see the README), which is what ``baselines.DiffComm`` is for.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pettingzoo
import supersuit
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import commgrid  # noqa: F401  (registers the commgrid ids with PettingZoo)
from baselines.cli import parse_script_args
from baselines.sb3_vecenv import SupersuitVecEnv
from wrappers import FlattenComm


# -- arguments -------------------------------------------------------------------------------------------------------
@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalNoisyComm-v0"
    size: int = 5  # grid side
    max_cycles: int = 32  # episode length limit
    message_bits: int = 8  # bits each agent sends per step
    num_worlds: int = 8  # copies of the env side by side (each gives one slot per agent)
    total_timesteps: int = 100_000  # SB3 timesteps = agent-steps (one per slot per step)
    n_steps: int = 128  # steps per slot per rollout
    batch_size: int = 256
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ent_coef: float = 0.01
    seed: int = 0
    num_threads: int = 1  # the networks are tiny: one thread is fastest

    def env_kwargs(self) -> dict:
        return {"size": self.size, "max_cycles": self.max_cycles, "message_bits": self.message_bits}


# -- environment -----------------------------------------------------------------------------------------------------
def make_pettingzoo_env(env_id: str, env_kwargs: dict) -> pettingzoo.ParallelEnv:
    """The registered id, flattened: action ``MultiDiscrete([5] + [2]*bits)``, observation a flat Box."""
    return FlattenComm(pettingzoo.make("parallel", env_id, **env_kwargs))


def make_vec_env(args: Args) -> VecMonitor:
    """``num_worlds`` copies of the env as one SB3 VecEnv of ``num_worlds * K`` slots (slot = world, agent)."""
    per_agent = supersuit.pettingzoo_env_to_vec_env_v1(make_pettingzoo_env(args.env_id, args.env_kwargs()))
    concat = supersuit.concat_vec_envs_v1(per_agent, args.num_worlds, num_cpus=0, base_class="gymnasium")
    return VecMonitor(SupersuitVecEnv(concat))  # VecMonitor: episode returns and lengths per slot


# -- training --------------------------------------------------------------------------------------------------------
@dataclass
class Result:
    model: PPO
    timesteps: int  # agent-steps SB3 collected
    loss: float  # the total PPO loss of the last update
    seconds: float


def train(args: Args) -> Result:
    torch.set_num_threads(args.num_threads)
    venv = make_vec_env(args)
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs,
                learning_rate=args.learning_rate, gamma=args.gamma, ent_coef=args.ent_coef, seed=args.seed,
                device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.total_timesteps)
    seconds = time.perf_counter() - start
    # SB3 records the losses after its last log dump, so the last update's values are still in the logger
    loss = float(model.logger.name_to_value["train/loss"])
    venv.close()
    return Result(model, model.num_timesteps, loss, seconds)


def pettingzoo_policy(model: PPO):
    """The trained policy as a function from PettingZoo observations ``{agent: flat obs}`` to flat actions."""

    def act(observations: dict) -> dict:
        agents = list(observations)
        actions, _ = model.predict(np.stack([observations[a] for a in agents]), deterministic=False)
        return {a: action for a, action in zip(agents, actions)}

    return act


# -- main ------------------------------------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> Args:
    return parse_script_args(Args, __doc__.splitlines()[0], None if argv is None else list(argv))


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    result = train(args)
    lengths = [episode["l"] for episode in result.model.ep_info_buffer]
    print(f"{result.timesteps} agent-steps in {result.seconds:.1f} s; mean episode length of the last "
          f"{len(lengths)} episodes {np.mean(lengths):.1f} (limit {args.max_cycles}); last loss {result.loss:.3f}")


if __name__ == "__main__":
    main()
