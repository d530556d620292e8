"""Reinforced communication learning (RCL) on Stable-Baselines3: message bits are actions, learnt by policy gradient.

Every agent of every world is one slot of a :class:`baselines.sb3_vecenv.CommVecEnv` and all share one policy. The
actor reads only the agent's own observation and the messages it received; the critic reads the global state from the
agent's vantage: centralised training, decentralised execution. The parts, as SB3 lays out its algorithms:

- :mod:`~baselines.rcl.extractors`: :class:`GridCommExtractor` (actor), :class:`StateExtractor` (critic);
- :mod:`~baselines.rcl.distributions`: :class:`GroupedMultiCategoricalDistribution` (the move and the bits),
  :class:`MessageEntropyMeter`;
- :mod:`~baselines.rcl.policies`: :class:`RCLPolicy`, :class:`RecurrentRCLPolicy`;
- :mod:`~baselines.rcl.callbacks`: :class:`RCLMetricsCallback`;
- :mod:`~baselines.rcl.learners`: SB3's PPO, A2C and RecurrentPPO trained for exactly the budget asked;
- :mod:`~baselines.rcl.randomness`: the private generator states that keep SB3 off the global ones;
- :mod:`~baselines.rcl.serialization`: settings as JSON data for checkpoints;
- :mod:`~baselines.rcl.parallel`: :class:`ParallelPolicy`, a trained RCL in a PettingZoo loop;
- :mod:`~baselines.rcl.algorithm`: the :class:`RCL` facade.
"""

from baselines.rcl.algorithm import ALGOS, CHECKPOINT_KIND, DEFAULT_N_ENVS, RCL
from baselines.rcl.callbacks import RCLMetricsCallback
from baselines.rcl.distributions import GroupedMultiCategoricalDistribution, MessageEntropyMeter
from baselines.rcl.extractors import GridCommExtractor, StateExtractor
from baselines.rcl.parallel import ParallelPolicy
from baselines.rcl.policies import RCLPolicy, RecurrentRCLPolicy

__all__ = [
    "ALGOS",
    "CHECKPOINT_KIND",
    "DEFAULT_N_ENVS",
    "RCL",
    "GridCommExtractor",
    "GroupedMultiCategoricalDistribution",
    "MessageEntropyMeter",
    "ParallelPolicy",
    "RCLMetricsCallback",
    "RCLPolicy",
    "RecurrentRCLPolicy",
    "StateExtractor",
]
