"""TorchRL PPO on a noisy commgrid id: a collector over TorchRL's PettingZooWrapper, GAE and ClipPPOLoss.

One actor and one critic are shared by both agents (they act on the agent dimension of the ``"agent"`` group), each
agent reading only its own observation and the bits it received (independent PPO with parameter sharing).

Spaces: TorchRL's collector cannot sample the comm ids' ``Dict(action, message)`` action (it needs a composite
distribution), so the env goes through ``wrappers.FlattenComm``: the action becomes ``MultiDiscrete([5] + [2]*bits)``
(the move, then the bits to send) and the observation a flat Box (the grid planes, then the received bits). A small
``MultiCategorical`` distribution (independent categoricals, log-probabilities summed) samples that action.

Run:  python examples/torchrl_ppo.py  (50,000 env steps: 5 min here, the machine shared; 106 s of CPU)

These runs show the wiring, not a solved task: plain RL learns to talk through a discrete channel slowly (RCL on
SB3 needs ~1.5M env steps on a 3×3 grid, see the README), which is what ``baselines.DiffComm`` is for.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pettingzoo
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import distributions as D
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import PettingZooWrapper
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import commgrid  # noqa: F401  (registers the commgrid ids with PettingZoo)
from baselines.cli import parse_script_args
from wrappers import FlattenComm


# -- arguments -------------------------------------------------------------------------------------------------------
@dataclass
class Args:
    env_id: str = "commgrid/HiddenGoalNoisyComm-v0"
    size: int = 5  # grid side
    max_cycles: int = 32  # episode length limit
    message_bits: int = 8  # bits each agent sends per step
    total_frames: int = 50_000  # env steps (of the whole env, both agents acting) to train for
    frames_per_batch: int = 1_000  # env steps per collected batch
    num_epochs: int = 4  # PPO passes over each batch
    minibatch_size: int = 250
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.01
    max_grad_norm: float = 1.0
    hidden: int = 64
    seed: int = 0
    num_threads: int = 1  # the networks are tiny: one thread is fastest

    def env_kwargs(self) -> dict:
        return {"size": self.size, "max_cycles": self.max_cycles, "message_bits": self.message_bits}


# -- environment -----------------------------------------------------------------------------------------------------
def make_pettingzoo_env(env_id: str, env_kwargs: dict) -> pettingzoo.ParallelEnv:
    """The registered id, flattened: action ``MultiDiscrete([5] + [2]*bits)``, observation a flat Box."""
    return FlattenComm(pettingzoo.make("parallel", env_id, **env_kwargs))


def make_env(args: Args) -> PettingZooWrapper:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return PettingZooWrapper(env=make_pettingzoo_env(args.env_id, args.env_kwargs()), use_mask=False,
                                 seed=args.seed)


# -- policy and critic -----------------------------------------------------------------------------------------------
class MultiCategorical(D.Distribution):
    """Independent categoricals over ``MultiDiscrete(nvec)``: logits ``(..., sum(nvec))``, samples ``(..., len)``."""

    arg_constraints: dict = {}  # noqa: RUF012  (torch's attribute)

    def __init__(self, logits: torch.Tensor, nvec: Sequence[int]):
        self.nvec = [int(n) for n in nvec]
        self.heads = [D.Categorical(logits=part) for part in logits.split(self.nvec, dim=-1)]
        super().__init__(batch_shape=logits.shape[:-1], event_shape=(len(self.nvec),), validate_args=False)

    def sample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:  # noqa: B008
        return torch.stack([head.sample(sample_shape) for head in self.heads], dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return sum(head.log_prob(part) for head, part in zip(self.heads, value.unbind(-1)))

    def entropy(self) -> torch.Tensor:
        return sum(head.entropy() for head in self.heads)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return torch.stack([head.probs.argmax(-1) for head in self.heads], dim=-1)


def mlp(n_in: int, n_out: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                         nn.Linear(hidden, n_out))


def make_actor_critic(env: PettingZooWrapper, hidden: int) -> tuple[ProbabilisticActor, TensorDictModule]:
    obs_dim = env.observation_spec["agent", "observation"].shape[-1]
    nvec = env.full_action_spec["agent", "action"].nvec[0].tolist()  # the same for every agent
    actor = ProbabilisticActor(
        TensorDictModule(mlp(obs_dim, sum(nvec), hidden), in_keys=[("agent", "observation")],
                         out_keys=[("agent", "logits")]),
        in_keys={"logits": ("agent", "logits")},
        out_keys=[("agent", "action")],
        distribution_class=MultiCategorical,
        distribution_kwargs={"nvec": nvec},
        return_log_prob=True,
        log_prob_key=("agent", "action_log_prob"),
    )
    critic = TensorDictModule(mlp(obs_dim, 1, hidden), in_keys=[("agent", "observation")],
                              out_keys=[("agent", "state_value")])
    return actor, critic


# -- training --------------------------------------------------------------------------------------------------------
@dataclass
class Result:
    actor: ProbabilisticActor
    env_steps: int  # env steps the collector delivered
    losses: list[float]  # total PPO loss of every minibatch update
    mean_rewards: list[float]  # mean per-agent reward of every batch
    seconds: float


def train(args: Args) -> Result:
    torch.set_num_threads(args.num_threads)
    torch.manual_seed(args.seed)
    env = make_env(args)
    actor, critic = make_actor_critic(env, args.hidden)

    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=args.clip_epsilon, entropy_coeff=args.entropy_coef,
                              normalize_advantage=False)
    loss_module.set_keys(reward=("agent", "reward"), action=("agent", "action"),
                         sample_log_prob=("agent", "action_log_prob"), value=("agent", "state_value"),
                         done=("agent", "done"), terminated=("agent", "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.gae_lambda)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=args.learning_rate)

    collector = Collector(env, actor, frames_per_batch=args.frames_per_batch, total_frames=args.total_frames,
                          device="cpu", auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.frames_per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=args.minibatch_size)

    env_steps, losses, mean_rewards = 0, [], []
    start = time.perf_counter()
    for batch in collector:
        env_steps += batch.numel()
        mean_rewards.append(batch["next", "agent", "reward"].mean().item())
        with torch.no_grad():  # GAE: bootstraps at truncations, not at terminations
            loss_module.value_estimator(batch, params=loss_module.critic_network_params,
                                        target_params=loss_module.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(args.num_epochs):
            for _ in range(args.frames_per_batch // args.minibatch_size):
                terms = loss_module(buffer.sample())
                loss = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(loss_module.parameters(), args.max_grad_norm)
                optimizer.step()
                losses.append(loss.item())
        collector.update_policy_weights_()
    collector.shutdown()
    return Result(actor, env_steps, losses, mean_rewards, time.perf_counter() - start)


def pettingzoo_policy(actor: ProbabilisticActor):
    """The trained actor as a function from PettingZoo observations ``{agent: flat obs}`` to flat actions."""

    def act(observations: dict) -> dict:
        agents = list(observations)
        obs = torch.as_tensor(np.stack([observations[a] for a in agents]), dtype=torch.float32)
        with torch.no_grad():
            actions = actor(TensorDict({("agent", "observation"): obs}, batch_size=[]))["agent", "action"]
        return {a: action.numpy() for a, action in zip(agents, actions)}

    return act


# -- main ------------------------------------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> Args:
    return parse_script_args(Args, __doc__.splitlines()[0], None if argv is None else list(argv))


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    result = train(args)
    first, last = result.mean_rewards[0], result.mean_rewards[-1]
    print(f"{result.env_steps} env steps in {result.seconds:.1f} s; mean reward per agent-step {first:.3f} → "
          f"{last:.3f}; last loss {result.losses[-1]:.3f}")


if __name__ == "__main__":
    main()
