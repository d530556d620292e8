"""commgrid's baselines: the paper's differentiable discrete-channel trainer, its estimators, RCL on SB3, evaluation.

- :class:`DiffComm`: advantage actor-critic that backpropagates through the channel with any message estimator
  (``dither``, ``noisy_dither``, ``real``, ``none``, ``gumbel``, ``dru``), or trains sampled bits by REINFORCE
  (``reinforce``, the paper's RCL baseline).
- :class:`RCL`: reinforced communication learning (message bits as actions) on stable-baselines3.
- :func:`evaluate`: decentralised evaluation of either on the batched comm face.

The package needs the ``baselines`` extra (torch; stable-baselines3 for RCL): ``pip install "commgrid[baselines]"``.
stable-baselines3, sb3-contrib and SuperSuit load only when RCL or the SB3 adapter is used.
"""

from typing import Any

try:
    import torch  # noqa: F401
except ImportError as error:  # the core install (envs and channels) has no torch
    raise ImportError(
        f'baselines needs the baselines extra ({error.name or "torch"} is missing): pip install "commgrid[baselines]"'
    ) from error

from baselines.diffcomm import DiffComm
from baselines.estimators import ESTIMATOR_NAMES, ESTIMATORS, MessageEstimator, make_estimator
from baselines.evaluation import EvaluationResult, evaluate

__all__ = ["ESTIMATORS", "ESTIMATOR_NAMES", "RCL", "DiffComm", "EvaluationResult", "MessageEstimator", "evaluate",
           "make_estimator"]


def __getattr__(name: str) -> Any:
    if name == "RCL":  # stable-baselines3 loads only when RCL is used
        from baselines.rcl import RCL

        return RCL
    raise AttributeError(f"module 'baselines' has no attribute {name!r}")
