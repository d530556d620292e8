"""AgileRL IPPO on a noisy commgrid id: one actor and one critic shared by both agents, envs in worker processes.

AgileRL groups agents by the prefix of their ids ("agent_0", "agent_1" → group "agent") and gives a group one
network, so IPPO here is independent PPO with parameter sharing. AgileRL's policies take Discrete, MultiDiscrete,
MultiBinary or Box actions but no Dict, so the env goes through ``wrappers.FlattenComm``: the action becomes
``MultiDiscrete([5] + [2]*bits)`` (the move, then the bits to send) and the observation a flat Box (the grid planes,
then the received bits).

AgileRL pins ``pettingzoo<1.27``, which has no ``pettingzoo.make``: the env comes from commgrid's own registry face,
``commgrid.make_parallel(id, ...)`` (the same ids and options). AgileRL 2.58 also imports ``peft`` without declaring
it; see .ci/engines-agilerl.sh for a venv that works.

Run (needs ``agilerl``):  python examples/agilerl_ippo.py  (20,480 env steps: 75 s here, the machine shared)

These runs show the wiring, not a solved task: plain RL learns to talk through a discrete channel slowly (RCL on
SB3 needs ~1.5M env steps on a 3×3 grid, see the README), which is what ``baselines.DiffComm`` is for.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from agilerl.algorithms.ippo import IPPO
from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

import commgrid
from baselines.cli import parse_script_args
from wrappers import FlattenComm


# -- arguments -------------------------------------------------------------------------------------------------------
@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalNoisyComm-v0"
    size: int = 5  # grid side
    max_cycles: int = 32  # episode length limit
    message_bits: int = 8  # bits each agent sends per step
    num_envs: int = 2  # env copies, each in its own process
    total_steps: int = 20_000  # env steps (all envs together) to train for
    learn_step: int = 512  # env steps per rollout (split over the envs)
    batch_size: int = 128
    update_epochs: int = 4
    lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    hidden: int = 64
    seed: int = 0
    num_threads: int = 1  # the networks are tiny: one thread is fastest

    def env_kwargs(self) -> dict:
        return {"size": self.size, "max_cycles": self.max_cycles, "message_bits": self.message_bits}


# -- environment -----------------------------------------------------------------------------------------------------
def make_pettingzoo_env(env_id: str, env_kwargs: dict):
    """The registered id, flattened: action ``MultiDiscrete([5] + [2]*bits)``, observation a flat Box."""
    return FlattenComm(commgrid.make_parallel(env_id, **env_kwargs))


def make_vec_env(args: Args) -> AsyncPettingZooVecEnv:
    make = functools.partial(make_pettingzoo_env, args.env_id, args.env_kwargs())
    return AsyncPettingZooVecEnv([make] * args.num_envs)


# -- agent -----------------------------------------------------------------------------------------------------------
def make_agent(env, args: Args) -> IPPO:
    agent_ids = list(env.possible_agents)
    return IPPO(
        observation_spaces=[env.single_observation_space(a) for a in agent_ids],
        action_spaces=[env.single_action_space(a) for a in agent_ids],
        agent_ids=agent_ids,
        net_config={"encoder_config": {"hidden_size": [args.hidden]}, "head_config": {"hidden_size": [args.hidden]}},
        batch_size=args.batch_size,
        lr=args.lr,
        learn_step=args.learn_step,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        ent_coef=args.ent_coef,
        update_epochs=args.update_epochs,
        device="cpu",
    )


# -- training --------------------------------------------------------------------------------------------------------
@dataclass
class Result:
    agent: IPPO
    env_steps: int  # env steps taken (all envs together)
    losses: list[float]  # the shared group's loss of every learn() call
    episode_returns: list[float]  # team return of every finished episode
    seconds: float


def collect(agent: IPPO, env, obs: dict, info: dict, done: dict, steps: int):
    """Step the vector env ``steps`` times with the agent's sampled actions; the rollout as IPPO.learn takes it.

    ``done[agent]`` marks, per env, that ``obs`` is the first of a new episode (cleanrl's convention; the vector env
    resets finished envs by itself). Returns the rollout, then the observation, info, done and finished episodes'
    team returns to carry on from.
    """
    keys = ("states", "actions", "log_probs", "rewards", "dones", "values")
    rollout = {key: {a: [] for a in env.possible_agents} for key in keys}
    returns, finished = np.zeros(env.num_envs), []
    for _ in range(steps):
        action, log_prob, _, value = agent.get_action(obs=obs, infos=info)
        next_obs, reward, terminated, truncated, info = env.step(action)
        for a in env.possible_agents:
            for key, item in zip(keys, (obs, action, log_prob, reward, done, value)):
                rollout[key][a].append(item[a])
        done = {a: np.logical_or(terminated[a], truncated[a]).astype(np.float32) for a in env.possible_agents}
        returns += reward[env.possible_agents[0]]  # shared rewards: every agent gets the team's
        ended = done[env.possible_agents[0]] > 0
        finished.extend(returns[ended].tolist())
        returns[ended] = 0.0
        obs = next_obs
    experiences = (*(rollout[key] for key in keys), obs, done)
    return experiences, obs, info, done, finished


def train(args: Args) -> Result:
    torch.set_num_threads(args.num_threads)
    torch.manual_seed(args.seed)
    env = make_vec_env(args)
    try:
        agent = make_agent(env, args)
        obs, info = env.reset(seed=args.seed)
        done = {a: np.zeros(args.num_envs, np.float32) for a in env.possible_agents}
        steps_per_rollout = args.learn_step // args.num_envs
        env_steps, losses, episode_returns = 0, [], []
        start = time.perf_counter()
        while env_steps < args.total_steps:
            experiences, obs, info, done, finished = collect(agent, env, obs, info, done, steps_per_rollout)
            env_steps += steps_per_rollout * args.num_envs
            episode_returns.extend(finished)
            losses.append(float(agent.learn(experiences)["agent"]))
        seconds = time.perf_counter() - start
    finally:
        env.close()
    return Result(agent, env_steps, losses, episode_returns, seconds)


def pettingzoo_policy(agent: IPPO) -> Callable[[dict], dict]:
    """The trained agent as a function from PettingZoo observations ``{agent: flat obs}`` to flat actions.

    AgileRL acts on a batch of envs: one env is a batch of one.
    """

    def act(observations: dict) -> dict:
        actions, *_ = agent.get_action(obs={a: np.asarray(o)[None] for a, o in observations.items()})
        return {a: np.asarray(action[0], dtype=np.int64) for a, action in actions.items()}

    return act


# -- main ------------------------------------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> Args:
    return parse_script_args(Args, __doc__.splitlines()[0], None if argv is None else list(argv))


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    result = train(args)
    first, last = result.episode_returns[:20], result.episode_returns[-20:]
    print(f"{result.env_steps} env steps in {result.seconds:.1f} s; mean team return of the first / last 20 "
          f"episodes {np.mean(first):.2f} / {np.mean(last):.2f}; last loss {result.losses[-1]:.3f}")


if __name__ == "__main__":
    main()
