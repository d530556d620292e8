"""RLlib PPO (new API stack) on a noisy commgrid id: one policy shared by both agents, rollouts in worker processes.

The env comes from commgrid's PettingZoo registry inside every env-runner process, with the two options RLlib's new
API stack needs: ``message_space="multidiscrete"`` (it rejects ``MultiBinary`` actions; the action is then
``Dict(action=Discrete(5), message=MultiDiscrete([2]*bits))``) and ``observation_layout="flat"`` (it reads an image
Box as height-width-channels and has CNN presets for few sizes; flat planes go to its MLP). The observation stays a
``Dict(observation, messages)``, so RLlib's ``FlattenObservations`` connector turns it into one vector (the
received bits one-hot) in the env runners.

Run (needs ``ray[rllib]``):  python examples/rllib_ppo.py  (20 iterations, 20,480 env steps: 115 s here, the
machine shared, ~30 s of it starting Ray)

These runs show the wiring, not a solved task: plain RL learns to talk through a discrete channel slowly (RCL on
SB3 needs ~1.5M env steps on a 3×3 grid, see the README), which is what ``baselines.DiffComm`` is for.

On a Ray cluster (from a node of it, commgrid installed on every node; see the README's note):
    python examples/rllib_ppo.py --address auto --num-env-runners 16 --cpus-per-env-runner 1
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pettingzoo
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.connectors.env_to_module import FlattenObservations
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.rllib.utils.numpy import flatten_inputs_to_1d_tensor
from ray.rllib.utils.spaces.space_utils import get_base_struct_from_space
from ray.tune.registry import register_env

from baselines.cli import parse_script_args

if __name__ != "__main__":  # imported (examples/ is no package): workers cannot import this file, so ship its code
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

# -- arguments -------------------------------------------------------------------------------------------------------


@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalNoisyComm-v0"
    size: int = 5  # grid side
    max_cycles: int = 32  # episode length limit
    message_bits: int = 8  # bits each agent sends per step
    iterations: int = 20  # algo.train() calls
    num_env_runners: int = 2  # rollout worker processes
    cpus_per_env_runner: float = 0.5  # two runners and the learner fit on two cores; 1 on a cluster
    rollout_fragment_length: int = 128  # env steps per runner per sample call
    train_batch_size: int = 1_024  # env steps per iteration
    minibatch_size: int = 256
    num_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    entropy_coeff: float = 0.01
    hidden: int = 64
    seed: int = 0
    address: str = ""  # a Ray cluster ("auto", "ray://head:10001"); empty: start Ray on this machine
    num_cpus: int = 2  # CPUs of the local Ray instance (ignored with an address)

    def env_kwargs(self) -> dict:
        return {"size": self.size, "max_cycles": self.max_cycles, "message_bits": self.message_bits,
                "message_space": "multidiscrete", "observation_layout": "flat"}


# -- environment -----------------------------------------------------------------------------------------------------
ENV_NAME = "commgrid_parallel"  # the name RLlib knows the env by; its config says which commgrid id and options


def env_creator(config: dict):
    """Build the commgrid id named in ``config`` for RLlib (runs in every env-runner process)."""
    import commgrid  # noqa: F401  (registers the commgrid ids with PettingZoo in this process)

    return ParallelPettingZooEnv(pettingzoo.make("parallel", config["env_id"], **config["env_kwargs"]))


# -- algorithm -------------------------------------------------------------------------------------------------------
POLICY = "shared_policy"


def make_config(args: Args):

    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"env_id": args.env_id, "env_kwargs": args.env_kwargs()})
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=1,
            num_cpus_per_env_runner=args.cpus_per_env_runner,
            rollout_fragment_length=args.rollout_fragment_length,
            env_to_module_connector=lambda env, spaces=None, device=None: FlattenObservations(multi_agent=True),
        )
        .multi_agent(policies={POLICY}, policy_mapping_fn=lambda agent_id, episode, **kwargs: POLICY)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[args.hidden, args.hidden],
                                                   fcnet_activation="tanh"))
        .training(train_batch_size_per_learner=args.train_batch_size, minibatch_size=args.minibatch_size,
                  num_epochs=args.num_epochs, lr=args.learning_rate, gamma=args.gamma,
                  entropy_coeff=args.entropy_coeff)
        .debugging(seed=args.seed)
    )


# -- training --------------------------------------------------------------------------------------------------------
@dataclass
class Result:
    module: object  # the trained RLModule of the shared policy (a copy in this process)
    env_steps: list[int]  # env steps sampled, lifetime, after each iteration
    losses: list[float]  # the shared policy's total loss of each iteration
    episode_lengths: list[float]  # mean episode length of each iteration (nan when no episode ended)
    env_runner_pids: list[int]  # the processes that ran the rollouts
    seconds: float


def train(args: Args) -> Result:

    torch.set_num_threads(1)
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        register_env(ENV_NAME, env_creator)
        algo = make_config(args).build_algo()
        start = time.perf_counter()
        env_steps, losses, lengths = [], [], []
        for _ in range(args.iterations):
            result = algo.train()
            env_steps.append(int(result["num_env_steps_sampled_lifetime"]))
            losses.append(float(result["learners"][POLICY]["total_loss"]))
            lengths.append(float(result["env_runners"].get("episode_len_mean", math.nan)))
        seconds = time.perf_counter() - start
        pids = algo.env_runner_group.foreach_env_runner(lambda runner: __import__("os").getpid(),
                                                        local_env_runner=False)
        module = algo.get_module(POLICY)
        algo.stop()
    finally:
        ray.shutdown()
    return Result(module, env_steps, losses, lengths, pids, seconds)


def pettingzoo_policy(module, env) -> Callable[[dict], dict]:
    """The trained module as a function from PettingZoo observations to actions, sampling as in training.

    Observations are flattened as the ``FlattenObservations`` connector does in the env runners.
    """

    struct = get_base_struct_from_space(env.observation_space(env.possible_agents[0]))
    dist_cls = module.get_exploration_action_dist_cls()

    def act(observations: dict) -> dict:
        agents = list(observations)
        flat = np.stack([flatten_inputs_to_1d_tensor(observations[a], struct, batch_axis=False) for a in agents])
        with torch.no_grad():
            out = module.forward_exploration({Columns.OBS: torch.as_tensor(flat, dtype=torch.float32)})
            sample = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS]).sample()
        return {a: {"action": int(sample["action"][i]), "message": sample["message"][i].numpy().astype(np.int8)}
                for i, a in enumerate(agents)}

    return act


# -- main ------------------------------------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> Args:
    return parse_script_args(Args, __doc__.splitlines()[0], None if argv is None else list(argv))


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    result = train(args)
    print(f"{result.env_steps[-1]} env steps in {result.seconds:.1f} s on env runners {result.env_runner_pids}; "
          f"mean episode length {result.episode_lengths[0]:.1f} → {result.episode_lengths[-1]:.1f} "
          f"(limit {args.max_cycles}); last loss {result.losses[-1]:.3f}")


if __name__ == "__main__":
    main()
