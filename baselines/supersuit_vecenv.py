"""The PettingZoo → supersuit → SB3 path, fixed: supersuit's SB3 wrapper made seedable and truncation-aware.

Supersuit's own SB3 wrapper (``concat_vec_envs_v1(..., base_class="stable_baselines3")``) cannot be seeded
(``PPO(seed=...)`` raises AttributeError: its inner ``ConcatVecEnv`` has no ``seed``) and drops truncations (SB3 then
never bootstraps at a time limit). Build the gymnasium-base concat env and wrap it in :class:`SupersuitVecEnv`
instead. (Also importable as ``baselines.sb3_vecenv.SupersuitVecEnv``; this module is the only one that loads
supersuit.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from baselines.sb3_vecenv import random_seed
from wrappers._checks import check_seed

__all__ = ["SupersuitVecEnv"]


class SupersuitVecEnv(SB3VecEnvWrapper):
    """Supersuit's SB3 wrapper, made seedable and truncation-aware.

    Wrap the output of ``supersuit.concat_vec_envs_v1(vec_env, n, base_class="gymnasium")`` (a gymnasium-style
    vector env returning terminations and truncations). ``seed(s)`` applies ``s`` at the next reset (supersuit's own
    wrapper raises AttributeError), and every info carries ``"TimeLimit.truncated"`` (truncated and not terminated),
    which supersuit's own wrapper drops, so SB3 bootstraps at time limits.

    Args:
        venv: a supersuit ``ConcatVecEnv`` (``base_class="gymnasium"``).

    Example:
        >>> import supersuit
        >>> from commgrid import HiddenGoal
        >>> from wrappers import CommChannel, FlattenComm
        >>> flat = FlattenComm(CommChannel(HiddenGoal(size=5), message_bits=4))
        >>> concat = supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(flat), 1)
        >>> venv = SupersuitVecEnv(concat)
        >>> _ = venv.seed(0)
        >>> venv.reset().shape
        (2, 54)
    """

    def __init__(self, venv: Any) -> None:
        if isinstance(venv, SB3VecEnvWrapper):
            raise TypeError(
                "SupersuitVecEnv wraps supersuit.concat_vec_envs_v1(..., base_class='gymnasium'), "
                "not its 'stable_baselines3' output"
            )
        super().__init__(venv)
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset (``None``: a fresh seed from OS entropy); returns SB3's per-env seed list."""
        self._next_seed = random_seed() if check_seed("seed", seed) is None else int(seed)
        return [self._next_seed + i for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        """Reset with the given seed, else the one set by :meth:`seed`, else continuing the envs' generators."""
        if seed is None:
            seed, self._next_seed = self._next_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Supersuit's ``get_attr``, answering ``render_mode`` (which its vector env cannot) from the wrapper."""
        if attr_name == "render_mode":
            return [self.render_mode] * len(list(self._get_indices(indices)))
        return super().get_attr(attr_name, indices)

    def step_wait(self) -> VecEnvStepReturn:
        """Step, with ``dones = terminated | truncated`` and ``"TimeLimit.truncated"`` in every info."""
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminations, truncations = np.asarray(terminations, bool), np.asarray(truncations, bool)
        for info, time_limit in zip(infos, (truncations & ~terminations).tolist(), strict=True):
            info["TimeLimit.truncated"] = time_limit
        return observations, rewards, terminations | truncations, infos
